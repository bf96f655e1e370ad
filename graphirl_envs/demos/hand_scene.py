"""The hand demonstration domain: a simulated hand doing the xArm tasks.

Not the robot: a floating palm with four fingers and a thumb (MuJoCo primitives, skin
coloured, a sleeved forearm behind it) does Reach, Push and PegInBox on a table whose
look is drawn per video (:mod:`graphirl_envs.demos.appearance`). The hand is dragged
by a mocap weld as the xArm's TCP is, with the envs' action scale, control period and
command lead, so the xArm experts drive it unchanged; its graph node boxes come from
the same projection as the envs' (:class:`NodeBoxes`). Three differences, kept so that
the shipped demonstrations rebuild bit for bit: the command jumps to its target at the
start of a step (the envs move it in ``command_ramp`` stages); its lead is measured from
the hand, also in PegInBox (the env measures it from where the held peg puts the TCP);
and poses are read as ``mj_step`` leaves them, one 2 ms substep old (the envs bring
them up to date).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from graphirl_envs.demos.appearance import OBJECT_COLOURS, Appearance
from graphirl_envs.gl import make_renderer
from graphirl_envs.mujoco_boxes import NodeBoxes, view_node_name
from graphirl_envs.xarm.base import TABLE_TOP_Z, Workspace, XArmEnv
from graphirl_envs.xarm.peg_in_box import XArmPegInBoxEnv
from graphirl_envs.xarm.push import XArmPushEnv
from graphirl_envs.xarm.reach import XArmReachEnv

TABLE_CENTRE = (1.555, 0.3, 0.53625)
TABLE_HALF = (0.3, 0.6, 0.04375)
HAND_GEOMS = ("palm", "finger_0", "finger_1", "finger_2", "finger_3", "thumb")
BOX_GEOMS = ("box_floor", "box_wall_near", "box_wall_far", "box_wall_left", "box_wall_right")
TASK_NODES = {
    "reach": {"gripper": HAND_GEOMS, "goal": ("goal",)},
    "push": {"gripper": HAND_GEOMS, "cube": ("object",), "goal": ("goal",)},
    "peg_in_box": {"peg": ("peg",), "box": BOX_GEOMS},
}
# The cameras whose boxes make each task's graph, as the envs'.
TASK_CAMERAS = {"reach": XArmReachEnv.graph_cameras, "push": XArmPushEnv.graph_cameras,
                "peg_in_box": XArmPegInBoxEnv.graph_cameras}


def graph_node_names(task: str) -> tuple[str, ...]:
    """The task's graph nodes, every view's, in the order ``HandScene.node_boxes()`` gives them."""
    return tuple(view_node_name(n, c) for c in TASK_CAMERAS[task] for n in TASK_NODES[task])


SUCCESS_THRESHOLD = {"reach": XArmReachEnv.success_threshold, "push": XArmPushEnv.success_threshold,
                     "peg_in_box": XArmPegInBoxEnv.success_threshold}
FINGERTIP_HEIGHT = 0.02  # Reach and Push: fingertips this far above the table
PUSH_HAND_BEHIND = 0.5  # share of Push videos whose hand starts right behind the object
PUSH_HAND_CLEARANCE = 0.15  # the others start this far from it and the goal (m, centres)
# Where the hand is "at" a goal, in the hand's frame. People reaching for a marker cover
# it with the hand, not with the fingertips; a point mid-hand is also where the hand's
# box centre lies, as the gripper's box centre lies over the robot's TCP.
REACH_POINT = np.array([-0.06, 0.0, 0.0])


def _rgba(rgb, alpha: float = 1.0) -> str:
    return " ".join(f"{c:.4f}" for c in (*rgb, alpha))


def _vec(values) -> str:
    return " ".join(f"{v:.5f}" for v in values)


def _prism_vertices(sides: int, circumradius: float, half_height: float) -> str:
    angles = np.arange(sides) * 2.0 * np.pi / sides
    ring = [(circumradius * math.cos(a), circumradius * math.sin(a)) for a in angles]
    return " ".join(f"{x:.5f} {y:.5f} {z:.5f}" for z in (-half_height, half_height) for x, y in ring)


def _shape_geom(name: str, shape: str, size: float, half_height: float, attrs: str) -> tuple[str, str]:
    """A geom of one of the named shapes; returns (asset XML, geom XML)."""
    if shape in ("disc", "cylinder"):
        return "", f'<geom name="{name}" type="cylinder" size="{size:.5f} {half_height:.5f}" {attrs}/>'
    if shape in ("square", "cube", "square_prism"):
        side = size * (0.85 if shape != "cube" else 1.0)
        return "", f'<geom name="{name}" type="box" size="{side:.5f} {side:.5f} {half_height:.5f}" {attrs}/>'
    if shape == "block":
        return "", f'<geom name="{name}" type="box" size="{1.3 * size:.5f} {0.8 * size:.5f} {half_height:.5f}" {attrs}/>'
    if shape == "capsule":
        return "", f'<geom name="{name}" type="capsule" size="{size:.5f} {max(half_height - size, 0.002):.5f}" {attrs}/>'
    sides = {"triangle": 3, "triangular_prism": 3, "hexagonal_prism": 6}.get(shape)
    if sides is None:
        raise ValueError(f"unknown shape {shape!r}")
    circumradius = size * (1.25 if sides == 3 else 1.05)
    mesh = f'<mesh name="{name}_mesh" vertex="{_prism_vertices(sides, circumradius, half_height)}"/>'
    return mesh, f'<geom name="{name}" type="mesh" mesh="{name}_mesh" {attrs}/>'


def _table_texture(look: Appearance) -> str:
    rgb1, rgb2 = _vec(look.table_rgb1), _vec(look.table_rgb2)
    if look.table_texture == "checker":
        return f'<texture name="table" type="2d" builtin="checker" rgb1="{rgb1}" rgb2="{rgb2}" width="64" height="64"/>'
    if look.table_texture == "gradient":
        return f'<texture name="table" type="2d" builtin="gradient" rgb1="{rgb1}" rgb2="{rgb2}" width="64" height="64"/>'
    if look.table_texture == "noise":
        return (f'<texture name="table" type="2d" builtin="flat" rgb1="{rgb1}" mark="random" random="0.3" '
                f'markrgb="{rgb2}" width="64" height="64"/>')
    return f'<texture name="table" type="2d" builtin="flat" rgb1="{rgb1}" width="8" height="8"/>'


def _camera_xyaxes(pos: np.ndarray, target: np.ndarray) -> str:
    forward = target - pos
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return _vec([*right, *up])


def build_scene_xml(task: str, look: Appearance) -> str:
    """The MJCF of one video's scene."""
    assets, bodies, equality, contact = [], [], [], []
    scene = 'contype="1" conaffinity="3" condim="3" friction="1 0.005 0.0001"'
    marker = 'contype="0" conaffinity="0"'
    if task in ("reach", "push"):
        mesh, geom = _shape_geom("goal", look.goal_shape, look.goal_radius, 0.001, f'rgba="{_rgba(OBJECT_COLOURS[look.goal_colour])}" {marker}')
        assets.append(mesh)
        bodies.append(f'<body name="goal" mocap="true" pos="1.6 0.3 {TABLE_TOP_Z + 0.001}">{geom}</body>')
    if task == "push":
        h = look.object_half_size
        # Squat and slippery: pushed at fingertip height, objects slide rather than tip.
        slippery = scene.replace('friction="1 ', 'friction="0.5 ')
        mesh, geom = _shape_geom("object", look.object_shape, h, 0.8 * h, f'mass="0.2" rgba="{_rgba(OBJECT_COLOURS[look.object_colour])}" {slippery}')
        assets.append(mesh)
        bodies.append(f'<body name="object" pos="1.4 0.3 {TABLE_TOP_Z + 0.8 * h}"><freejoint name="object"/>{geom}</body>')
    if task == "peg_in_box":
        bx, by = look.box_half_extent
        wh = look.box_wall_half_height
        rgba = f'rgba="{_rgba(OBJECT_COLOURS[look.box_colour])}"'
        walls = [
            ("box_floor", (0, 0, -0.005), (bx, by, 0.005)),
            ("box_wall_near", (-bx + 0.005, 0, wh), (0.005, by, wh)),
            ("box_wall_far", (bx - 0.005, 0, wh), (0.005, by, wh)),
            ("box_wall_left", (0, -by + 0.005, wh), (bx - 0.01, 0.005, wh)),
            ("box_wall_right", (0, by - 0.005, wh), (bx - 0.01, 0.005, wh)),
        ]
        geoms = "".join(f'<geom name="{n}" type="box" pos="{_vec(p)}" size="{_vec(s)}" {rgba} {scene}/>' for n, p, s in walls)
        bodies.append(f'<body name="box" mocap="true" pos="1.6 0.3 {TABLE_TOP_Z + 0.01}">{geoms}</body>')
        mesh, geom = _shape_geom("peg", look.peg_shape, look.peg_radius, look.peg_half_height,
                                 f'mass="0.05" rgba="{_rgba(OBJECT_COLOURS[look.peg_colour])}" {scene}')
        assets.append(mesh)
        bodies.append(f'<body name="peg" pos="1.3 0.3 0.8"><freejoint name="peg"/>{geom}</body>')
        # Held under the fingertips, as a pinch grasp.
        equality.append(f'<weld name="peg_in_hand" body1="hand" body2="peg" relpose="0 0 {-(look.peg_half_height + 0.004):.5f} 1 0 0 0" solref="0.01 1"/>')
        contact.append('<exclude body1="hand" body2="peg"/>')

    skin = f'rgba="{_rgba(look.skin_rgb)}"'
    hand_collide = 'contype="2" conaffinity="1" condim="3"'
    fingers = "".join(
        f'<geom name="finger_{i}" type="capsule" fromto="-0.075 {y:.4f} 0.03 -0.008 {y:.4f} 0.008" size="0.0085" {skin} {hand_collide}/>'
        for i, y in enumerate((-0.03, -0.01, 0.01, 0.03))
    )
    hand = (
        '<body name="hand" pos="1.3 0.3 0.62" gravcomp="1"><freejoint name="hand"/>'
        '<inertial pos="-0.08 0 0.02" mass="0.4" diaginertia="0.001 0.001 0.001"/>'
        f'<geom name="palm" type="box" pos="-0.11 0 0.058" size="0.04 0.042 0.013" {skin} {hand_collide}/>'
        f"{fingers}"
        f'<geom name="thumb" type="capsule" fromto="-0.1 -0.048 0.05 -0.05 -0.055 0.02" size="0.01" {skin} {hand_collide}/>'
        f'<geom name="sleeve" type="capsule" fromto="-0.16 0 0.07 -0.42 0 0.29" size="0.038" rgba="{_rgba(look.sleeve_rgb)}" contype="0" conaffinity="0"/>'
        "</body>"
        '<body name="hand_target" mocap="true" pos="1.3 0.3 0.62"/>'
    )
    cam_pos = np.array(look.camera_pos)
    xyaxes = _camera_xyaxes(cam_pos, np.array(look.camera_target))
    cameras = f'<camera name="third_person" pos="{_vec(cam_pos)}" xyaxes="{xyaxes}" fovy="{look.camera_fovy:.3f}"/>'
    if "side" in TASK_CAMERAS[task]:
        side_pos = np.array(look.side_camera_pos)
        side_axes = _camera_xyaxes(side_pos, np.array(look.side_camera_target))
        cameras += f'<camera name="side" pos="{_vec(side_pos)}" xyaxes="{side_axes}" fovy="{look.side_camera_fovy:.3f}"/>'
    return f"""<mujoco model="hand_{task}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="640" offheight="640"/>
    <headlight ambient="{look.ambient:.3f} {look.ambient:.3f} {look.ambient:.3f}" diffuse="0.2 0.2 0.2" specular="0.05 0.05 0.05"/>
  </visual>
  <asset>
    {_table_texture(look)}
    <material name="table" texture="table" texrepeat="{look.table_texrepeat:.2f} {look.table_texrepeat:.2f}"/>
    {''.join(assets)}
  </asset>
  <worldbody>
    <light directional="true" pos="1.5 0.3 3" dir="{_vec(look.light_dir)}" diffuse="{look.light_diffuse:.3f} {look.light_diffuse:.3f} {look.light_diffuse:.3f}" castshadow="false"/>
    <geom name="floor" type="plane" size="4 4 0.1" rgba="{_rgba(look.floor_rgb)}" contype="0" conaffinity="0"/>
    <geom name="table" type="box" pos="{_vec(TABLE_CENTRE)}" size="{_vec(TABLE_HALF)}" material="table" {scene}/>
    {cameras}
    {''.join(bodies)}
    {hand}
  </worldbody>
  <equality>
    <weld name="hand_weld" body1="hand_target" body2="hand" solref="0.02 1"/>
    {''.join(equality)}
  </equality>
  <contact>{''.join(contact)}</contact>
</mujoco>"""


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)])


class HandScene:
    """A hand doing ``task`` in the scene ``appearance`` describes.

    Offers the physics queries the xArm experts use and the envs' Cartesian control
    (``step(action)``, 5 cm per unit on each axis, 25 Hz; see the module docstring
    for how it differs), plus ``render()`` of the
    third-person camera (or another of ``cameras``, the graph's views) and
    ``node_boxes()`` (the simulator's true boxes, every view's nodes).
    """

    action_scale = XArmEnv.action_scale
    substeps = XArmEnv.substeps
    max_command_lead = XArmEnv.max_command_lead

    def __init__(self, task: str, appearance: Appearance, frame_size: int = 224):
        if task not in TASK_NODES:
            raise ValueError(f"unknown demonstration task {task!r}; expected one of {tuple(TASK_NODES)}")
        self.task = task
        self.appearance = appearance
        self.frame_size = int(frame_size)
        if self.frame_size < 8:
            raise ValueError(f"frame_size must be at least 8 pixels, got {frame_size}")
        self.model = mujoco.MjModel.from_xml_string(build_scene_xml(task, appearance))
        # The offscreen buffer must hold a frame (the XML's 640 is a floor, not a cap).
        self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, self.frame_size)
        self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, self.frame_size)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._hand = m.body("hand").id
        self._hand_qpos = int(m.joint("hand").qposadr[0])
        self._target_mocap = int(m.body("hand_target").mocapid[0])
        self.action_axes = 3 if task == "peg_in_box" else 2
        self.success_threshold = SUCCESS_THRESHOLD[task]
        if task == "peg_in_box":
            self._box_mocap = int(m.body("box").mocapid[0])
            self._peg = m.body("peg").id
            self._peg_qpos = int(m.joint("peg").qposadr[0])
            self.peg_bottom_below_tcp = 2.0 * appearance.peg_half_height + 0.004
            self.box_wall_top_z = TABLE_TOP_Z + 0.01 + 2.0 * appearance.box_wall_half_height
            low_z = TABLE_TOP_Z + 0.01 + self.peg_bottom_below_tcp + 0.002
            self.workspace = Workspace(np.array([1.15, 0.0, low_z]), np.array([1.75, 0.6, 0.95]))
        else:
            self._goal_mocap = int(m.body("goal").mocapid[0])
            z = TABLE_TOP_Z + FINGERTIP_HEIGHT
            self.workspace = Workspace(np.array([1.15, 0.0, z]), np.array([1.75, 0.6, z]))
        if task == "push":
            self._object = m.body("object").id
            self._object_qpos = int(m.joint("object").qposadr[0])
            self.cube_half_size = appearance.object_half_size
        self._move = self.action_scale * np.eye(3, self.action_axes)
        self._target = np.zeros(3)
        self._renderer: mujoco.Renderer | None = None
        self.cameras = TASK_CAMERAS[task]
        self._node_boxes = NodeBoxes(m, self.data, TASK_NODES[task], self.cameras)
        self.node_names = self._node_boxes.node_names

    # --------------------------------------------------------------- queries
    def tcp_position(self) -> np.ndarray:
        """The hand's working point: mid-hand for Reach, the fingertips otherwise."""
        if self.task == "reach":
            return self.data.xpos[self._hand] + self.data.xmat[self._hand].reshape(3, 3) @ REACH_POINT
        return self.data.xpos[self._hand]

    def goal_position(self) -> np.ndarray:
        mocap = self._box_mocap if self.task == "peg_in_box" else self._goal_mocap
        return self.data.mocap_pos[mocap]

    def cube_position(self) -> np.ndarray:
        return self.data.xpos[self._object]

    def peg_position(self) -> np.ndarray:
        return self.data.xpos[self._peg]

    def goal_distance(self) -> float:
        goal = self.goal_position()
        if self.task == "reach":
            return float(np.linalg.norm(self.tcp_position()[:2] - goal[:2]))
        if self.task == "push":
            return float(np.linalg.norm(self.cube_position()[:2] - goal[:2]))
        return float(np.linalg.norm(self.peg_position() - goal))  # goal: the box floor's centre

    def is_success(self) -> bool:
        return self.goal_distance() < self.success_threshold

    def node_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        return self._node_boxes(self.data)

    # --------------------------------------------------------------- control
    def reset(self, rng: np.random.Generator) -> None:
        """Place the hand, the goal and the objects for a new episode."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        quat = _yaw_quat(self.appearance.hand_yaw)
        if self.task == "peg_in_box":
            tcp = np.array([1.25 + rng.uniform(-0.05, 0.1), 0.3 + rng.uniform(-0.15, 0.15), rng.uniform(0.82, 0.9)])
            d.mocap_pos[self._box_mocap] = [1.6 + rng.uniform(-0.1, 0.1), 0.3 + rng.uniform(-0.2, 0.2), TABLE_TOP_Z + 0.01]
        else:
            tcp = np.array([1.25 + rng.uniform(-0.05, 0.1), 0.3 + rng.uniform(-0.15, 0.15), self.workspace.low[2]])
            if self.task == "reach":
                while True:
                    goal = np.array([1.6 + rng.uniform(-0.12, 0.12), 0.3 + rng.uniform(-0.22, 0.22)])
                    if np.linalg.norm(goal - tcp[:2]) > 2 * self.success_threshold:
                        break
            else:
                # People push away from themselves: the goal lies ahead of the object
                # (within 50 degrees of straight ahead). Half the hands start just behind
                # the object; the others come in from anywhere on the table, the goal's
                # side included, and go round the object first. With every hand starting
                # next to the object, the learned reward paid almost as much for the
                # gripper parked on the goal as for the cube pushed there.
                obj = np.array([1.42 + rng.uniform(-0.05, 0.12), 0.3 + rng.uniform(-0.18, 0.18)])
                angle = rng.uniform(-0.9, 0.9)
                heading = np.array([math.cos(angle), math.sin(angle)])
                goal = np.clip(obj + rng.uniform(0.15, 0.32) * heading, [1.45, 0.1], [1.68, 0.5])
                if rng.random() < PUSH_HAND_BEHIND:
                    behind = obj - (goal - obj) / np.linalg.norm(goal - obj) * rng.uniform(0.09, 0.15)
                    tcp[:2] = behind + rng.uniform(-0.03, 0.03, 2)
                else:
                    while True:
                        tcp[:2] = rng.uniform([1.2, 0.05], [1.72, 0.55])
                        if min(np.linalg.norm(tcp[:2] - obj), np.linalg.norm(tcp[:2] - goal)) > PUSH_HAND_CLEARANCE:
                            break
                q = self._object_qpos
                d.qpos[q : q + 3] = [obj[0], obj[1], TABLE_TOP_Z + 0.8 * self.cube_half_size]
                d.qpos[q + 3 : q + 7] = _yaw_quat(rng.uniform(-math.pi, math.pi))
            d.mocap_pos[self._goal_mocap] = [goal[0], goal[1], TABLE_TOP_Z + 0.001]
            d.mocap_quat[self._goal_mocap] = _yaw_quat(rng.uniform(-math.pi, math.pi))
        q = self._hand_qpos
        d.qpos[q : q + 3] = tcp
        d.qpos[q + 3 : q + 7] = quat
        d.mocap_pos[self._target_mocap] = tcp
        d.mocap_quat[self._target_mocap] = quat
        if self.task == "peg_in_box":
            p = self._peg_qpos
            d.qpos[p : p + 3] = tcp - np.array([0.0, 0.0, self.appearance.peg_half_height + 0.004])
            d.qpos[p + 3 : p + 7] = quat
        mujoco.mj_forward(m, d)
        self._target = tcp.copy()

    def step(self, action: np.ndarray) -> None:
        move = self._move @ np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self._target = self.workspace.next_target(self._target, self.data.xpos[self._hand], move, self.max_command_lead)
        self.data.mocap_pos[self._target_mocap] = self._target
        mujoco.mj_step(self.model, self.data, nstep=self.substeps)

    # ------------------------------------------------------------- rendering
    def render(self, camera: str = "third_person") -> np.ndarray:
        if self._renderer is None:  # lazily: worker processes must fork before any GL context
            self._renderer = make_renderer(self.model, self.frame_size, self.frame_size)
        self._renderer.update_scene(self.data, camera=camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
