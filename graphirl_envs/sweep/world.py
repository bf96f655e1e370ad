"""The pymunk world of SweepToTop: the arena's walls, top-down friction, the three
blocks and one robot (:mod:`~graphirl_envs.sweep.robot`), and the task's score.

Units are arena units (the walls' inner faces are at x, y = +-1.1), seconds and
radians; angle 0 means heading +y, toward the goal band at the top.

Everything physical is built once, when a :class:`SweepWorld` is constructed (the
environment builds a fresh one on every reset, so that no contact cache or solver
warm start leaks from one episode into the next).
"""

from __future__ import annotations

import atexit
import gc
import math
import weakref
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pymunk

from graphirl_envs.sweep.physics import COLLISION_SLOP, SOLVER_ITERATIONS, SUBSTEP_SECONDS, SUBSTEPS, SURFACE_FRICTION
from graphirl_envs.sweep.robot import Embodiment, Robot
from graphirl_envs.sweep.shapes import BLOCK_SHAPES, Part, block_outline, convex_parts, polygon_area

# --- arena and goal ----------------------------------------------------------------
ARENA_HALF_WIDTH = 1.1
WALL_THICKNESS = 0.5  # thick walls: nothing can tunnel through them at these speeds
GOAL_BAND = (-1.2, 0.76, 1.2, 1.16)  # (x_min, y_min, x_max, y_max)
GOAL_LINE_Y = 1.0  # the state vector measures blocks' distance to this line
ARENA_DIAGONAL = 2.0 * math.sqrt(2.0)  # normaliser of the state vector's distances

# --- blocks ------------------------------------------------------------------------
BLOCK_COUNT = 3
BLOCK_SIZE = 0.12  # nominal size: a circle's radius; a square of the same area
BLOCK_MASS = 0.01
BLOCK_SLOTS_X = (-0.8, -0.32, 0.16, 0.64)
BLOCK_ROW_Y_RANGE = (-0.1, 0.5)
BLOCK_SCALE_RANGE = (0.75, 1.25)
BLOCK_COLOURS = ("red", "green", "blue", "yellow")
# Ground friction, as constraints to the static body that can push back at most this
# hard; with their tiny mass, blocks stop as soon as nothing pushes them.
BLOCK_SLIDE_MAX_FORCE = 1.5
BLOCK_SPIN_MAX_FORCE = 0.1


@dataclass(frozen=True)
class BlockSpec:
    """One block's appearance and initial pose. ``scale`` multiplies the nominal size."""

    shape: str
    colour: str
    scale: float
    x: float
    y: float
    angle: float

    @property
    def size(self) -> float:
        return BLOCK_SIZE * self.scale


def sample_blocks(rng: np.random.Generator, diverse: bool) -> tuple[BlockSpec, ...]:
    """Draw a layout: a shared row height and three distinct x slots.

    Standard blocks are unrotated red squares of nominal size; Diverse blocks each get
    their own colour, shape, size and orientation on top of the same layout.
    """
    row_y = float(rng.uniform(*BLOCK_ROW_Y_RANGE))
    xs = rng.choice(BLOCK_SLOTS_X, size=BLOCK_COUNT, replace=False)
    blocks = []
    for x in xs:
        if diverse:
            blocks.append(
                BlockSpec(
                    shape=BLOCK_SHAPES[int(rng.integers(len(BLOCK_SHAPES)))],
                    colour=BLOCK_COLOURS[int(rng.integers(len(BLOCK_COLOURS)))],
                    scale=float(rng.uniform(*BLOCK_SCALE_RANGE)),
                    x=float(x),
                    y=row_y,
                    angle=float(rng.uniform(0.0, 2.0 * math.pi)),
                )
            )
        else:
            blocks.append(BlockSpec("square", "red", 1.0, float(x), row_y, 0.0))
    return tuple(blocks)


def goal_fraction(block_bounds: Sequence[tuple[float, float, float, float]]) -> float:
    """The share of blocks whose world box lies entirely inside the goal band: the
    task's score."""
    gx0, gy0, gx1, gy1 = GOAL_BAND
    inside = 0
    for x0, y0, x1, y1 in block_bounds:
        if gx0 <= x0 and gy0 <= y0 and x1 <= gx1 and y1 <= gy1:
            inside += 1
    return inside / len(block_bounds)


# Spaces still alive when the interpreter shuts down are freed after pymunk's module is
# torn down, and pymunk's finalizer then prints a traceback for each (an env nobody
# closed, say). So the worlds left at exit let their spaces go while pymunk still works.
_LIVE_WORLDS: "weakref.WeakSet[SweepWorld]" = weakref.WeakSet()


@atexit.register
def _free_spaces_at_exit() -> None:
    for world in list(_LIVE_WORLDS):
        vars(world).clear()
    gc.collect()


class SweepWorld:
    """The arena, three blocks and one robot in a pymunk space.

    Queries are named methods on simulator state; nothing here renders.
    """

    def __init__(self, embodiment: Embodiment, blocks: Sequence[BlockSpec]):
        if len(blocks) != BLOCK_COUNT:
            raise ValueError(f"SweepWorld needs {BLOCK_COUNT} blocks, got {len(blocks)}")
        self.embodiment = embodiment
        self.blocks = tuple(blocks)
        _LIVE_WORLDS.add(self)
        space = pymunk.Space()
        space.iterations = SOLVER_ITERATIONS
        space.collision_slop = COLLISION_SLOP
        self.space = space
        self._add_walls()
        self.block_bodies: list[pymunk.Body] = []
        self.block_shapes: list[list[pymunk.Shape]] = []
        self.block_parts: list[Part] = []
        for spec in self.blocks:
            self._add_block(spec)
        self.robot = Robot(space, embodiment)
        for shapes in self.block_shapes:
            for shape in shapes:
                shape.cache_bb()
        for shape in self.robot.shapes:
            shape.cache_bb()
        # The boxed nodes' shapes, robot first; a node of one shape is read directly.
        self._node_shapes = [self.robot.shapes, *self.block_shapes]
        self._single_node_shapes = [shapes[0] for shapes in self._node_shapes if len(shapes) == 1]
        if len(self._single_node_shapes) != len(self._node_shapes):
            self._single_node_shapes = None

    def _add_walls(self) -> None:
        a, t = ARENA_HALF_WIDTH, WALL_THICKNESS
        static = self.space.static_body
        for x0, y0, x1, y1 in (
            (-a - t, -a - t, -a, a + t),
            (a, -a - t, a + t, a + t),
            (-a - t, -a - t, a + t, -a),
            (-a - t, a, a + t, a + t),
        ):
            wall = pymunk.Poly(static, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
            wall.friction = SURFACE_FRICTION
            self.space.add(wall)

    def _add_block(self, spec: BlockSpec) -> None:
        body = pymunk.Body()
        body.position = (spec.x, spec.y)
        body.angle = spec.angle
        self.space.add(body)
        outline = block_outline(spec.shape, spec.size)
        if spec.shape == "circle":
            shapes = [pymunk.Circle(body, spec.size)]
            shapes[0].mass = BLOCK_MASS
        else:
            pieces = convex_parts(outline, star=spec.shape == "star")
            total = sum(polygon_area(p) for p in pieces)
            shapes = []
            for piece in pieces:
                shape = pymunk.Poly(body, piece.tolist())
                shape.mass = BLOCK_MASS * polygon_area(piece) / total
                shapes.append(shape)
        for shape in shapes:
            shape.friction = SURFACE_FRICTION
        self.space.add(*shapes)
        slide = pymunk.PivotJoint(self.space.static_body, body, (0, 0), (0, 0))
        slide.max_bias = 0.0
        slide.max_force = BLOCK_SLIDE_MAX_FORCE
        spin = pymunk.GearJoint(self.space.static_body, body, 0.0, 1.0)
        spin.max_bias = 0.0
        spin.max_force = BLOCK_SPIN_MAX_FORCE
        self.space.add(slide, spin)
        self.block_bodies.append(body)
        self.block_shapes.append(shapes)
        self.block_parts.append(Part(body, outline, spec.colour))

    # --- dynamics ---

    def step(self, action: Sequence[float]) -> None:
        """Advance one environment step (STEP_SECONDS) under an action of finite
        floats (see :meth:`Robot.command`)."""
        self.robot.command(action)
        step = self.space.step
        for _ in range(SUBSTEPS):
            step(SUBSTEP_SECONDS)

    # --- queries ---

    def robot_pose(self) -> tuple[float, float, float]:
        body = self.robot.body
        x, y = body.position
        return x, y, body.angle

    def block_positions(self) -> list[tuple[float, float]]:
        """Block centres; pymunk's Vec2d is a tuple ``(x, y)``."""
        return [body.position for body in self.block_bodies]

    def block_bounds(self) -> list[tuple[float, float, float, float]]:
        """Each block's axis-aligned world box ``(x_min, y_min, x_max, y_max)``."""
        return [_union_bounds(shapes) for shapes in self.block_shapes]

    def node_bounds(self) -> list[tuple[float, float, float, float]]:
        """The robot's world box, then each block's (:meth:`block_bounds`), in one list
        (the environment reads them every step)."""
        singles = self._single_node_shapes
        if singles is not None:
            return [shape.bb for shape in singles]
        return [_union_bounds(shapes) for shapes in self._node_shapes]

    def parts(self) -> list[Part]:
        """Everything to draw, back to front: blocks, then the robot."""
        return self.block_parts + self.robot.parts


def _union_bounds(shapes: Sequence[pymunk.Shape]) -> tuple[float, float, float, float]:
    # pymunk's BB is already the tuple (left, bottom, right, top); this runs every step.
    if len(shapes) == 1:
        return shapes[0].bb
    x0, y0, x1, y1 = shapes[0].bb
    for shape in shapes[1:]:
        left, bottom, right, top = shape.bb
        if left < x0:
            x0 = left
        if bottom < y0:
            y0 = bottom
        if right > x1:
            x1 = right
        if top > y1:
            y1 = top
    return (x0, y0, x1, y1)
