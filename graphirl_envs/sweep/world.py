"""The pymunk world of SweepToTop: arena, top-down friction, blocks and embodiments.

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

# --- timing and solver -------------------------------------------------------------
STEP_SECONDS = 0.125
SUBSTEPS = 10
SUBSTEP_SECONDS = STEP_SECONDS / SUBSTEPS
SOLVER_ITERATIONS = 10
COLLISION_SLOP = 0.01

# --- arena and goal ----------------------------------------------------------------
ARENA_HALF_WIDTH = 1.1
WALL_THICKNESS = 0.5  # thick walls: nothing can tunnel through them at these speeds
SURFACE_FRICTION = 0.5  # walls, blocks and robot bodies (fingers are grippier)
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
BLOCK_SHAPES = ("square", "circle", "pentagon", "hexagon", "triangle", "star")
BLOCK_COLOURS = ("red", "green", "blue", "yellow")
# Ground friction, as constraints to the static body that can push back at most this
# hard; with their tiny mass, blocks stop as soon as nothing pushes them.
BLOCK_SLIDE_MAX_FORCE = 1.5
BLOCK_SPIN_MAX_FORCE = 0.1
STAR_OUTER_RATIO = 1.3
STAR_INNER_RATIO = 0.5
CIRCLE_OUTLINE_VERTICES = 40

# --- robot -------------------------------------------------------------------------
ROBOT_START = (0.0, -0.6)
ROBOT_MASS = 1.0
ROBOT_DRIVE_MAX_FORCE = 5.0
ROBOT_TURN_MAX_FORCE = 1.0
ROBOT_TURN_MAX_BIAS = 2.5
MAX_SPEED = 0.8  # forward speed command a0 is clipped to +-MAX_SPEED units/s
TURN_GAIN = 40.0  # turn rate command is TURN_GAIN * a1 rad/s ...
MAX_TURN_RATE = 2.5  # ... saturating here
STICK_THICKNESS = 0.10
GRIPPER_RADIUS = 0.2
FINGER_THICKNESS = 0.05
FINGER_UPPER_LENGTH = 0.22
FINGER_FOREARM_LENGTH = 0.14
FINGER_BEND = math.pi / 8  # the forearm is bent inward by this much
FINGER_HINGE = (0.09, 0.02)  # right finger's hinge on the body; the left one mirrors it
FINGER_MASS = 0.125
FINGER_FRICTION = 5.0
FINGER_MAX_FORCE = 4.0
FINGER_OPEN_ANGLE = math.pi / 8  # outward rotation of a fully open finger
FINGER_MAX_RATE = 1.0  # rad/s
FINGER_GAIN = 10.0  # 1/s: the finger servo's rate per radian of error (up to the max rate)
ROBOT_GROUP = 1  # collision group: the robot's parts never collide with each other
STRAIGHT_TURN_EPS = 1e-9  # rad per step below which the robot is driven in a straight line


@dataclass(frozen=True)
class Embodiment:
    """An embodiment's name, action size and body (a stick's length, or a gripper)."""

    name: str
    action_dim: int
    stick_length: float | None  # None: the circular gripper with two fingers

    @property
    def is_gripper(self) -> bool:
        return self.stick_length is None


EMBODIMENTS = {
    "Gripper": Embodiment("Gripper", 3, None),
    "ShortStick": Embodiment("ShortStick", 2, 0.30),
    "MediumStick": Embodiment("MediumStick", 2, 0.60),
    "LongStick": Embodiment("LongStick", 2, 1.60),
}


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


# --- pure geometry of the parts ----------------------------------------------------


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


def finger_polygons(side: int) -> list[np.ndarray]:
    """A finger's upper arm and forearm in the finger's frame (hinge at the origin).

    ``side`` is +1 for the right finger, -1 for the left. The upper arm points along
    +y; the forearm continues from its tip, bent toward the other finger.
    """
    t, upper, fore = FINGER_THICKNESS, FINGER_UPPER_LENGTH, FINGER_FOREARM_LENGTH
    upper_arm = np.array([[-t / 2, 0.0], [t / 2, 0.0], [t / 2, upper], [-t / 2, upper]])
    # The forearm hinges on the upper arm's outer top corner, extending inward (-side).
    bend = side * FINGER_BEND  # positive angles turn counter-clockwise, i.e. toward -x
    c, s = math.cos(bend), math.sin(bend)
    rotation = np.array([[c, -s], [s, c]])
    forearm_local = np.array([[0.0, 0.0], [-side * t, 0.0], [-side * t, fore], [0.0, fore]])
    forearm = forearm_local @ rotation.T + np.array([side * t / 2, upper])
    return [upper_arm, _counter_clockwise(forearm)]


def _signed_area(polygon: np.ndarray) -> float:
    """Shoelace formula: positive for counter-clockwise vertices."""
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(x[:-1] @ y[1:] - x[1:] @ y[:-1] + x[-1] * y[0] - x[0] * y[-1])


def _counter_clockwise(polygon: np.ndarray) -> np.ndarray:
    return polygon if _signed_area(polygon) > 0 else polygon[::-1].copy()


def polygon_area(polygon: np.ndarray) -> float:
    return abs(_signed_area(polygon))


# --- the simulated world -----------------------------------------------------------


@dataclass(frozen=True)
class Part:
    """Something to draw: a polygon fixed to a body, with a semantic colour name."""

    body: pymunk.Body
    outline: np.ndarray  # (V, 2) in the body's frame
    colour: str


class Robot:
    """A non-holonomic robot driven through a kinematic control body.

    The control body moves at the commanded speed along the robot's heading and turns
    at the commanded rate; a pivot joint and a gear joint of limited force drag the
    robot after it, so the robot accelerates, turns and pushes with bounded effort.

    The pivot joint (max_force 5, max_bias 0) matches velocities only: it holds the
    robot's centre to the velocity of its anchor on the control body, and acts at
    that centre, so it exerts no torque. The gear joint (max_force 1, i.e. at most 1
    unit of torque; max_bias 2.5) turns the robot with the control body and alone
    holds its heading. A push whose drag turns the robot harder than that makes it
    yaw: the LongStick driving straight at blocks in the slots -0.8, -0.32 and 0.16
    meets about 1.4 (each block's ground friction of 1.5 at its lever arm), so its
    left end lags and it turns counter-clockwise. These are X-MAGICAL's forces,
    absolute values (nothing in X-MAGICAL scales them by mass or size).
    """

    def __init__(self, space: pymunk.Space, embodiment: Embodiment):
        self.embodiment = embodiment
        self.body = pymunk.Body()
        self.body.position = ROBOT_START
        space.add(self.body)
        self.shapes: list[pymunk.Shape] = []
        self.parts: list[Part] = []
        if embodiment.is_gripper:
            base = pymunk.Circle(self.body, GRIPPER_RADIUS)
            outline = block_outline("circle", GRIPPER_RADIUS)
        else:
            half_length, half_thickness = embodiment.stick_length / 2, STICK_THICKNESS / 2
            outline = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * (half_length, half_thickness)
            base = pymunk.Poly(self.body, outline.tolist())
        base.mass = ROBOT_MASS
        self._add_shape(space, base, SURFACE_FRICTION)
        self.parts.append(Part(self.body, outline, "robot"))

        self.control_body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.control_body.position = ROBOT_START
        space.add(self.control_body)
        drive = pymunk.PivotJoint(self.control_body, self.body, (0, 0), (0, 0))
        drive.max_bias = 0.0  # a pure velocity servo: no pull back toward the control body
        drive.max_force = ROBOT_DRIVE_MAX_FORCE
        steer = pymunk.GearJoint(self.control_body, self.body, 0.0, 1.0)
        steer.error_bias = 0.0
        steer.max_bias = ROBOT_TURN_MAX_BIAS
        steer.max_force = ROBOT_TURN_MAX_FORCE
        space.add(drive, steer)
        # command() moves the drive's anchor (speed / turn rate) when it changes; the steering stays as set here.
        self.drive_joint = drive
        self.steer_joint = steer
        # What the control body was last set to, so that command() only sets what
        # changes (a kinematic body keeps its velocities; joints cannot change them).
        self._control_turn_rate = 0.0
        self._control_anchor_x = 0.0
        self._control_still = True  # control body's velocity is (0, 0)

        self._finger_target = FINGER_OPEN_ANGLE  # the servos' opening; they start open
        self.finger_bodies: list[pymunk.Body] = []
        self._finger_servos: list[pymunk.GearJoint] = []
        self._finger_sides: list[int] = []
        if embodiment.is_gripper:
            for side in (-1, 1):
                self._add_finger(space, side)
        self.parts.append(Part(self.body, _heading_marker(embodiment), "robot_marker"))

    def _add_shape(self, space: pymunk.Space, shape: pymunk.Shape, friction: float) -> None:
        shape.friction = friction
        shape.filter = pymunk.ShapeFilter(group=ROBOT_GROUP)
        space.add(shape)
        self.shapes.append(shape)

    def _add_finger(self, space: pymunk.Space, side: int) -> None:
        hinge = (side * FINGER_HINGE[0], FINGER_HINGE[1])
        finger = pymunk.Body()
        finger.position = self.body.local_to_world(hinge)
        # Left fingers open counter-clockwise (positive), right ones clockwise.
        open_angle = -side * FINGER_OPEN_ANGLE
        finger.angle = self.body.angle + open_angle
        space.add(finger)
        polygons = finger_polygons(side)
        total_area = sum(polygon_area(p) for p in polygons)
        for polygon in polygons:
            shape = pymunk.Poly(finger, polygon.tolist())
            shape.mass = FINGER_MASS * polygon_area(polygon) / total_area
            self._add_shape(space, shape, FINGER_FRICTION)
            self.parts.append(Part(finger, polygon, "robot"))

        hinge_joint = pymunk.PivotJoint(self.body, finger, hinge, (0, 0))
        hinge_joint.error_bias = 0.0
        limits = pymunk.RotaryLimitJoint(self.body, finger, min(0.0, open_angle), max(0.0, open_angle))
        limits.error_bias = 0.0
        # A gear joint whose phase is the target angle is a position servo; its error
        # bias is set so that it closes FINGER_GAIN of the error per second.
        servo = pymunk.GearJoint(self.body, finger, open_angle, 1.0)
        servo.error_bias = (1.0 - FINGER_GAIN * SUBSTEP_SECONDS) ** (1.0 / SUBSTEP_SECONDS)
        servo.max_bias = FINGER_MAX_RATE
        servo.max_force = FINGER_MAX_FORCE
        space.add(hinge_joint, limits, servo)
        self.finger_bodies.append(finger)
        self._finger_servos.append(servo)
        self._finger_sides.append(side)

    def command(self, action: Sequence[float]) -> None:
        """Set up the control body for the next environment step.

        ``action`` holds finite floats; each is clipped to its own range here (speed,
        turn rate, finger opening), so clipping them to [-1, 1] first changes
        nothing. Driving at speed v while turning at rate w is a rotation about the
        instantaneous centre of rotation, v / w to the robot's left. A control body
        turning at w, with the drive joint's anchor at that distance to its right,
        moves the anchor along the unicycle's arc for the whole step, so pymunk
        needs no Python between substeps.

        The joints match velocities, not positions (the drive's max_bias is 0, and
        the heading is re-anchored every step), so only the control body's angle
        and velocities matter; its position is never used and is left where
        pymunk's integration takes it. This runs every step: it sets only what
        changed since the last call.
        """
        speed = min(max(action[0], -MAX_SPEED), MAX_SPEED)
        turn_rate = min(max(TURN_GAIN * action[1], -MAX_TURN_RATE), MAX_TURN_RATE)
        control = self.control_body
        angle = self.body.angle
        control.angle = angle  # re-anchored every step, so a blocked turn cannot wind up
        if turn_rate != self._control_turn_rate:
            control.angular_velocity = turn_rate
            self._control_turn_rate = turn_rate
        if abs(turn_rate) * STEP_SECONDS < STRAIGHT_TURN_EPS:
            control.velocity = (-math.sin(angle) * speed, math.cos(angle) * speed)
            self._control_still = False
            anchor_x = 0.0
        else:
            if not self._control_still:
                control.velocity = (0.0, 0.0)
                self._control_still = True
            anchor_x = speed / turn_rate  # signed; the centre is on the left for > 0
        if anchor_x != self._control_anchor_x:
            self.drive_joint.anchor_a = (anchor_x, 0.0)
            self._control_anchor_x = anchor_x
        if self._finger_servos:
            opening = min(max(FINGER_OPEN_ANGLE - action[2], 0.0), FINGER_OPEN_ANGLE)
            if opening != self._finger_target:
                for servo, side in zip(self._finger_servos, self._finger_sides):
                    servo.phase = -side * opening
                self._finger_target = opening

    def finger_opening(self) -> float:
        """Mean outward angle of the fingers: 0 closed, pi/8 fully open; 0 for sticks."""
        if not self.finger_bodies:
            return 0.0
        left, right = self.finger_bodies
        return 0.5 * ((left.angle - self.body.angle) - (right.angle - self.body.angle))


def _heading_marker(embodiment: Embodiment) -> np.ndarray:
    """A small triangle near the robot's front edge, so images show which way it faces."""
    if embodiment.is_gripper:
        tip, half_base, base_y = 0.17, 0.06, 0.07
    else:
        tip, half_base, base_y = 0.035, 0.04, -0.035
    return np.array([[-half_base, base_y], [half_base, base_y], [0.0, tip]])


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
