"""X-MAGICAL's SweepToTop task, Standard and Diverse, on gymnasium 1.x and pymunk 7."""

from __future__ import annotations

import copy
import math
from array import array
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from graphirl_envs.actions import real_array
from graphirl_envs.sweep.render import (
    ALLOCENTRIC_SCALE,
    ALLOCENTRIC_VIEW,
    SceneDrawing,
    egocentric_view,
    world_box_to_normalised,
)
from graphirl_envs.sweep.physics import STEP_SECONDS
from graphirl_envs.sweep.robot import EMBODIMENTS
from graphirl_envs.sweep.world import (
    ARENA_DIAGONAL,
    ARENA_HALF_WIDTH,
    BLOCK_COUNT,
    BLOCK_SCALE_RANGE,
    GOAL_BAND,
    GOAL_LINE_Y,
    SweepWorld,
    goal_fraction,
    sample_blocks,
)


@dataclass(frozen=True)
class Variant:
    """What a reset randomises: block positions only, or their appearance as well."""

    name: str
    diverse: bool


@dataclass(frozen=True)
class ObsMode:
    """An observation mode: whether it renders images at all."""

    name: str
    renders_images: bool


VARIANTS = {"Standard": Variant("Standard", False), "Diverse": Variant("Diverse", True)}
OBS_MODES = {"multiview": ObsMode("multiview", True), "state": ObsMode("state", False)}

NODE_NAMES = ("robot", "block_0", "block_1", "block_2", "goal")
MAX_IMAGE_SIZE = 2048  # an observation or render of this size is already 12 MiB
_GOAL_BOX = tuple(min(max(v, 0.0), 1.0) for v in world_box_to_normalised(GOAL_BAND))
_GOAL_VISIBLE = _GOAL_BOX[2] > _GOAL_BOX[0] and _GOAL_BOX[3] > _GOAL_BOX[1]


# A block squeezed against a wall by the robot can sink a few hundredths into it (it
# is 100 times lighter than the robot, and the solver runs 10 iterations); positions
# are bounded with this much room beyond the walls' inner faces.
WALL_SINK_ALLOWANCE = 0.1


def state_bounds(diverse: bool) -> tuple[np.ndarray, np.ndarray]:
    """Bounds that the state vector respects: positions within the walls, plus the
    allowance above, and the distances that such positions allow."""
    a = ARENA_HALF_WIDTH + WALL_SINK_ALLOWANCE
    max_robot_block = 2.0 * a * math.sqrt(2.0) / ARENA_DIAGONAL
    max_block_goal = (GOAL_LINE_Y + a) / ARENA_DIAGONAL
    low = [-a, -a] + [-a, -a] * BLOCK_COUNT + [-1.0, -1.0] + [0.0] * (2 * BLOCK_COUNT)
    high = [a, a] + [a, a] * BLOCK_COUNT + [1.0, 1.0] + [max_robot_block] * BLOCK_COUNT + [max_block_goal] * BLOCK_COUNT
    if diverse:
        low.append(BLOCK_SCALE_RANGE[0])
        high.append(BLOCK_SCALE_RANGE[1])
    return np.array(low, dtype=np.float32), np.array(high, dtype=np.float32)


class SweepToTopEnv(gym.Env):
    """Sweep three blocks into the goal band at the top of a walled 2-D arena.

    ## Description

    X-MAGICAL's SweepToTop (Zakka et al., 2021), the cross-embodiment benchmark
    GraphIRL (Kumar et al., CoRL 2022) builds on, rebuilt on pymunk 7. The arena is
    the square [-1.1, 1.1]^2 seen from above; there is no gravity, and the blocks are
    held back by a "ground friction" of bounded force, so they slide only while
    pushed. One of four embodiments starts at (0, -0.6) facing +y: ``Gripper`` (a
    disc with two hinged fingers), or a ``ShortStick`` (0.3 long), ``MediumStick``
    (0.6) or ``LongStick`` (1.6), a bar held across the heading. The goal band is
    the strip y in [0.76, 1.16] across the top.

    The ``Standard`` variant randomises block positions only (three red squares on
    one row). ``Diverse`` (GraphIRL's Appendix B) also gives each block one of four
    colours, one of six shapes (square, circle, pentagon, hexagon, triangle, star, in
    X-MAGICAL's proportions), a size of U(0.75, 1.25) times the nominal one and an
    orientation of U(0, 2 pi). A star larger than 1.2 times nominal is taller than
    the band's 0.34 inside the walls (about 1 block in 60): the band's top edge is
    X-MAGICAL's 1.16, beyond the wall, so such a star counts only while a robot
    presses it a few hundredths into the soft wall, never at rest.

    The forces are X-MAGICAL's, and so is a consequence for the LongStick: its
    steering can hold at most 1 unit of torque, and the blocks it pushes drag on it
    with 1.5 each at their offsets from its centre. Driving straight ahead sweeps the
    whole row into the band in 14 steps from three of the four Standard layouts; from
    the fourth (blocks at x = -0.8, -0.32 and 0.16, a drag torque of about 1.4) the
    left end lags, the stick turns counter-clockwise and spills blocks, so it has to
    steer.

    ## Action Space

    ``Box(-1, 1, (2,), float32)`` for the sticks, ``(3,)`` for the Gripper:

    | index | meaning | effect |
    |-------|---------|--------|
    | 0 | forward speed | target speed ``clip(a0, -0.8, 0.8)`` units/s along the heading |
    | 1 | turn | target turn rate ``clip(40 a1, -2.5, 2.5)`` rad/s, counter-clockwise positive |
    | 2 | fingers (Gripper) | target opening ``clip(pi/8 - a2, 0, pi/8)``: a2 <= 0 open, a2 >= pi/8 closed |

    The robot follows the targets through joints of bounded force, so it takes a
    couple of steps to reach full speed. Finite actions outside [-1, 1] are clipped;
    actions of the wrong shape, or holding NaN or infinity, raise ``ValueError``.

    ## Observation Space

    ``obs_mode="multiview"`` (default), a ``Dict``:

    - ``allocentric``: ``uint8 (S, S, 3)``, the whole arena from above (S is
      ``image_size``, 84 by default);
    - ``egocentric``: ``uint8 (S, S, 3)``, a window of the same scale that follows
      the robot and turns with it, the robot at the bottom centre facing up;
    - ``boxes``: ``float32 (5, 4)``, normalised ``(x1, y1, x2, y2)`` boxes of the
      graph nodes in the allocentric image, in the order of ``node_names``:
      ``("robot", "block_0", "block_1", "block_2", "goal")``;
    - ``state``: the state vector below.

    ``obs_mode="state"``: the state vector alone, and nothing is rendered. Its 16
    entries (Standard) are the robot's x, y; each block's x, y; cos and sin of the
    robot's heading; the three robot-to-block distances and the three distances from
    each block to the line y = 1, all divided by 2 sqrt 2. Diverse appends a 17th,
    the blocks' mean size factor (each block's size is its own; the paper's single
    size entry is kept). The Gripper's finger opening is not included, so every
    embodiment has the same state layout (X-MAGICAL appended it); it follows the last
    action within about three steps. The declared bounds hold: positions within
    +-1.2 (a block squeezed into a wall by the robot sinks up to a few hundredths
    past its face) and the distances those positions allow.

    Every obs mode's ``info`` carries ``boxes`` (as above) and ``boxes_visible``
    (``bool (5,)``), and ``env.unwrapped.node_boxes()`` computes both from the
    simulator without rendering. ``env.unwrapped.camera_views(size)`` renders both
    views on demand, and ``env.unwrapped.world`` is the simulator itself (what the
    scripted experts in ``graphirl_envs.sweep.expert`` read).

    ## Rewards

    The fraction of blocks whose bounding box lies fully inside the goal band (0, 1/3,
    2/3 or 1), every step. ``info["eval_score"]`` is that fraction and
    ``info["is_success"]`` says whether all three are in; the benchmark's score is the
    value at the last step of an episode.

    ## Starting State

    The robot at (0, -0.6), heading +y, at rest, fingers open. The blocks share one
    row y ~ U(-0.1, 0.5) and take three distinct x slots out of
    {-0.8, -0.32, 0.16, 0.64}.

    ## Episode End

    Never terminates; the registered ``TimeLimit`` truncates after 100 steps
    (12.5 s of simulated time), or 50 for the LongStick, as in X-MAGICAL.

    ## Arguments

    ``gymnasium.make("GraphIRL/SweepToTop-<Embodiment>-<Variant>-v0", **kwargs)`` with

    - ``obs_mode``: ``"multiview"`` (default) or ``"state"``;
    - ``image_size``: side of the observation images, default 84;
    - ``render_mode``: ``None`` or ``"rgb_array"`` (an allocentric frame for videos);
    - ``render_size``: side of the ``rgb_array`` frame, default 384.

    ``embodiment`` (``Gripper``, ``ShortStick``, ``MediumStick``, ``LongStick``) and
    ``variant`` (``Standard``, ``Diverse``) are set by the registered id.

    ## Version History

    - v0: first release (gymnasium 1.x, pymunk 7, OpenCV rendering).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": round(1.0 / STEP_SECONDS)}
    _closed = False  # class default: a copy pickled without the attribute reads as open
    node_names = NODE_NAMES

    def __init__(
        self,
        embodiment: str = "Gripper",
        variant: str = "Standard",
        obs_mode: str = "multiview",
        image_size: int = 84,
        render_mode: str | None = None,
        render_size: int = 384,
    ):
        self.embodiment = _lookup("embodiment", embodiment, EMBODIMENTS)
        self.variant = _lookup("variant", variant, VARIANTS)
        self.obs_mode = _lookup("obs_mode", obs_mode, OBS_MODES)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; expected None or 'rgb_array'")
        for name, value in (("image_size", image_size), ("render_size", render_size)):
            _check_image_size(name, value)
        self.render_mode = render_mode
        self.image_size = int(image_size)
        self.render_size = int(render_size)

        dim = self.embodiment.action_dim
        self.action_space = spaces.Box(-1.0, 1.0, shape=(dim,), dtype=np.float32)
        self._action_shape = (dim,)
        low, high = state_bounds(self.variant.diverse)
        state_space = spaces.Box(low, high, dtype=np.float32)
        if self.obs_mode.renders_images:
            image = spaces.Box(0, 255, shape=(self.image_size, self.image_size, 3), dtype=np.uint8)
            self.observation_space = spaces.Dict(
                {
                    "allocentric": image,
                    "egocentric": image,
                    "boxes": spaces.Box(0.0, 1.0, shape=(len(NODE_NAMES), 4), dtype=np.float32),
                    "state": state_space,
                }
            )
        else:
            self.observation_space = state_space

        self._world: SweepWorld | None = None
        self._drawing: SceneDrawing | None = None
        self._mean_block_scale = 1.0
        # What a copy needs to rebuild the episode exactly (see __getstate__): the random
        # generator as the episode's blocks were drawn from it, and every action since,
        # flat (8 bytes a number: an env stepped without a time limit keeps them all).
        self._episode_start_rng: np.random.Generator | None = None
        self._episode_actions = array("d")

    # --- gymnasium API ---

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if options:  # before reseeding: a refused reset changes nothing
            raise ValueError(f"SweepToTopEnv.reset takes no options, got {sorted(options)}")
        self._check_registered_id()
        super().reset(seed=seed)
        self._episode_start_rng = copy.deepcopy(self.np_random)
        self._episode_actions = array("d")
        self._start_episode()
        obs, _, info = self._observe()
        return obs, info

    def step(self, action):
        world = self._world
        if world is None:
            world = self._require_world("step()")
        values = self._validated(action)
        world.step(values)
        self._episode_actions.extend(values)
        obs, fraction, info = self._observe()
        return obs, fraction, False, False, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("SweepToTopEnv.render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self._drawing is None:
            self._require_world("render()")
        return self._drawing.render(ALLOCENTRIC_VIEW, self.render_size)

    def close(self):
        # Let the simulator go now: spaces still alive at interpreter exit are freed
        # after pymunk's module is torn down, which prints an error for each.
        self._world = self._drawing = None
        self._closed = True
        super().close()

    # A pickled pymunk space loses its solver's warm-start impulses, and a copy made from
    # one drifts from the original within a step (chaotically, by 0.3 to 1.0 in the state
    # within 50). So a copy (pickle, copy.deepcopy) carries the episode instead: its
    # starting generator and its actions, and rebuilds the simulator by replaying them,
    # which is exact and costs one env step per step taken.
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_world"] = state["_drawing"] = None
        state["_episode_running"] = self._world is not None
        return state

    def __setstate__(self, state: dict) -> None:
        running = state.pop("_episode_running")
        self.__dict__.update(state)
        # Its own generator and actions, also when copy.copy shares the original's.
        self._np_random = copy.deepcopy(self._np_random)
        self._episode_actions = array("d", self._episode_actions)
        if running:
            now, self._np_random = self._np_random, copy.deepcopy(self._episode_start_rng)
            self._start_episode()
            self._np_random = now
            actions, width = self._episode_actions, self._action_shape[0]
            for start in range(0, len(actions), width):
                self._world.step(actions[start : start + width].tolist())

    def _start_episode(self) -> None:
        """A new simulator from the env's random generator (reset, and copies' replays)."""
        blocks = sample_blocks(self.np_random, self.variant.diverse)
        self._world = SweepWorld(self.embodiment, blocks)
        self._closed = False
        self._mean_block_scale = sum(b.scale for b in blocks) / len(blocks)
        needs_drawing = self.obs_mode.renders_images or self.render_mode is not None
        self._drawing = SceneDrawing(self._world) if needs_drawing else None

    def camera_views(self, size: int | None = None) -> dict[str, np.ndarray]:
        """Both views of the current state at ``size`` (default ``image_size``), in any
        obs mode: ``allocentric`` (the view the node boxes are defined in) first."""
        world = self._require_world("camera_views()")
        drawing = self._drawing if self._drawing is not None else SceneDrawing(world)
        size = self.image_size if size is None else _check_image_size("size", size)
        return {
            "allocentric": drawing.render(ALLOCENTRIC_VIEW, size),
            "egocentric": drawing.render(egocentric_view(*world.robot_pose()), size),
        }

    @property
    def world(self) -> SweepWorld:
        """The current episode's simulator (read it; stepping it bypasses the env)."""
        return self._require_world("world")

    # --- graph nodes ---

    def node_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """Normalised allocentric boxes ``(x1, y1, x2, y2)`` of the graph nodes and
        whether each is visible, from simulator state alone (nothing is rendered).

        Boxes are clipped to the image; a node whose clipped box has no area is not
        visible (in this fixed, whole-arena view every node always is).
        """
        return _normalised_boxes(self._require_world("node_boxes()").node_bounds())

    # --- internals ---

    def _check_registered_id(self) -> None:
        """A package id names its embodiment and variant (and sets the time limit for
        them): gym.make(id, embodiment=...) for another one would run it under that name."""
        from graphirl_envs import SWEEP_ID, SWEEP_IDS

        spec = self.spec
        if spec is None or spec.id not in SWEEP_IDS:
            return  # made directly, or registered by the user under another name
        own_id = SWEEP_ID.format(embodiment=self.embodiment.name, variant=self.variant.name)
        if spec.id != own_id:
            raise ValueError(f"{spec.id} is made with embodiment={self.embodiment.name!r}, "
                             f"variant={self.variant.name!r}, which is the env {own_id}: make that id instead "
                             f"(its time limit is that embodiment's)")

    def _require_world(self, call: str) -> SweepWorld:
        if self._world is None:
            when = "after close()" if self._closed else "before reset()"
            raise ResetNeeded(f"SweepToTopEnv.{call} called {when}: call reset() first")
        return self._world

    def _validated(self, action) -> list[float]:
        """The action as finite Python floats; out-of-range values are left for the
        robot, which clips each to its own range (the same as clipping to [-1, 1]).
        """
        if type(action) is np.ndarray and action.dtype.kind == "f" and action.shape == self._action_shape:
            values = action.tolist()  # what agents pass: one call, no conversion
        else:
            array = real_array(action, self.embodiment.name)
            if array.shape != self._action_shape:
                raise ValueError(
                    f"{self.embodiment.name} takes actions of shape {self._action_shape}, got shape {array.shape}"
                )
            values = array.tolist()
        for value in values:
            if not -math.inf < value < math.inf:  # False for NaN as well
                raise ValueError(f"action must be finite, got {values}")
        return values

    def _observe(self) -> tuple[Any, float, dict[str, Any]]:
        """Observation, goal fraction and info of the current state.

        This runs every step, so each simulator query is made once and the small
        numbers are handled as Python floats: only the returned arrays are numpy.
        """
        world = self._world
        bounds = world.node_bounds()
        boxes, visible = _normalised_boxes(bounds)
        fraction = goal_fraction(bounds[1:])
        info = {"boxes": boxes, "boxes_visible": visible, "is_success": fraction == 1.0, "eval_score": fraction}

        robot = world.robot.body
        rx, ry = robot.position
        heading = robot.angle
        # The state vector (see the class docstring), written out for BLOCK_COUNT == 3.
        (ax, ay), (bx, by), (cx, cy) = [body.position for body in world.block_bodies]
        hypot, diagonal, goal_y = math.hypot, ARENA_DIAGONAL, GOAL_LINE_Y
        values = [
            rx, ry, ax, ay, bx, by, cx, cy,
            math.cos(heading), math.sin(heading),
            hypot(ax - rx, ay - ry) / diagonal, hypot(bx - rx, by - ry) / diagonal, hypot(cx - rx, cy - ry) / diagonal,
            abs(goal_y - ay) / diagonal, abs(goal_y - by) / diagonal, abs(goal_y - cy) / diagonal,
        ]
        if self.variant.diverse:
            values.append(self._mean_block_scale)
        state = np.array(values, dtype=np.float32)
        if not self.obs_mode.renders_images:
            return state, fraction, info
        size = self.image_size
        obs = {
            "allocentric": self._drawing.render(ALLOCENTRIC_VIEW, size),
            "egocentric": self._drawing.render(egocentric_view(rx, ry, heading), size),
            "boxes": boxes.copy(),
            "state": state,
        }
        return obs, fraction, info


_ALL_VISIBLE = np.ones(len(NODE_NAMES), dtype=bool)


def _normalised_boxes(world_boxes) -> tuple[np.ndarray, np.ndarray]:
    """World boxes of the robot and blocks -> the nodes' normalised allocentric boxes
    (goal last), clipped to the image, and their visibility.

    This is :func:`world_box_to_normalised` and a clip, unrolled in plain Python: it
    runs every step, and numpy's per-call overhead on a 5 x 4 array costs more than
    the arithmetic. A node is visible if its clipped box has area.
    """
    scale = ALLOCENTRIC_SCALE
    flat = []
    visible = []
    for x0, y0, x1, y1 in world_boxes:
        u0 = 0.5 + x0 * scale
        v0 = 0.5 - y1 * scale
        u1 = 0.5 + x1 * scale
        v1 = 0.5 - y0 * scale
        # A box has x0 <= x1 and y0 <= y1, so u0 <= u1 and v0 <= v1: these four
        # comparisons tell whether any corner needs clipping at all.
        if not (0.0 <= u0 and u1 <= 1.0 and 0.0 <= v0 and v1 <= 1.0):
            u0 = 0.0 if u0 < 0.0 else 1.0 if u0 > 1.0 else u0
            v0 = 0.0 if v0 < 0.0 else 1.0 if v0 > 1.0 else v0
            u1 = 0.0 if u1 < 0.0 else 1.0 if u1 > 1.0 else u1
            v1 = 0.0 if v1 < 0.0 else 1.0 if v1 > 1.0 else v1
        flat += (u0, v0, u1, v1)
        visible.append(u1 > u0 and v1 > v0)
    flat += _GOAL_BOX
    visible.append(_GOAL_VISIBLE)
    boxes = np.array(flat, dtype=np.float32)
    boxes.shape = (len(visible), 4)
    return boxes, _ALL_VISIBLE.copy() if all(visible) else np.array(visible)


def _check_image_size(name: str, value) -> int:
    if not isinstance(value, (int, np.integer)) or not 8 <= value <= MAX_IMAGE_SIZE:
        raise ValueError(f"{name} must be an integer between 8 and {MAX_IMAGE_SIZE}, got {value!r}")
    return int(value)


def _lookup(kind: str, name: str, table: dict):
    if not isinstance(name, str) or name not in table:
        raise ValueError(f"unknown {kind} {name!r}; expected one of {sorted(table)}")
    return table[name]
