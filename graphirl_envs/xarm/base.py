"""Shared base of the xArm7 table-top tasks (Reach, Push, PegInBox).

A task file only states its configuration (scene, graph nodes, workspace, success
threshold) and small hooks: three every task writes (where things start, the task's
state vector, the goal distance) and four with defaults (naming its bodies once, extra
info, placing held objects, where the command's lead is measured from).
Simulation, control, observation, rendering and the graph boxes live here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from graphirl_envs.assets import xarm_scene_path
from graphirl_envs.actions import real_array
from graphirl_envs.gl import make_renderer
from graphirl_envs.mujoco_boxes import NodeBoxes
from graphirl_envs.xarm.kinematics import solve_ik

ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("left_finger", "right_finger")
GRIPPER_GEOMS = ("gripper_palm", "left_finger", "right_finger")
# link7 hangs 0.16 m above the TCP, z axis down: the pose the ee weld holds.
TCP_TO_LINK7 = np.array([0.0, 0.0, 0.16])
GRIPPER_DOWN_QUAT = np.array([0.0, 1.0, 0.0, 0.0])
# Posture the IK's null space pulls toward: near the home keyframe's.
IK_POSTURE = np.array([0.0, 0.6, 0.0, 0.6, 0.0, 0.0, 0.0])
OBS_MODES = ("multiview", "state")
CAMERAS = ("third_person", "first_person")
MAX_IMAGE_SIZE = 640  # the scenes' offscreen framebuffer (<global offwidth offheight>)


def _check_image_size(name: str, value) -> int:
    if not isinstance(value, (int, np.integer)) or not 16 <= value <= MAX_IMAGE_SIZE:
        raise ValueError(f"{name} must be an integer between 16 and {MAX_IMAGE_SIZE}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class Workspace:
    """Axis-aligned box the commanded TCP position is clamped to (world frame, metres)."""

    low: np.ndarray
    high: np.ndarray

    def clip(self, position: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(position, self.low), self.high)

    def next_target(self, target: np.ndarray, tcp: np.ndarray, move: np.ndarray, max_lead: float) -> np.ndarray:
        """The new TCP command: the old one moved and clamped, never further than
        ``max_lead`` from the TCP (a blocked arm must not wind the command up and
        then jump once it is free)."""
        target = self.clip(target + move)
        lead = target - tcp
        lead_norm = math.sqrt(lead @ lead)
        if lead_norm > max_lead:
            target = self.clip(tcp + lead * (max_lead / lead_norm))
        return target



# The scene all three tasks share (assets/xarm7): the table top, and for the planar
# tasks (Reach, Push) the TCP's height, its start, its workspace and the goal disc's
# centre, where PegInBox centres its box.
TABLE_TOP_Z = 0.58
TCP_HEIGHT = 0.61  # fingertips 2.5 cm above the table
GRIPPER_START = np.array([1.256, 0.3, TCP_HEIGHT])
GOAL_CENTRE = np.array([1.605, 0.3])
PLANAR_WORKSPACE = Workspace(low=np.array([1.20, 0.05, TCP_HEIGHT]), high=np.array([1.75, 0.55, TCP_HEIGHT]))

class XArmEnv(gym.Env):
    """Base class; see the task classes for the full documentation."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 25}
    _closed = False  # class default: a copy pickled without the attribute reads as open

    # --- task configuration, set by each task class ---
    scene_file: ClassVar[str]
    node_geoms: ClassVar[dict[str, tuple[str, ...]]]  # graph node -> the geoms it covers
    # Fixed cameras whose boxes make the graph, in order: the third-person camera's
    # nodes have the plain names, any other's are "node@camera" (mujoco_boxes).
    graph_cameras: ClassVar[tuple[str, ...]] = ("third_person",)
    action_axes: ClassVar[int]  # 2: (dx, dy) at a fixed height; 3: (dx, dy, dz)
    workspace: ClassVar[Workspace]
    success_threshold: ClassVar[float]  # metres
    gripper_opening: ClassVar[float] = 0.0  # finger slide position held during the episode

    # --- control ---
    action_scale: ClassVar[float] = 0.05  # metres of commanded TCP motion per unit action
    substeps: ClassVar[int] = 20  # 20 x 2 ms = 40 ms control period (25 Hz)
    # The command may lead the TCP by at most this much (see Workspace.next_target).
    max_command_lead: ClassVar[float] = 0.08
    # The command moves to its new position in this many equal steps within the control
    # period: one jump would yank the stiff weld to ~1.7x the nominal speed and kick
    # Push's cube off the table.
    command_ramp: ClassVar[int] = 4

    def __init__(
        self,
        obs_mode: str = "multiview",
        image_size: int = 84,
        render_mode: str | None = None,
        render_size: int = 480,
        graph_cameras: tuple[str, ...] | list[str] | None = None,
    ):
        if obs_mode not in OBS_MODES:
            raise ValueError(f"unknown obs_mode {obs_mode!r}; expected one of {OBS_MODES}")
        if self.substeps % self.command_ramp:
            raise ValueError(f"{type(self).__name__}: substeps ({self.substeps}) must be a multiple of "
                             f"command_ramp ({self.command_ramp})")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; expected None or 'rgb_array'")
        for name, value in (("image_size", image_size), ("render_size", render_size)):
            _check_image_size(name, value)
        self.obs_mode = obs_mode
        self.image_size = int(image_size)
        self.render_mode = render_mode
        self.render_size = int(render_size)

        self.model = mujoco.MjModel.from_xml_path(str(xarm_scene_path(self.scene_file)))
        self.data = mujoco.MjData(self.model)
        self._resolve_names()
        self._renderers: dict[int, mujoco.Renderer] = {}
        self._target = np.zeros(3)
        self._previous_tcp = np.zeros(3)
        self._succeeded = False
        self._needs_reset = True
        if graph_cameras is not None:  # an instance's choice, e.g. a reward trained on one view
            cameras = [str(c) for c in graph_cameras]
            unknown = [c for c in cameras if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, c) < 0]
            if not cameras or unknown or len(set(cameras)) != len(cameras):
                raise ValueError(f"graph_cameras must be distinct cameras of {self.scene_file} "
                                 f"({[self.model.camera(i).name for i in range(self.model.ncam)]}), got {graph_cameras!r}")
            self.graph_cameras = tuple(cameras)
        self._node_boxes = NodeBoxes(self.model, self.data, self.node_geoms, self.graph_cameras)
        self.node_names = self._node_boxes.node_names
        self.node_geom_ids = self._node_boxes.node_geom_ids
        self.node_cameras = self._node_boxes.node_cameras

        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.action_axes,), dtype=np.float32)
        self._action_to_move = self.action_scale * np.eye(3, self.action_axes)
        state_dim = len(self._state_vector()) if obs_mode == "state" else len(self._proprioception())
        state_space = spaces.Box(-np.inf, np.inf, shape=(state_dim,), dtype=np.float32)
        if obs_mode == "state":
            self.observation_space = state_space
        else:
            image = spaces.Box(0, 255, shape=(self.image_size, self.image_size, 3), dtype=np.uint8)
            self.observation_space = spaces.Dict(
                {
                    "third_person": image,
                    "first_person": image,
                    "boxes": spaces.Box(0.0, 1.0, shape=(len(self.node_names), 4), dtype=np.float32),
                    "state": state_space,
                }
            )

    # ------------------------------------------------------------------ set-up
    def _resolve_names(self) -> None:
        m = self.model
        self._tcp_site = m.site("tcp").id
        self._link7 = m.body("link7").id
        self._ee_mocap = int(m.body("ee_target").mocapid[0])
        self._arm_qpos = np.array([m.joint(j).qposadr[0] for j in ARM_JOINTS])
        self._arm_dofs = np.array([m.joint(j).dofadr[0] for j in ARM_JOINTS])
        self._finger_qpos = np.array([m.joint(j).qposadr[0] for j in FINGER_JOINTS])
        self._home_key = m.key("home").id
        self._cameras = {m.camera(i).name: i for i in range(m.ncam)}
        self._resolve_task_names()

    def _resolve_task_names(self) -> None:
        """Hook: look up the task's own bodies and joints once."""

    # ------------------------------------------------------------ task hooks
    def _sample_episode(self) -> np.ndarray:
        """Place the task's objects (in ``self.data``) and return the TCP start position."""
        raise NotImplementedError

    def _task_state(self) -> list[np.ndarray]:
        """Object and goal state appended to the robot state in ``obs_mode="state"``."""
        raise NotImplementedError

    def goal_distance(self) -> float:
        """The distance the reward and success are defined on."""
        raise NotImplementedError

    def _task_info(self) -> dict[str, Any]:
        return {}

    # ------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if options:
            raise ValueError(f"{type(self).__name__}.reset takes no options, got {sorted(options)}")
        super().reset(seed=seed)
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, self._home_key)
        tcp_start = self._sample_episode()
        error = solve_ik(
            m, d, self._link7, tcp_start + TCP_TO_LINK7, GRIPPER_DOWN_QUAT, self._arm_qpos, self._arm_dofs, IK_POSTURE
        )
        if error > 1e-3:
            raise RuntimeError(f"{type(self).__name__}: no arm pose reaches the start TCP {tcp_start} (error {error})")
        d.ctrl[:] = self.gripper_opening
        d.qpos[self._finger_qpos] = self.gripper_opening
        self._place_attached_objects()
        d.mocap_pos[self._ee_mocap] = tcp_start
        mujoco.mj_forward(m, d)
        self._target = tcp_start.copy()
        self._previous_tcp = self.tcp_position().copy()
        self._succeeded = self.goal_distance() < self.success_threshold
        self._needs_reset = self._closed = False
        boxes, visible = self._node_boxes(self.data)
        return self._observation(boxes), self._info(self.goal_distance(), boxes, visible)

    def _place_attached_objects(self) -> None:
        """Hook for objects held by the gripper (PegInBox's peg); nothing by default."""

    def _command_origin(self, tcp: np.ndarray) -> np.ndarray:
        """Where the command's lead is measured from: the TCP, or (PegInBox) where the
        held peg puts it, so that a blocked peg blocks the arm too."""
        return tcp

    def step(self, action):
        if self._needs_reset:
            self._require_episode("step")
        # The hot path of state-mode RL: few, small numpy calls.
        move = self._action_to_move @ self._check_action(action)
        tcp = self.tcp_position()
        self._target = self.workspace.next_target(self._target, self._command_origin(tcp), move, self.max_command_lead)
        self._previous_tcp = tcp.copy()
        mocap = self.data.mocap_pos[self._ee_mocap]
        start, stride = mocap.copy(), self.substeps // self.command_ramp
        for k in range(1, self.command_ramp + 1):
            mocap[:] = start + (self._target - start) * (k / self.command_ramp)
            mujoco.mj_step(self.model, self.data, nstep=stride)
        # mj_step leaves body, geom, site and camera poses at its last substep's start;
        # bring them up to qpos, so that state, reward, boxes and images agree.
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)

        distance = self.goal_distance()
        self._succeeded = self._succeeded or distance < self.success_threshold
        boxes, visible = self._node_boxes(self.data)
        return self._observation(boxes), -distance * distance, False, False, self._info(distance, boxes, visible)

    def _check_action(self, action) -> np.ndarray:
        action = real_array(action, type(self).__name__)
        if action.shape != (self.action_axes,):
            raise ValueError(
                f"{type(self).__name__}: action must have shape ({self.action_axes},), got {action.shape}"
            )
        if not np.isfinite(action).all():
            raise ValueError(f"{type(self).__name__}: action contains NaN or infinity: {action}")
        # Documented behaviour: actions outside [-1, 1] are clipped (SAC's tanh never produces them).
        return np.minimum(np.maximum(action, -1.0), 1.0)

    def render(self):
        if self.render_mode != "rgb_array":
            gym.logger.warn(f"{type(self).__name__}.render() called without a render_mode; "
                            "pass render_mode='rgb_array'")
            return None
        self._require_episode("render")
        return self._render_camera("third_person", self.render_size)

    def close(self):
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()
        # Until the next reset: a render now would make a GL context that nothing closes.
        self._needs_reset = self._closed = True

    def _require_episode(self, call: str) -> None:
        """Refuse a call that needs an episode's state: the scene's pose before any reset,
        or after close(), is no episode's."""
        if self._needs_reset:
            when = "after close()" if self._closed else "before reset()"
            raise ResetNeeded(f"{type(self).__name__}.{call}() called {when}: call reset() first")

    # Renderers hold GL contexts: never pickle them (they are rebuilt lazily).
    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderers"] = {}
        return state

    # ------------------------------------------------------- observations
    def tcp_position(self) -> np.ndarray:
        return self.data.site_xpos[self._tcp_site]

    def tcp_velocity(self) -> np.ndarray:
        return (self.tcp_position() - self._previous_tcp) / (self.substeps * self.model.opt.timestep)

    def _proprioception(self) -> np.ndarray:
        parts = [self.tcp_position(), self.tcp_velocity(), self.data.qpos[self._arm_qpos]]
        return np.concatenate(parts, dtype=np.float32)

    def _state_vector(self) -> np.ndarray:
        return np.concatenate([self.tcp_position(), self.tcp_velocity(), *self._task_state()], dtype=np.float32)

    def node_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """Boxes of the graph nodes in the third-person image (and the other
        ``graph_cameras``' images, in ``node_names`` order), from the simulator state.

        Each node's geoms are projected through the camera's intrinsics (fovy, square
        pixels) and pose; the box is clipped to the image. Returns ``(boxes, visible)``:
        float32 (N, 4) normalised ``(x1, y1, x2, y2)`` and bool (N,), ``False`` for a
        node entirely outside the view or behind the camera.
        """
        self._require_episode("node_boxes")
        return self._node_boxes(self.data)

    def _observation(self, boxes: np.ndarray):
        if self.obs_mode == "state":
            return self._state_vector()
        return {
            "third_person": self._render_camera("third_person", self.image_size),
            "first_person": self._render_camera("first_person", self.image_size),
            "boxes": boxes.copy(),
            "state": self._proprioception(),
        }

    def _info(self, distance: float, boxes: np.ndarray, visible: np.ndarray) -> dict[str, Any]:
        info = {
            "is_success": bool(distance < self.success_threshold),
            "episode_success": bool(self._succeeded),
            "goal_distance": float(distance),
            "reward_goal_distance_sq": float(-distance * distance),
            "boxes": boxes,
            "boxes_visible": visible,
        }
        info.update(self._task_info())
        return info

    # ---------------------------------------------------------- rendering
    def _render_camera(self, camera: str, size: int) -> np.ndarray:
        # Created on first use, in the process that renders: a GL context must never
        # exist before a fork (async vector envs fork their workers).
        renderer = self._renderers.get(size)
        if renderer is None:
            renderer = make_renderer(self.model, size, size)
            self._renderers[size] = renderer
        renderer.update_scene(self.data, camera=self._cameras[camera])
        return renderer.render()

    def camera_views(self, size: int | None = None, cameras: tuple[str, ...] = CAMERAS) -> dict[str, np.ndarray]:
        """The observation cameras' images of the current state, or those of other
        ``cameras`` of the scene (for pictures and demonstrations)."""
        self._require_episode("camera_views")
        size = self.image_size if size is None else _check_image_size("size", size)
        if isinstance(cameras, str):
            raise ValueError(f"cameras must be a sequence of camera names, e.g. ({cameras!r},), "
                             f"not the string {cameras!r}")
        unknown = [name for name in cameras if name not in self._cameras]
        if unknown:
            raise ValueError(f"unknown cameras {unknown}; {self.scene_file} has {sorted(self._cameras)}")
        return {name: self._render_camera(name, size) for name in cameras}
