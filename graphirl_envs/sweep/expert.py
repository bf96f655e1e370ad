"""Scripted experts for SweepToTop, for all four embodiments.

The expert reads the simulator (``env.unwrapped.world``) and pushes the blocks up into
the goal band, a group at a time: the LongStick sweeps the whole row at once, the
MediumStick takes neighbouring blocks in pairs, the ShortStick and the Gripper (which
cups a block between its open fingers) one at a time. Each group is a cycle of
phases:

- ``push``: drive up, steering to keep the group on the pushing face, until every
  block of the group is inside the goal band;
- ``retreat``: reverse straight down, away from the delivered blocks;
- ``swing``: reverse along an S-curve onto the next group's push line, once a
  simulated run of that manoeuvre shows it clears every block;
- ``approach``: the fallback when no swing is clear: drive to a staging point below
  the group where the robot can turn on the spot, and face +y.

So its demonstrations show steady task progress: blocks rise into the goal one group
after another, and the robot never drags a delivered block back out.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from graphirl_envs.geometry import segment_point_distance
from graphirl_envs.sweep.physics import COLLISION_SLOP, STEP_SECONDS
from graphirl_envs.sweep.robot import (
    FINGER_HINGE,
    FINGER_OPEN_ANGLE,
    GRIPPER_RADIUS,
    MAX_SPEED,
    MAX_TURN_RATE,
    ROBOT_DRIVE_MAX_FORCE,
    ROBOT_START,
    ROBOT_TURN_MAX_FORCE,
    TURN_GAIN,
    finger_polygons,
)
from graphirl_envs.sweep.world import ARENA_HALF_WIDTH, GOAL_BAND, SweepWorld

GOAL_MARGIN = 0.015  # a block counts as delivered this far inside the band's lower edge
CLEARANCE = 0.04  # free space kept between the robot and blocks it is not pushing
POSITION_TOLERANCE = 0.04
HEADING_TOLERANCE = 0.18  # rad off +y at which a push may start
PUSH_HEADING_LIMIT = 0.4  # the push steers within this angle of straight up
PUSH_LOOKAHEAD = 0.3  # in contact, steer as if aiming at a point this far ahead
STALL_STEPS = 10  # pushing this long without the group rising means it is stuck
MAX_RESTAGES = 3  # after this many failed pushes a block is given up
WALL_MARGIN = 0.03
APPROACH_TURN_LIMIT = 1.2  # rad; an approach turning more than this stops to turn
SWING_GAIN = 3.0  # rad of heading per unit of lateral error during a swing
SWING_LEAN_LIMITS = (0.5, 0.8, 1.1, 1.4)  # steepnesses of the swings tried
SWING_MAX_STEPS = 24
SWING_SUBSTEPS = 2  # integration steps per env step when a swing is simulated
SWING_CLEARANCE = 0.02  # a simulated swing may pass this close to a block's outer radius
FOOTPRINT_SPACING = 0.03
FINGER_OPEN_SECONDS = 0.4  # how long the Gripper's fingers take to open fully


@dataclass(frozen=True)
class PusherGeometry:
    """What the expert needs to know about an embodiment's shape, in its frame."""

    face_half_width: float  # a group's centres must fit within this of the robot's axis
    front: float  # how far the robot reaches ahead of its centre
    face_depth: float  # how far ahead of its centre it touches what it pushes
    side: float  # half the robot's width across its heading
    sweep_radius: float  # the farthest point of the robot from its centre
    max_angular_acceleration: float  # rad/s^2 its steering joint can give it
    max_acceleration: float  # units/s^2 its drive joint can give it
    footprint: np.ndarray  # (P, 2) points along its outline, fingers closed


def pusher_geometry(world: SweepWorld) -> PusherGeometry:
    """Measure the robot of ``world`` as built (fingers open) and with fingers closed."""
    body = world.robot.body
    outlines = [
        np.array([tuple(body.world_to_local(part.body.local_to_world(tuple(v)))) for v in part.outline])
        for part in world.robot.parts
    ]
    built = np.concatenate([densify(outline, FOOTPRINT_SPACING) for outline in outlines])
    front = float(built[:, 1].max())
    side = float(np.abs(built[:, 0]).max())
    sweep = float(np.hypot(built[:, 0], built[:, 1]).max())
    if world.embodiment.is_gripper:
        # The open fingers form a cup that holds a block against the disc; closed,
        # they tuck in, which is how the Gripper swings between pushes.
        face, depth = 0.10, GRIPPER_RADIUS
        closed = [part.outline for part in world.robot.parts if part.body is body]
        for side_sign in (-1, 1):
            hinge = np.array([side_sign * FINGER_HINGE[0], FINGER_HINGE[1]])
            closed += [polygon + hinge for polygon in finger_polygons(side_sign)]
        footprint = np.concatenate([densify(outline, FOOTPRINT_SPACING) for outline in closed])
    else:
        # Centres at least this far inside the stick's ends push stably.
        face, depth = world.embodiment.stick_length / 2 - 0.055, front
        footprint = built
    bodies = [body, *world.robot.finger_bodies]
    moment = sum(b.moment for b in bodies)
    mass = sum(b.mass for b in bodies)
    return PusherGeometry(
        face, front, depth, side, sweep, ROBOT_TURN_MAX_FORCE / moment, ROBOT_DRIVE_MAX_FORCE / mass, footprint
    )


def densify(polygon: np.ndarray, spacing: float) -> np.ndarray:
    """Points along a closed polygon's edges, at most ``spacing`` apart."""
    points = []
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0)):
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / spacing)))
        points.append(a + (b - a) * (np.arange(n)[:, None] / n))
    return np.concatenate(points)


def wrap_angle(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def turn_rate_towards(target: float, heading: float, max_angular_acceleration: float) -> float:
    """Turn rate that removes the heading error in one step, or as fast as the robot
    can turn and still stop in time (a heavy stick cannot spin up or down quickly)."""
    error = wrap_angle(target - heading)
    rate = min(abs(error) / STEP_SECONDS, math.sqrt(2.0 * max_angular_acceleration * abs(error)), MAX_TURN_RATE)
    return math.copysign(rate, error)


def swing_heading(x: float, line_x: float, lean_limit: float) -> float:
    """Heading for a reversing robot to join the vertical line ``x = line_x``.

    Reversing with heading h moves the robot along (sin h, -cos h): lean toward the
    line, at most ``lean_limit``, and straighten out on arrival.
    """
    return min(max(SWING_GAIN * (line_x - x), -lean_limit), lean_limit)


def plan_groups(xs: list[float], face_half_width: float, start_x: float) -> list[list[int]]:
    """Split blocks (by x) into runs a pusher can take at once, in a short visiting order."""
    order = sorted(range(len(xs)), key=lambda i: xs[i])
    groups: list[list[int]] = []
    for i in order:
        if groups and (xs[i] - xs[groups[-1][0]]) / 2 <= face_half_width + 1e-9:
            groups[-1].append(i)
        else:
            groups.append([i])

    def travel(sequence):
        centres = [start_x] + [(xs[g[0]] + xs[g[-1]]) / 2 for g in sequence]
        legs = [abs(b - a) for a, b in zip(centres, centres[1:])]
        # The first leg is cheap: the robot starts well below the row, free to drive
        # diagonally; later legs start above it, behind a retreat.
        return 0.5 * legs[0] + sum(legs[1:])

    return list(min(itertools.permutations(groups), key=travel))


def narrowest_extent(outline: np.ndarray) -> float:
    """The smallest height of the outline's bounding box over its rotations.

    The narrowest rotation lays a side of the convex hull flat, so the height is
    taken across the normal of every pair of outline points.
    """
    i, j = np.triu_indices(len(outline), k=1)
    edges = outline[j] - outline[i]
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    edges, lengths = edges[lengths > 0], lengths[lengths > 0]  # repeated points have no normal
    normals = np.stack([-edges[:, 1], edges[:, 0]]) / lengths
    return float(np.ptp(outline @ normals, axis=0).min())


class SweepToTopExpert:
    """A scripted policy for any SweepToTop env (wrapped or not).

    Call :meth:`reset` after every ``env.reset()``, then :meth:`act` before every
    ``env.step()``. ``noise_scale`` adds Gaussian noise to the commands, as a fraction
    of each command's full range (0.8 units/s of speed, 2.5 rad/s of turn rate, pi/8
    of finger opening), drawn from a generator seeded with ``seed``.

    ``repush_cupped`` and ``tall_blocks_last`` (attributes, on by default; off in
    the demonstration generator, :meth:`as_recorded`, so that the shipped rewards'
    data sets still rebuild bit for bit): the first pushes again a block that a
    Gripper's retreat dragged back out wedged between its fingers; the second pushes
    a block too tall for the band in any orientation (a star above about 1.2 times
    nominal) after the others, which could otherwise take every push of the episode.
    """

    repush_cupped = True
    tall_blocks_last = True

    @classmethod
    def as_recorded(cls, env: gym.Env, noise_scale: float = 0.0, seed: int | None = None) -> SweepToTopExpert:
        """The expert as it recorded (and scored) the shipped rewards: both fixes off."""
        expert = cls(env, noise_scale=noise_scale, seed=seed)
        expert.repush_cupped = expert.tall_blocks_last = False
        return expert

    def __init__(self, env: gym.Env, noise_scale: float = 0.0, seed: int | None = None):
        if not math.isfinite(noise_scale) or noise_scale < 0:
            raise ValueError(f"noise_scale must be a finite non-negative number, got {noise_scale}")
        self.env = env
        self.noise_scale = float(noise_scale)
        self._rng = np.random.default_rng(seed)
        self._unwrapped = env.unwrapped
        self._action_dim = env.action_space.shape[0]
        self._world: SweepWorld | None = None

    # A copied env rebuilds its simulator (SweepToTopEnv.__getstate__): a copied expert
    # follows the copy of its env rather than carrying a simulator of its own.
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_world"] = None
        state["_followed_env_world"] = self._world is not None and self._world is self._unwrapped._world
        return state

    def __setstate__(self, state: dict) -> None:
        follows = state.pop("_followed_env_world")
        self.__dict__.update(state)
        if follows:
            self._world = self._unwrapped.world

    # --- public API ---

    def reset(self) -> None:
        """Plan the episode from the freshly reset simulator."""
        world = self._unwrapped.world
        self._world = world
        self._geometry = pusher_geometry(world)
        self._block_radius = np.array([np.hypot(*part.outline.T).max() for part in world.block_parts])
        xs = [x for x, _ in world.block_positions()]
        self._groups = plan_groups(xs, self._geometry.face_half_width, ROBOT_START[0])
        if self.tall_blocks_last:
            # One may count only while pressed into the top wall: whatever happens to
            # it, the other blocks are in first.
            room = ARENA_HALF_WIDTH - GOAL_BAND[1] + COLLISION_SLOP
            tall = {i for i, part in enumerate(world.block_parts) if narrowest_extent(part.outline) > room}
            self._groups.sort(key=lambda group: bool(tall & set(group)))
        self._given_up: set[int] = set()
        self._restages = [0] * len(xs)
        self._phase = "approach"
        self._pushing: list[int] = []
        self._best_height = -math.inf
        self._steps_without_progress = 0
        self._swing_steps = 0
        self._swing_lean = 0.0

    def act(self) -> np.ndarray:
        """The next action, from the current simulator state."""
        if self._world is None or self._unwrapped.world is not self._world:
            raise RuntimeError("SweepToTopExpert.reset() must be called after every env.reset()")
        speed, turn_rate = self._command()
        # Target opening is pi/8 - a2: 0 holds the fingers open, 1 closes them.
        finger = 1.0 if self._phase == "swing" else 0.0
        if self.noise_scale > 0:
            noise = self._rng.normal(0.0, self.noise_scale, size=3)
            speed += noise[0] * MAX_SPEED
            turn_rate += noise[1] * MAX_TURN_RATE
            finger += noise[2] * FINGER_OPEN_ANGLE
        action = [speed, turn_rate / TURN_GAIN, finger][: self._action_dim]
        return np.clip(np.array(action, dtype=np.float32), -1.0, 1.0)

    @property
    def phase(self) -> str:
        """The current phase: ``push``, ``retreat``, ``swing``, ``approach`` or ``done``."""
        return self._phase

    # --- decision making ---

    def _pending(self) -> list[int]:
        floor = GOAL_BAND[1] + GOAL_MARGIN
        bounds = self._world.block_bounds()
        return [i for i, (_, y0, _, _) in enumerate(bounds) if y0 < floor and i not in self._given_up]

    def _current_group(self, pending: list[int]) -> list[int]:
        for group in self._groups:
            members = [i for i in group if i in pending]
            if members:
                return members
        return []

    def _command(self) -> tuple[float, float]:
        pending = self._pending()
        if self._phase == "push" and not set(self._pushing) & set(pending):
            self._phase = "retreat"  # delivered: back off before anything else
        group = self._current_group(pending)
        pose = self._world.robot_pose()
        if not group:
            self._phase = "done"
            return 0.0, 0.0
        if self._phase == "push" and (self._push_lost(pose, group) or self._stalled(group)):
            for i in group:
                self._restages[i] += 1
                if self._restages[i] >= MAX_RESTAGES:
                    self._given_up.add(i)
            self._phase = "retreat"
            return self._command()
        if self._phase in ("retreat", "done"):
            lean_limit = self._plan_swing(pose, group)
            if lean_limit is not None:
                self._phase, self._swing_steps, self._swing_lean = "swing", 0, lean_limit
            elif self._clear_to_approach(pose, group) or self._at_bottom(pose):
                self._phase = "approach"
        if self._phase == "swing" and (self._swing_steps > SWING_MAX_STEPS or self._at_bottom(pose)):
            self._phase = "approach"
        if self._phase in ("approach", "swing") and self._ready_to_push(pose, group):
            self._phase = "push"
            self._pushing = list(group)
            self._best_height = -math.inf
            self._steps_without_progress = 0
        if self._phase == "push":
            return self._push(pose, group)
        if self._phase == "retreat":
            return self._retreat(pose)
        if self._phase == "swing":
            self._swing_steps += 1
            return self._swing(pose, group)
        return self._approach(pose, group)

    # --- geometry of a group ---

    def _target_x(self, group: list[int], robot_x: float) -> float:
        """Where along x the robot should push from: every centre of the group must lie
        within the pushing face, with a quarter of the slack kept on each side."""
        positions = self._world.block_positions()
        xs = [positions[i][0] for i in group]
        face = self._geometry.face_half_width
        low, high = max(xs) - face, min(xs) + face
        if low <= high:
            slack = 0.25 * (high - low)
            x = min(max(robot_x, low + slack), high - slack)
        else:
            x = (low + high) / 2
        reach_x = ARENA_HALF_WIDTH - self._geometry.side - WALL_MARGIN
        return min(max(x, -reach_x), reach_x)

    def _group_bottom(self, group: list[int]) -> float:
        bounds = self._world.block_bounds()
        return min(bounds[i][1] for i in group)

    def _staging_point(self, group: list[int]) -> np.ndarray:
        """Below the group, as high as possible while the robot can still turn there."""
        g = self._geometry
        x = self._target_x(group, self._world.robot_pose()[0])
        y = self._group_bottom(group) - g.front - CLEARANCE
        for (bx, by), radius in zip(self._world.block_positions(), self._block_radius):
            need = g.sweep_radius + radius + CLEARANCE + 1e-3
            dx = abs(bx - x)
            if dx < need:
                y = min(y, by - math.sqrt(need**2 - dx**2))
        return np.array([x, max(y, self._lowest_turn_y())])

    def _lowest_turn_y(self) -> float:
        return -ARENA_HALF_WIDTH + self._geometry.sweep_radius + WALL_MARGIN

    def _turn_is_safe(self, point: np.ndarray) -> bool:
        """Whether the robot can spin on the spot here without touching any block."""
        distances = np.hypot(*(np.asarray(self._world.block_positions()) - point).T)
        return bool(np.all(distances >= self._geometry.sweep_radius + self._block_radius + CLEARANCE))

    def _footprint_is_clear(self, x: float, y: float, heading: float, blocks: np.ndarray) -> bool:
        c, s = math.cos(heading), math.sin(heading)
        local = self._geometry.footprint
        px = x + c * local[:, 0] - s * local[:, 1]
        py = y + s * local[:, 0] + c * local[:, 1]
        inner = ARENA_HALF_WIDTH - 0.01
        if np.abs(px).max() > inner or np.abs(py).max() > inner:
            return False
        gaps = np.hypot(px[:, None] - blocks[None, :, 0], py[:, None] - blocks[None, :, 1])
        return bool(np.all(gaps >= self._block_radius + SWING_CLEARANCE))

    # --- phase transitions ---

    def _ready_to_push(self, pose, group) -> bool:
        """Facing up, below the group and close enough to its axis to steer onto it."""
        x, y, heading = pose
        if abs(wrap_angle(heading)) > HEADING_TOLERANCE:
            return False
        gap = self._group_bottom(group) - (y + self._geometry.front)
        if gap < 0:
            # Already on the face (a Gripper's retreat can drag a block wedged between
            # its fingers back out): push it up again from here.
            return (self.repush_cupped and self._world.embodiment.is_gripper
                    and abs(self._target_x(group, x) - x) <= POSITION_TOLERANCE and not self._push_lost(pose, group))
        return abs(self._target_x(group, x) - x) <= POSITION_TOLERANCE + 0.3 * gap

    def _push_lost(self, pose, group) -> bool:
        """A block of the group slipped past the face, or sits off its end at contact."""
        x, y, heading = pose
        c, s = math.cos(heading), math.sin(heading)
        positions = self._world.block_positions()
        depth = self._geometry.face_depth
        for i in group:
            dx, dy = positions[i][0] - x, positions[i][1] - y
            ahead = -s * dx + c * dy
            lateral = c * dx + s * dy
            if ahead < depth:
                return True
            near = ahead < depth + 2.0 * self._block_radius[i]
            if near and abs(lateral) > self._geometry.face_half_width + 0.5 * self._block_radius[i]:
                return True
        return False

    def _stalled(self, group) -> bool:
        height = self._group_bottom(group)
        if height > self._best_height + 0.005:
            self._best_height = height
            self._steps_without_progress = 0
        else:
            self._steps_without_progress += 1
        return self._steps_without_progress >= STALL_STEPS

    def _clear_to_approach(self, pose, group) -> bool:
        """Room to turn here, and a straight free line to the staging point."""
        x, y, _ = pose
        here = np.array([x, y])
        if not self._turn_is_safe(here):
            return False
        target = self._staging_point(group)
        # Driving along the segment, the robot sweeps its half-width to either side;
        # its ends only matter where it turns, which the turn checks cover.
        for position, radius in zip(self._world.block_positions(), self._block_radius):
            need = self._geometry.side + radius + CLEARANCE
            if segment_point_distance(here, target, position) < need:
                return False
        return True

    def _plan_swing(self, pose, group) -> float | None:
        """Simulate swings of a few steepnesses on a unicycle model; return the lean
        limit of the quickest that reaches a push start with the robot's outline clear
        of every block and wall, or None."""
        if self._geometry.max_angular_acceleration < MAX_TURN_RATE / STEP_SECONDS:
            return None  # a stick this heavy cannot follow the S-curve's quick turns
        best, best_steps = None, SWING_MAX_STEPS + 1
        for lean_limit in SWING_LEAN_LIMITS:
            steps = self._simulate_swing(pose, group, lean_limit)
            if steps is not None and steps < best_steps:
                best, best_steps = lean_limit, steps
        return best

    def _simulate_swing(self, pose, group, lean_limit: float) -> int | None:
        """Steps a swing would take to reach a push start, or None if it would touch
        something. The model starts from the robot's current speed and accelerates it
        no harder than the drive joint can; turns follow the commanded rate."""
        x, y, heading = pose
        body = self._world.robot.body
        speed = -math.sin(heading) * body.velocity.x + math.cos(heading) * body.velocity.y
        max_change = self._geometry.max_acceleration * STEP_SECONDS / SWING_SUBSTEPS
        blocks = np.asarray(self._world.block_positions())
        line_x = self._target_x(group, x)
        bottom = self._group_bottom(group)
        dt = STEP_SECONDS / SWING_SUBSTEPS
        for step in range(1, SWING_MAX_STEPS + 1):
            rate = self._turn_towards(swing_heading(x, line_x, lean_limit), heading)
            for _ in range(SWING_SUBSTEPS):
                speed = max(speed - max_change, -MAX_SPEED)
                heading += rate * dt
                x -= speed * math.sin(heading) * dt
                y += speed * math.cos(heading) * dt
                if not self._footprint_is_clear(x, y, heading, blocks):
                    return None
            ready = (
                abs(wrap_angle(heading)) <= HEADING_TOLERANCE / 2
                and abs(line_x - x) <= POSITION_TOLERANCE
                and y + self._geometry.front < bottom - CLEARANCE
            )
            if ready:
                return step
        return None

    def _at_bottom(self, pose) -> bool:
        """As low as the robot can go while still able to turn clear of the wall."""
        return pose[1] <= self._lowest_turn_y()

    # --- controllers: each returns (speed units/s, turn rate rad/s) ---

    def _turn_towards(self, target: float, heading: float) -> float:
        return turn_rate_towards(target, heading, self._geometry.max_angular_acceleration)

    def _push(self, pose, group) -> tuple[float, float]:
        x, y, heading = pose
        offset = x - self._target_x(group, x)
        gap = max(self._group_bottom(group) - (y + self._geometry.face_depth), 0.0)
        # Aim at the push point: gentle while far, firmer in contact.
        target_heading = math.atan2(offset, gap + PUSH_LOOKAHEAD)
        target_heading = min(max(target_heading, -PUSH_HEADING_LIMIT), PUSH_HEADING_LIMIT)
        speed = MAX_SPEED
        if self._world.embodiment.is_gripper and self._world.robot.finger_opening() < 0.9 * FINGER_OPEN_ANGLE:
            # Reach the block no sooner than the fingers are open again.
            speed = min(speed, max(gap - self._geometry.front + self._geometry.face_depth, 0.0) / FINGER_OPEN_SECONDS)
        return speed, self._turn_towards(target_heading, heading)

    def _retreat(self, pose) -> tuple[float, float]:
        return -MAX_SPEED, self._turn_towards(0.0, pose[2])

    def _swing(self, pose, group) -> tuple[float, float]:
        x, _, heading = pose
        target = swing_heading(x, self._target_x(group, x), self._swing_lean)
        return -MAX_SPEED, self._turn_towards(target, heading)

    def _approach(self, pose, group) -> tuple[float, float]:
        x, y, heading = pose
        target = self._staging_point(group)
        offset = target - np.array([x, y])
        distance = float(np.linalg.norm(offset))
        if distance <= POSITION_TOLERANCE:
            return 0.0, self._turn_towards(0.0, heading)
        bearing = math.atan2(-offset[0], offset[1])  # the heading that faces the target
        forward_turn = wrap_angle(bearing - heading)
        backward_turn = wrap_angle(bearing + math.pi - heading)
        # Count the turn back to +y at the end as well.
        forward_cost = abs(forward_turn) + abs(wrap_angle(bearing))
        backward_cost = abs(backward_turn) + abs(wrap_angle(bearing + math.pi))
        direction = 1.0 if forward_cost <= backward_cost else -1.0
        turn = forward_turn if direction > 0 else backward_turn
        speed = min(MAX_SPEED, distance / (1.5 * STEP_SECONDS))
        if abs(turn) > APPROACH_TURN_LIMIT or not self._turn_is_safe(np.array([x, y])):
            # Big turns happen on the spot; with room to spare, the robot drives on as
            # it turns, slowing the more it still has to turn.
            speed = 0.0 if abs(turn) > 0.35 else speed * math.cos(turn)
        else:
            speed *= math.cos(turn) ** 2
        return direction * speed, self._turn_towards(heading + turn, heading)
