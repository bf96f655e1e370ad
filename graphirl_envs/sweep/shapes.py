"""Pure polygon geometry for SweepToTop: the blocks' outlines and their convex parts for
pymunk, polygon areas and orientation, and :class:`Part` (a polygon on a body, to draw).

Outlines are ``(V, 2)`` arrays in a body's own frame, in arena units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pymunk

BLOCK_SHAPES = ("square", "circle", "pentagon", "hexagon", "triangle", "star")
STAR_OUTER_RATIO = 1.3
STAR_INNER_RATIO = 0.5
CIRCLE_OUTLINE_VERTICES = 40


@dataclass(frozen=True)
class Part:
    """Something to draw: a polygon fixed to a body, with a semantic colour name."""

    body: pymunk.Body
    outline: np.ndarray  # (V, 2) in the body's frame
    colour: str


def regular_polygon(sides: int, circumradius: float) -> np.ndarray:
    """Vertices (counter-clockwise) of a regular polygon.

    One vertex points along +y, except for the square, whose sides are axis-aligned.
    """
    start = math.pi / 2 + (math.pi / 4 if sides == 4 else 0.0)
    angles = start + 2.0 * math.pi * np.arange(sides) / sides
    return circumradius * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def star_outline(points: int, outer: float, inner: float) -> np.ndarray:
    """Vertices of a star alternating outer and inner radius, first tip along +y."""
    radii = np.where(np.arange(2 * points) % 2 == 0, outer, inner)
    angles = math.pi / 2 + math.pi * np.arange(2 * points) / points
    return np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)


def block_outline(shape: str, size: float) -> np.ndarray:
    """The block's outline in its own frame, as drawn (a fine polygon for the circle).

    ``size`` is X-MAGICAL's shape size, and so are the proportions: a circle of that
    radius, a square of the same area, pentagon and hexagon with that circumradius,
    a triangle with 0.8 of it, and a five-pointed star of outer radius 1.3 size and
    inner radius half that. (With equal areas, stars above 1.07 times the nominal size
    would be too tall ever to fit between the goal band's lower edge and the wall;
    with these proportions only stars above 1.2 times are.)
    """
    if shape == "circle":
        angles = 2.0 * math.pi * np.arange(CIRCLE_OUTLINE_VERTICES) / CIRCLE_OUTLINE_VERTICES
        return size * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    if shape == "square":
        return regular_polygon(4, math.sqrt(math.pi) * size / math.sqrt(2.0))
    if shape == "triangle":
        return regular_polygon(3, 0.8 * size)
    if shape == "pentagon":
        return regular_polygon(5, size)
    if shape == "hexagon":
        return regular_polygon(6, size)
    if shape == "star":
        return star_outline(5, STAR_OUTER_RATIO * size, STAR_OUTER_RATIO * STAR_INNER_RATIO * size)
    raise ValueError(f"unknown block shape {shape!r}; expected one of {BLOCK_SHAPES}")


def convex_parts(outline: np.ndarray, star: bool) -> list[np.ndarray]:
    """Split an outline into convex polygons for pymunk.

    A star becomes one kite per tip (centre, inner vertex, tip, inner vertex); each
    kite is convex because the star's reflex angles are split in half by the centre.
    """
    if not star:
        return [outline]
    n = len(outline)
    centre = np.zeros(2)
    return [np.stack([centre, outline[i - 1], outline[i], outline[(i + 1) % n]]) for i in range(0, n, 2)]


def _signed_area(polygon: np.ndarray) -> float:
    """Shoelace formula: positive for counter-clockwise vertices."""
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(x[:-1] @ y[1:] - x[1:] @ y[:-1] + x[-1] * y[0] - x[0] * y[-1])


def counter_clockwise(polygon: np.ndarray) -> np.ndarray:
    """The polygon with its vertices in counter-clockwise order."""
    return polygon if _signed_area(polygon) > 0 else polygon[::-1].copy()


def polygon_area(polygon: np.ndarray) -> float:
    """The polygon's area (either orientation)."""
    return abs(_signed_area(polygon))
