"""xArm7 Reach."""

from __future__ import annotations

import math
import numpy as np

from graphirl_envs.xarm.base import GOAL_CENTRE, GRIPPER_GEOMS, GRIPPER_START, PLANAR_WORKSPACE, TABLE_TOP_Z, XArmEnv


class XArmReachEnv(XArmEnv):
    """Move the xArm7's gripper over a red goal disc on the table.

    ## Description
    A simulated UFACTORY xArm 7 stands at the near end of a table. Its TCP moves in a
    horizontal plane 3 cm above the table top; a red disc (radius 4.75 cm) marks the
    goal. The arm is physically simulated: a mocap weld drags link7, the other links
    follow through their joints.

    ## Action Space
    ``Box(-1, 1, (2,), float32)``: the change of the commanded TCP position in x and y,
    0.05 m per unit, clipped to the workspace x in [1.20, 1.75], y in [0.05, 0.55].
    Out-of-range actions are clipped to [-1, 1]; NaN or wrongly shaped actions raise
    ``ValueError``.

    ## Observation Space
    ``obs_mode="multiview"`` (default): a Dict of ``third_person`` and
    ``first_person`` uint8 images (``image_size`` square), ``boxes`` float32 (2, 4) of
    the graph nodes ``("gripper", "goal")`` in the third-person image (normalised
    x1, y1, x2, y2), and ``state`` float32 (13,): TCP position (3), TCP velocity (3),
    arm joint angles (7).
    ``obs_mode="state"``: float32 (12,): TCP position, TCP velocity, goal position,
    goal minus TCP. Nothing is rendered.

    ## Rewards
    The paper's environment reward: ``r = -||p_tcp,xy - p_goal,xy||^2`` (squared 2-D
    distance in metres), computed after the step.

    ## Starting State
    TCP at (1.256, 0.3, 0.61) + U(-0.05, 0.10) in x and U(-0.1, 0.1) in y, arm at
    rest (inverse kinematics), gripper down and closed. Goal at (1.605, 0.3) +
    U(-0.1, 0.1) in x and U(-0.2, 0.2) in y, resampled until it is not already reached.

    ## Episode End
    Never terminates; ``gym.make`` truncates after 50 steps. ``info["is_success"]``:
    the 2-D distance is below 5 cm at this step; ``info["episode_success"]``: it was
    at some step of the episode (the paper's criterion).

    ## Info
    ``is_success``, ``episode_success``, ``goal_distance`` (m),
    ``reward_goal_distance_sq`` (the reward term), ``boxes`` (N, 4) and
    ``boxes_visible`` (N,) in every obs mode.

    ## Arguments
    ``obs_mode`` ("multiview" | "state"), ``image_size`` (84), ``render_mode``
    (None | "rgb_array"), ``render_size`` (480, the third-person frame ``render()``
    returns).
    ``graph_cameras`` (None: the task's, ``("third_person",)`` here and in Push): the
    fixed cameras whose boxes make the graph, see ``node_names``.

    ## Version History
    * v0: first release.
    """

    scene_file = "scene_reach.xml"
    node_geoms = {"gripper": GRIPPER_GEOMS, "goal": ("goal",)}
    action_axes = 2
    workspace = PLANAR_WORKSPACE
    success_threshold = 0.05

    def _resolve_task_names(self) -> None:
        self._goal_mocap = int(self.model.body("goal").mocapid[0])

    def goal_position(self) -> np.ndarray:
        return self.data.mocap_pos[self._goal_mocap]

    def _sample_episode(self) -> np.ndarray:
        rng = self.np_random
        tcp = GRIPPER_START + np.array([rng.uniform(-0.05, 0.10), rng.uniform(-0.1, 0.1), 0.0])
        while True:
            goal = GOAL_CENTRE + np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.2, 0.2)])
            if np.linalg.norm(goal - tcp[:2]) > self.success_threshold:
                break
        self.data.mocap_pos[self._goal_mocap] = [goal[0], goal[1], TABLE_TOP_Z]
        return tcp

    def goal_distance(self) -> float:
        tcp, goal = self.tcp_position(), self.goal_position()
        return math.hypot(tcp[0] - goal[0], tcp[1] - goal[1])

    def _task_state(self) -> list[np.ndarray]:
        goal = self.goal_position()
        return [goal, goal - self.tcp_position()]
