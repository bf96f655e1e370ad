"""xArm7 PegInBox."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from graphirl_envs.xarm.base import GOAL_CENTRE, Workspace, XArmEnv

BOX_CENTRE = GOAL_CENTRE.copy()  # where Reach and Push centre their goal
BOX_FLOOR_Z = 0.59  # top of the box's 1 cm floor, on the 0.58 m table
BOX_WALL_TOP_Z = 0.74
PEG_RADIUS = 0.03
PEG_HALF_HEIGHT = 0.035
PEG_BELOW_TCP = 0.01  # the weld holds the peg centre 0.17 m down the gripper, TCP at 0.16
PEG_TO_TCP = np.array([0.0, 0.0, PEG_BELOW_TCP])  # the gripper always points down
GRIPPER_START = np.array([1.256, 0.3, 0.85])  # the planar tasks' start, higher


class XArmPegInBoxEnv(XArmEnv):
    """Lower a peg held by the xArm7's gripper into an open box.

    ## Description
    The xArm 7 holds a cylindrical peg (radius 3 cm, 7 cm long) between its fingers
    and moves its TCP in 3-D. An open box (0.26 x 0.30 x 0.16 m outside, 1 cm walls)
    stands on the table; the goal is the centre of its inside floor. The walls are
    solid: the peg must go over them, not through.

    ## Action Space
    ``Box(-1, 1, (3,), float32)``: TCP motion in x, y and z, 0.05 m per unit, clipped
    to x in [1.20, 1.72], y in [0.05, 0.55], z in [0.64, 0.95] (at z = 0.64 the peg
    rests on the box floor; the arm reaches every corner).

    ## Observation Space
    ``obs_mode="multiview"``: ``third_person``, ``first_person`` images, ``boxes``
    (4, 4) of ``("peg", "box", "peg@side", "box@side")``, ``state`` (13,)
    proprioception. The graph sees the peg and the box from two fixed cameras: the
    third-person one and ``side``, from the robot's right (not an observation). One
    view cannot tell depth along its rays; two can.
    ``obs_mode="state"``: float32 (15,): TCP position (3), TCP velocity (3), peg
    position (3), goal position (3), goal minus peg (3).

    ## Rewards
    ``r = -||p_peg - p_goal||^2``, the paper's environment reward (squared 3-D distance
    in metres).

    ## Starting State
    TCP at (1.256, 0.3, 0.85) + U(-0.05, 0.10) in x and U(-0.1, 0.1) in y, peg in hand
    above the box walls' height. Box centre at (1.605, 0.3) + U(-0.1, 0.1) in x and
    U(-0.2, 0.2) in y.

    ## Episode End
    Never terminates; 50-step time limit. ``is_success``: peg centre within 8 cm of the
    goal (3-D) at this step; ``episode_success``: at any step so far.

    ## Info
    As Reach, plus ``peg_height`` (m above the box floor).

    ## Arguments
    As Reach. ``graph_cameras`` defaults to ``("third_person", "side")``;
    ``("third_person",)`` gives the paper's one-view graph ``("peg", "box")``, for a
    reward trained on it.

    ## Version History
    * v0: first release (the side view joined its graph during development, before any release).
    """

    scene_file = "scene_peg_in_box.xml"
    node_geoms = {
        "peg": ("peg",),
        "box": ("box_floor", "box_wall_near", "box_wall_far", "box_wall_left", "box_wall_right"),
    }
    # A second view: from the third-person camera alone, the learned reward paid as much
    # for the peg held above the box's far wall, on the camera ray through the goal, as
    # for the peg in the box (bench/probe_peg_reward.py).
    graph_cameras = ("third_person", "side")
    action_axes = 3
    workspace = Workspace(low=np.array([1.20, 0.05, 0.64]), high=np.array([1.72, 0.55, 0.95]))
    success_threshold = 0.08
    gripper_opening = PEG_RADIUS - 0.001  # finger pads on the peg's surface
    box_wall_top_z = BOX_WALL_TOP_Z
    peg_bottom_below_tcp = PEG_BELOW_TCP + PEG_HALF_HEIGHT

    def _resolve_task_names(self) -> None:
        m = self.model
        self._box_mocap = int(m.body("box").mocapid[0])
        self._peg_body = m.body("peg").id
        self._peg_qpos = int(m.joint("peg").qposadr[0])
        self._gripper_body = m.body("gripper").id
        self._peg_offset = np.array(m.eq("peg_in_hand").data[3:6])

    def goal_position(self) -> np.ndarray:
        return self.data.mocap_pos[self._box_mocap]

    def peg_position(self) -> np.ndarray:
        return self.data.xpos[self._peg_body]

    def _sample_episode(self) -> np.ndarray:
        rng = self.np_random
        tcp = GRIPPER_START + np.array([rng.uniform(-0.05, 0.10), rng.uniform(-0.1, 0.1), 0.0])
        box = BOX_CENTRE + np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.2, 0.2)])
        self.data.mocap_pos[self._box_mocap] = [box[0], box[1], BOX_FLOOR_Z]
        return tcp

    def _place_attached_objects(self) -> None:
        # Start the peg exactly where the weld holds it, so the episode begins at rest.
        d = self.data
        rot = d.xmat[self._gripper_body].reshape(3, 3)
        q = self._peg_qpos
        d.qpos[q : q + 3] = d.xpos[self._gripper_body] + rot @ self._peg_offset
        d.qpos[q + 3 : q + 7] = d.xquat[self._gripper_body]

    def _command_origin(self, tcp: np.ndarray) -> np.ndarray:
        # A peg stopped at a wall does not stop the arm: its weld is soft next to the
        # TCP's, and the fingers, which do collide, slip through the 1 cm walls once
        # it stretches. Measured from the TCP, the command would drag the arm on past
        # the peg without limit (0.37 m seen); from the peg, at most the 8 cm lead.
        return self.peg_position() + PEG_TO_TCP

    def goal_distance(self) -> float:
        return math.dist(self.peg_position(), self.goal_position())

    def _task_state(self) -> list[np.ndarray]:
        peg, goal = self.peg_position(), self.goal_position()
        return [peg, goal, goal - peg]

    def _task_info(self) -> dict[str, Any]:
        return {"peg_height": float(self.peg_position()[2] - BOX_FLOOR_Z)}
