"""What a demonstration video looks like: palettes, shapes, and one random draw per video.

The palettes are chosen so that a classical colour detector can tell the roles apart
(see :mod:`graphirl_envs.demos.detector`), even after video compression: scene
surfaces (table, floor, sleeve) have saturation at most 0.1; skin is warm with
saturation 0.3 to 0.55; task objects and markers are strongly saturated colours, at
least 50 degrees of hue apart within one video.
"""

from __future__ import annotations

import colorsys
from dataclasses import asdict, dataclass

import numpy as np

# Saturated colours for markers, objects, pegs and boxes: name -> RGB in [0, 1].
OBJECT_COLOURS = {
    "red": (0.86, 0.08, 0.08),
    "orange": (0.95, 0.45, 0.02),
    "yellow": (0.95, 0.85, 0.05),
    "green": (0.08, 0.72, 0.18),
    "blue": (0.08, 0.28, 0.92),
    "magenta": (0.85, 0.08, 0.75),
}
MARKER_SHAPES = ("disc", "square", "triangle")  # 3 x 6 colours = the paper's 18 markers
PUSH_OBJECTS = ("cube", "cylinder", "hexagonal_prism", "triangular_prism", "block")
PEG_SHAPES = ("cylinder", "square_prism", "hexagonal_prism", "capsule")
TABLE_TEXTURES = ("flat", "checker", "gradient", "noise")
# Light to dark skin: warm hue, saturation 0.3-0.6.
SKIN_TONES = ((0.93, 0.76, 0.64), (0.87, 0.66, 0.52), (0.76, 0.55, 0.40), (0.60, 0.42, 0.30), (0.45, 0.30, 0.21))
MIN_HUE_GAP = 50.0  # degrees between the saturated colours of one video

# The nominal third-person camera: the xArm envs' camera (assets/xarm7/workspace.xml),
# aimed at the point of its optical axis 2 cm above the table top. (A target of
# (1.45, 0.3, 0.60) tilted it 6 degrees further down than the envs' camera: every demo
# box sat about 0.1 of the image higher than the robot's.)
CAMERA_POS = np.array([2.25, 0.3, 1.45])
CAMERA_TARGET = np.array([1.2717, 0.3, 0.60])
# PegInBox's second graph view, as the env's "side" camera (assets/xarm7/scene_peg_in_box.xml)
SIDE_CAMERA_POS = np.array([1.5, -0.25, 1.45])
SIDE_CAMERA_TARGET = np.array([1.5, 0.3, 0.62])


def hue_degrees(rgb) -> float:
    return 360.0 * colorsys.rgb_to_hsv(*rgb)[0]


def _hue_gap(a: float, b: float) -> float:
    gap = abs(a - b) % 360.0
    return min(gap, 360.0 - gap)


def pick_colours(count: int, rng: np.random.Generator) -> list[str]:
    """``count`` distinct palette colours, pairwise at least ``MIN_HUE_GAP`` apart."""
    names = list(OBJECT_COLOURS)
    while True:
        chosen = list(rng.choice(names, size=count, replace=False))
        hues = [hue_degrees(OBJECT_COLOURS[c]) for c in chosen]
        if all(_hue_gap(a, b) >= MIN_HUE_GAP for i, a in enumerate(hues) for b in hues[i + 1 :]):
            return [str(c) for c in chosen]


def _desaturated(rng: np.random.Generator, max_saturation: float, value: tuple[float, float]) -> tuple:
    h = rng.uniform(0.0, 1.0)
    s = rng.uniform(0.0, max_saturation)
    v = rng.uniform(*value)
    return tuple(round(c, 4) for c in colorsys.hsv_to_rgb(h, s, v))


@dataclass(frozen=True)
class Appearance:
    """One video's look. Every field is JSON-friendly (stored with the video)."""

    table_rgb1: tuple
    table_rgb2: tuple
    table_texture: str
    table_texrepeat: float
    floor_rgb: tuple
    skin_rgb: tuple
    sleeve_rgb: tuple
    hand_yaw: float  # radians; which way the fingers point
    light_dir: tuple
    light_diffuse: float
    ambient: float
    camera_pos: tuple
    camera_target: tuple
    camera_fovy: float
    goal_shape: str | None = None  # Reach and Push
    goal_colour: str | None = None
    goal_radius: float = 0.0
    object_shape: str | None = None  # Push
    object_colour: str | None = None
    object_half_size: float = 0.0
    peg_shape: str | None = None  # PegInBox
    peg_colour: str | None = None
    peg_radius: float = 0.0
    peg_half_height: float = 0.0
    box_colour: str | None = None
    box_half_extent: tuple = ()
    box_wall_half_height: float = 0.0
    side_camera_pos: tuple = ()  # PegInBox: the graph's second view
    side_camera_target: tuple = ()
    side_camera_fovy: float = 0.0

    def to_json(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


def sample_appearance(task: str, rng: np.random.Generator) -> Appearance:
    """Draw a video's appearance for ``task`` ("reach", "push" or "peg_in_box")."""
    direction = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), -1.0])
    camera_pos = CAMERA_POS + rng.uniform([-0.15, -0.2, -0.1], [0.15, 0.2, 0.15])
    common = dict(
        table_rgb1=_desaturated(rng, 0.1, (0.25, 0.9)),
        table_rgb2=_desaturated(rng, 0.1, (0.25, 0.9)),
        table_texture=str(rng.choice(TABLE_TEXTURES)),
        table_texrepeat=float(rng.uniform(2.0, 10.0)),
        floor_rgb=_desaturated(rng, 0.1, (0.2, 0.6)),
        skin_rgb=tuple(np.clip(np.array(SKIN_TONES[rng.integers(len(SKIN_TONES))]) * rng.uniform(0.95, 1.05), 0, 1)),
        sleeve_rgb=_desaturated(rng, 0.1, (0.1, 0.8)),
        hand_yaw=float(rng.uniform(-0.35, 0.35)),
        light_dir=tuple(direction / np.linalg.norm(direction)),
        light_diffuse=float(rng.uniform(0.35, 0.7)),
        ambient=float(rng.uniform(0.2, 0.4)),
        camera_pos=tuple(camera_pos),
        camera_target=tuple(CAMERA_TARGET + rng.uniform([-0.08, -0.08, -0.04], [0.08, 0.08, 0.04])),
        camera_fovy=float(rng.uniform(45.0, 55.0)),
    )
    if task == "reach":
        (goal,) = pick_colours(1, rng)
        return Appearance(**common, goal_shape=str(rng.choice(MARKER_SHAPES)), goal_colour=goal,
                          goal_radius=float(rng.uniform(0.04, 0.055)))
    if task == "push":
        goal, obj = pick_colours(2, rng)
        return Appearance(**common, goal_shape=str(rng.choice(MARKER_SHAPES)), goal_colour=goal,
                          goal_radius=float(rng.uniform(0.045, 0.06)),
                          object_shape=str(rng.choice(PUSH_OBJECTS)), object_colour=obj,
                          object_half_size=float(rng.uniform(0.028, 0.042)))
    if task == "peg_in_box":
        peg, box = pick_colours(2, rng)
        return Appearance(**common, peg_shape=str(rng.choice(PEG_SHAPES)), peg_colour=peg,
                          peg_radius=float(rng.uniform(0.022, 0.032)), peg_half_height=float(rng.uniform(0.03, 0.045)),
                          box_colour=box, box_half_extent=(float(rng.uniform(0.11, 0.14)), float(rng.uniform(0.12, 0.16))),
                          box_wall_half_height=float(rng.uniform(0.06, 0.08)),
                          side_camera_pos=tuple(SIDE_CAMERA_POS + rng.uniform([-0.12, -0.1, -0.1], [0.12, 0.1, 0.1])),
                          side_camera_target=tuple(SIDE_CAMERA_TARGET + rng.uniform(-0.06, 0.06, 3)),
                          side_camera_fovy=float(rng.uniform(45.0, 55.0)))
    raise ValueError(f"unknown demonstration task {task!r}; expected 'reach', 'push' or 'peg_in_box'")
