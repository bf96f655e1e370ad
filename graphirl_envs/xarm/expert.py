"""Scripted experts for the xArm7 tasks.

Each expert reads the simulator state of the task it was built for and returns the
action that moves the TCP toward its next waypoint. They are what the package's
demonstrations and success-rate checks use; anyone can use them for behaviour
cloning or as a baseline.

An expert only needs the task's named physics queries (``tcp_position()``,
``goal_position()``, ``cube_position()`` or ``peg_position()``, ``workspace``,
``action_axes``, ``action_scale`` and the object sizes below), so the same scripts
drive the robot envs and the hand-demonstration scenes of
:mod:`graphirl_envs.demos`.
"""

from __future__ import annotations

import math

import numpy as np

from graphirl_envs.geometry import segment_point_distance
from graphirl_envs.xarm.base import XArmEnv
from graphirl_envs.xarm.peg_in_box import XArmPegInBoxEnv
from graphirl_envs.xarm.push import XArmPushEnv
from graphirl_envs.xarm.reach import XArmReachEnv


class XArmExpert:
    """Base: a proportional, speed-limited move toward the next waypoint, plus
    optional Gaussian action noise.

    Call :meth:`reset` after every ``env.reset`` and :meth:`act` before every step.
    """

    env_type: type[XArmEnv] = XArmEnv

    def __init__(self, env, noise_scale: float = 0.0, seed: int | None = None):
        self.env = getattr(env, "unwrapped", env)
        if isinstance(self.env, XArmEnv) and not isinstance(self.env, self.env_type):
            raise TypeError(f"{type(self).__name__} drives {self.env_type.__name__}, not {type(self.env).__name__}")
        if not math.isfinite(noise_scale) or noise_scale < 0:
            raise ValueError(f"noise_scale must be a finite non-negative number, got {noise_scale}")
        self.noise_scale = float(noise_scale)
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        """Forget the previous episode (these experts keep no state between steps)."""

    def waypoint(self) -> tuple[np.ndarray, float]:
        """The TCP position to head for and the largest action component to use."""
        raise NotImplementedError

    def act(self) -> np.ndarray:
        env = self.env
        target, speed = self.waypoint()
        step = (target - env.tcp_position())[: env.action_axes] / env.action_scale
        largest = np.abs(step).max()
        if largest > speed:
            step *= speed / largest  # same direction, slower
        if self.noise_scale > 0.0:
            step = step + self.rng.normal(0.0, self.noise_scale, size=step.shape)
        return np.clip(step, -1.0, 1.0).astype(np.float32)


class ReachExpert(XArmExpert):
    """Straight to the goal disc."""

    env_type = XArmReachEnv

    def waypoint(self) -> tuple[np.ndarray, float]:
        goal = self.env.goal_position()
        return np.array([goal[0], goal[1], self.env.tcp_position()[2]]), 1.0


class PushExpert(XArmExpert):
    """Get behind the cube (going around it if needed), then push it onto the goal.

    Behind means on the far side from the goal along the cube-to-goal line; the
    push is re-aimed every step along the current cube-to-goal line, so a cube that
    turns or drifts sideways is lined up again. Pushing is slower than travelling:
    a cube shoved at full speed slides on past the goal.
    """

    env_type = XArmPushEnv
    standoff = 0.03  # TCP distance behind the cube's face before pushing
    detour = 0.06  # sideways clearance from the cube's face when going around it
    finger_clearance = 0.01  # fingertips this close to a turned cube's corner touch it
    # Plan ways around the cube that never cut across it. Off: the straight line-up the
    # shipped hand demonstrations were recorded with, which sometimes clips the cube.
    clear_paths = True
    edge_margin = 0.02  # waypoints stay this far inside the workspace
    aligned = 0.02  # how close to the push line counts as lined up
    contact = 0.012  # TCP distance behind the cube's face when the fingers touch it
    done = 0.04  # cube this close to the goal: stop
    push_speed = 0.35
    slow_down = 0.10  # the push slows down over the last 10 cm
    # Keep pushing (and steer) while the TCP is behind the object's face and off the
    # line by less than this fraction of its half size; further off, line up again.
    # A wide pusher (a hand) can push from further off-centre than two fingertips.
    steer_within = 0.5

    def waypoint(self) -> tuple[np.ndarray, float]:
        env = self.env
        tcp = env.tcp_position()
        cube = env.cube_position()[:2]
        to_goal = env.goal_position()[:2] - cube
        distance = float(np.linalg.norm(to_goal))
        if distance < self.done:
            return tcp.copy(), 0.0  # on the goal: stay clear instead of circling the cube
        direction = to_goal / distance
        side = np.array([-direction[1], direction[0]])
        half = env.cube_half_size
        standoff, detour = half + self.standoff, half + self.detour
        rel = tcp[:2] - cube
        along, across = float(rel @ direction), float(rel @ side)
        behind_face = -standoff - 0.02 < along < -0.5 * half and abs(across) < self.steer_within * half
        if behind_face or (along <= -standoff + self.aligned and abs(across) <= self.aligned):
            # Push until the cube centre is on the goal: the fingers then stop just
            # behind the goal instead of shoving the cube past it. Steering back onto
            # the line while pushing keeps a round or turning object in front of the
            # fingers instead of backing off to line up again.
            target = cube + (distance - half - self.contact) * direction - across * side
            return np.array([target[0], target[1], tcp[2]]), self.push_speed * min(1.0, max(0.4, distance / self.slow_down))
        behind = cube - standoff * direction
        beside = along > -standoff + self.aligned and abs(across) < detour
        # A straight way behind that cuts across the cube would shove it off the
        # line, toward an edge for good.
        blocked = self.clear_paths and segment_point_distance(tcp[:2], behind, cube) < self._corner()
        if beside or blocked:
            target = self._around(tcp[:2], cube, behind, detour * side if across >= 0 else -detour * side)
        else:
            target = behind  # behind but off the line: line up
        return np.array([target[0], target[1], tcp[2]]), 1.0

    def _around(self, tcp: np.ndarray, cube: np.ndarray, behind: np.ndarray, offset: np.ndarray) -> np.ndarray:
        """The next waypoint on the way around the cube to ``behind``: beside it on
        the side ``offset`` points to (the TCP's side) unless that side is outside
        the workspace."""
        sides = [behind + offset, behind - offset]
        if not self.clear_paths:
            return next((t for t in sides if self._reachable(t)), sides[0])
        # A side point beyond the workspace edge is pulled back inside while the way
        # there stays clear of the cube: the other side means crossing in front of it.
        inside = [self._pull_inside(t) for t in sides]
        corner = self._corner()
        clear = [t for t in inside if segment_point_distance(tcp, t, cube) >= corner]
        target = clear[0] if clear else next((t for t in sides if self._reachable(t)), sides[0])
        if np.linalg.norm(target - tcp) < self.aligned:
            return behind  # as far around as the edge allows: on to the next waypoint
        return target

    def _corner(self) -> float:
        """Centre-to-fingertip distance at which a turned cube can be touched."""
        return math.sqrt(2.0) * self.env.cube_half_size + self.finger_clearance

    def _reachable(self, point: np.ndarray) -> bool:
        return bool(np.array_equal(self._pull_inside(point), point))

    def _pull_inside(self, point: np.ndarray) -> np.ndarray:
        low, high = self.env.workspace.low[:2], self.env.workspace.high[:2]
        return np.clip(point, low + self.edge_margin, high - self.edge_margin)


class PegInBoxExpert(XArmExpert):
    """Lift over the walls, move above the box, then lower the peg to the floor."""

    env_type = XArmPegInBoxEnv
    clearance = 0.05  # peg bottom this far above the wall tops while travelling
    over_box = 0.015  # xy distance from the box centre at which descending starts
    inside = 0.06  # a peg below the wall tops this close to the centre is in the box

    def waypoint(self) -> tuple[np.ndarray, float]:
        env = self.env
        tcp = env.tcp_position()
        peg = env.peg_position()
        offset = env.goal_position()[:2] - peg[:2]
        travel_z = env.box_wall_top_z + self.clearance + env.peg_bottom_below_tcp
        in_box = peg[2] < env.box_wall_top_z and np.linalg.norm(offset) < self.inside
        if np.linalg.norm(offset) > self.over_box and not in_box:
            if tcp[2] < travel_z - 0.01:
                return np.array([tcp[0], tcp[1], travel_z]), 1.0  # up first: never drag along a wall
            return np.array([tcp[0] + offset[0], tcp[1] + offset[1], max(travel_z, tcp[2])]), 1.0
        return np.array([tcp[0] + offset[0], tcp[1] + offset[1], env.workspace.low[2]]), 1.0


EXPERTS: dict[type[XArmEnv], type[XArmExpert]] = {
    XArmReachEnv: ReachExpert,
    XArmPushEnv: PushExpert,
    XArmPegInBoxEnv: PegInBoxExpert,
}
