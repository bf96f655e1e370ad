"""OpenCV rendering of a SweepWorld: antialiased filled polygons into uint8 RGB arrays.

No display, no pygame. A :class:`View` says which square window of the world lands
in the image; :class:`SceneDrawing` caches the polygons of one world (built once per
reset) and draws them through any view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from graphirl_envs.sweep.shapes import Part
from graphirl_envs.sweep.world import ARENA_HALF_WIDTH, GOAL_BAND, SweepWorld

COLOURS = {
    "red": (220, 60, 70),
    "green": (60, 170, 70),
    "blue": (60, 110, 220),
    "yellow": (235, 200, 40),
    "robot": (110, 112, 128),
    "robot_marker": (245, 245, 245),
    "goal": (250, 214, 214),
    "floor": (232, 232, 236),
    "wall": (70, 70, 78),
}
_SUBPIXEL_BITS = 4  # cv2 'shift': vertices carry 4 fractional bits
_SUBPIXEL_SCALE = float(1 << _SUBPIXEL_BITS)


@dataclass(frozen=True)
class View:
    """A square window onto the world.

    The world point ``(centre_x, centre_y)`` lands at the image fraction
    ``(anchor_u, anchor_v)`` (u to the right, v down); the window is
    ``2 * half_width`` world units wide and turned by ``angle`` (the world direction
    ``angle`` from +y points up the image).
    """

    centre_x: float
    centre_y: float
    angle: float
    half_width: float
    anchor_u: float = 0.5
    anchor_v: float = 0.5

    def to_normalised(self, points: np.ndarray) -> np.ndarray:
        """World points (P, 2) -> normalised image coordinates (P, 2)."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        dx = points[:, 0] - self.centre_x
        dy = points[:, 1] - self.centre_y
        scale = 0.5 / self.half_width
        u = self.anchor_u + (c * dx + s * dy) * scale
        v = self.anchor_v - (-s * dx + c * dy) * scale
        return np.stack([u, v], axis=1)


# The allocentric camera sees exactly the arena inside its walls.
ALLOCENTRIC_VIEW = View(0.0, 0.0, 0.0, ARENA_HALF_WIDTH)
# Image units per world unit there: centred and unrotated, it maps boxes by a scale alone.
ALLOCENTRIC_SCALE = 0.5 / ALLOCENTRIC_VIEW.half_width
# As in X-MAGICAL, the egocentric camera follows the robot and turns with it, with the
# robot at the bottom centre so that it sees what lies ahead.
EGOCENTRIC_ANCHOR = (0.5, 0.85)


def egocentric_view(x: float, y: float, angle: float) -> View:
    return View(x, y, angle, ARENA_HALF_WIDTH, *EGOCENTRIC_ANCHOR)


def world_box_to_normalised(box: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """A world box ``(x_min, y_min, x_max, y_max)`` in allocentric image coordinates."""
    x0, y0, x1, y1 = box
    scale = ALLOCENTRIC_SCALE
    return (
        0.5 + x0 * scale,
        0.5 - y1 * scale,
        0.5 + x1 * scale,
        0.5 - y0 * scale,
    )


def _box_outline(box: tuple[float, float, float, float]) -> np.ndarray:
    x0, y0, x1, y1 = box
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


_GOAL_OUTLINE = _box_outline(GOAL_BAND)
_ARENA_OUTLINE = _box_outline((-ARENA_HALF_WIDTH, -ARENA_HALF_WIDTH, ARENA_HALF_WIDTH, ARENA_HALF_WIDTH))


class SceneDrawing:
    """The polygons of one world, stacked so a frame costs a few vectorised ops."""

    def __init__(self, world: SweepWorld):
        parts: list[Part] = world.parts()
        self._bodies = []
        body_index: dict[int, int] = {}
        locals_, owner, self._splits, self._colours = [], [], [], []
        for part in parts:
            key = id(part.body)
            if key not in body_index:
                body_index[key] = len(self._bodies)
                self._bodies.append(part.body)
            locals_.append(part.outline)
            owner.append(np.full(len(part.outline), body_index[key]))
            self._splits.append(len(part.outline))
            self._colours.append(COLOURS[part.colour])
        self._local = np.concatenate(locals_).astype(np.float64)
        self._owner = np.concatenate(owner)
        self._splits = np.cumsum(self._splits)[:-1]

    def world_vertices(self) -> np.ndarray:
        """Every part's vertices in world coordinates, at the bodies' current poses."""
        poses = np.array([(*body.position, body.angle) for body in self._bodies])
        pose = poses[self._owner]
        c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        lx, ly = self._local[:, 0], self._local[:, 1]
        return np.stack([pose[:, 0] + c * lx - s * ly, pose[:, 1] + s * lx + c * ly], axis=1)

    def render(self, view: View, size: int) -> np.ndarray:
        """Draw the scene through ``view`` into a new (size, size, 3) uint8 array."""
        image = np.empty((size, size, 3), dtype=np.uint8)
        image[:] = COLOURS["wall"]  # whatever a view sees beyond the arena
        _fill(image, view, _ARENA_OUTLINE, COLOURS["floor"])
        _fill(image, view, _GOAL_OUTLINE, COLOURS["goal"])
        pixels = _to_pixels(view, self.world_vertices(), size)
        for polygon, colour in zip(np.split(pixels, self._splits), self._colours):
            cv2.fillPoly(image, [polygon], colour, lineType=cv2.LINE_AA, shift=_SUBPIXEL_BITS)
        return image


def _to_pixels(view: View, points: np.ndarray, size: int) -> np.ndarray:
    # Pixel (r, c) covers [c, c + 1) x [r, r + 1) of the normalised image scaled by the
    # size (as geometry.mask_to_box assumes); OpenCV puts pixel centres on integers.
    uv = view.to_normalised(points) * size - 0.5
    return np.rint(uv * _SUBPIXEL_SCALE).astype(np.int32)


def _fill(image: np.ndarray, view: View, outline: np.ndarray, colour: tuple[int, int, int]) -> None:
    cv2.fillPoly(image, [_to_pixels(view, outline, image.shape[0])], colour, lineType=cv2.LINE_AA, shift=_SUBPIXEL_BITS)
