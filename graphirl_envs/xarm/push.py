"""xArm7 Push."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from graphirl_envs.xarm.base import GOAL_CENTRE, GRIPPER_GEOMS, GRIPPER_START, PLANAR_WORKSPACE, TABLE_TOP_Z, XArmEnv

CUBE_HALF = 0.035
CUBE_CENTRE = np.array([1.355, 0.3])
START_CLEARANCE = 0.10  # the gripper never starts touching the cube


class XArmPushEnv(XArmEnv):
    """Push a 7 cm cube onto a red goal disc with the xArm7's closed gripper.

    ## Description
    The xArm 7 of :class:`~graphirl_envs.xarm.reach.XArmReachEnv` moves its TCP in a
    plane 3 cm above the table and pushes a free 7 cm cube (0.2 kg) with its closed
    fingers. Contacts, friction and the cube's rotation are simulated by MuJoCo.

    ## Action Space
    ``Box(-1, 1, (2,), float32)``: TCP motion in x and y, 0.05 m per unit, clipped to
    x in [1.20, 1.75], y in [0.05, 0.55] (as Reach).

    ## Observation Space
    ``obs_mode="multiview"``: ``third_person``, ``first_person`` images, ``boxes``
    (3, 4) of ``("gripper", "cube", "goal")``, ``state`` (13,) proprioception.
    ``obs_mode="state"``: float32 (28,): TCP position (3), TCP velocity (3), cube
    position (3), cube orientation quaternion (4), cube linear (3) and angular (3)
    velocity, goal position (3), cube minus TCP (3), goal minus cube (3).

    ## Rewards
    ``r = -||p_cube,xy - p_goal,xy||^2``, the paper's environment reward (squared 2-D
    distance in metres).

    ## Starting State
    TCP as in Reach. Cube at (1.355, 0.3) + U(-0.05, 0.20) in x and U(-0.2, 0.2) in y,
    resampled until it is at least 10 cm from the TCP; goal as in Reach, resampled
    until the cube does not already lie within the success threshold.

    ## Episode End
    Never terminates; 50-step time limit. ``is_success``: cube within 10 cm of the
    goal (2-D) at this step; ``episode_success``: at any step so far.

    ## Info
    As Reach, plus ``gripper_to_cube_distance`` (m, 2-D).

    ## Arguments
    As Reach.

    ## Version History
    * v0: first release.
    """

    scene_file = "scene_push.xml"
    node_geoms = {"gripper": GRIPPER_GEOMS, "cube": ("cube",), "goal": ("goal",)}
    action_axes = 2
    workspace = PLANAR_WORKSPACE
    success_threshold = 0.10
    cube_half_size = CUBE_HALF

    def _resolve_task_names(self) -> None:
        m = self.model
        self._goal_mocap = int(m.body("goal").mocapid[0])
        self._cube_body = m.body("cube").id
        self._cube_qpos = int(m.joint("cube").qposadr[0])
        self._cube_dof = int(m.joint("cube").dofadr[0])

    def goal_position(self) -> np.ndarray:
        return self.data.mocap_pos[self._goal_mocap]

    def cube_position(self) -> np.ndarray:
        return self.data.xpos[self._cube_body]

    def _sample_episode(self) -> np.ndarray:
        rng = self.np_random
        tcp = GRIPPER_START + np.array([rng.uniform(-0.05, 0.10), rng.uniform(-0.1, 0.1), 0.0])
        while True:
            cube = CUBE_CENTRE + np.array([rng.uniform(-0.05, 0.20), rng.uniform(-0.2, 0.2)])
            if np.linalg.norm(cube - tcp[:2]) >= START_CLEARANCE:
                break
        while True:
            goal = GOAL_CENTRE + np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.2, 0.2)])
            if np.linalg.norm(goal - cube) > self.success_threshold:
                break
        q = self._cube_qpos
        self.data.qpos[q : q + 3] = [cube[0], cube[1], TABLE_TOP_Z + CUBE_HALF]
        self.data.qpos[q + 3 : q + 7] = [1.0, 0.0, 0.0, 0.0]
        self.data.mocap_pos[self._goal_mocap] = [goal[0], goal[1], TABLE_TOP_Z]
        return tcp

    def goal_distance(self) -> float:
        cube, goal = self.cube_position(), self.goal_position()
        return math.hypot(cube[0] - goal[0], cube[1] - goal[1])

    def _task_state(self) -> list[np.ndarray]:
        cube, goal = self.cube_position(), self.goal_position()
        q, v = self._cube_qpos, self._cube_dof
        return [
            cube,
            self.data.qpos[q + 3 : q + 7],
            self.data.qvel[v : v + 6],
            goal,
            cube - self.tcp_position(),
            goal - cube,
        ]

    def _task_info(self) -> dict[str, Any]:
        cube, tcp = self.cube_position(), self.tcp_position()
        return {"gripper_to_cube_distance": math.hypot(cube[0] - tcp[0], cube[1] - tcp[1])}
