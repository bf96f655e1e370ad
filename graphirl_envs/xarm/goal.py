"""The xArm tasks as goal-conditioned envs (gymnasium-robotics' ``GoalEnv``), for
hindsight experience replay (HER).

    env = gym.make("GraphIRL/XArmPushGoal-v0")                          # env reward
    env = LearnedGraphReward(gym.make("GraphIRL/XArmPushGoal-v0"))      # learned reward
    # SB3: SAC("MultiInputPolicy", venv, replay_buffer_class=HerReplayBuffer,
    #          replay_buffer_kwargs={"copy_info_dict": True, ...})

Observations are ``{"observation", "achieved_goal", "desired_goal"}``. HER stores each
transition once more with the goal moved to where the task's object went later in the
episode and asks ``compute_reward`` what the reward would have been. For the learned
reward that is the reward of the transition's own graph (``info["boxes"]``, hence
``copy_info_dict``) with the goal node's box, in every graph camera, replaced by the
goal's geoms projected at the new goal: what the wrapped env would have returned with
the goal there (boxes within 1e-6: the env projects through a precomputed linear map,
this through the camera's pose). ``LearnedGraphReward`` hands its reward model to
:meth:`XArmGoalEnv.compute_learned_reward`, so HER finds the learned ``compute_reward``.

Only ``gymnasium_robotics.core.GoalEnv`` is used. Importing it runs
``gymnasium_robotics/__init__``, which registers gymnasium-robotics' own ids (Fetch and
others, whose Fetch envs fail on MuJoCo 3.12 and later); none of them is made here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium_robotics.core import GoalEnv

from graphirl_envs.geometry import boxes_from_points, project_points
from graphirl_envs.mujoco_boxes import geom_outline_points, view_node_name
from graphirl_envs.xarm.base import XArmEnv
from graphirl_envs.xarm.peg_in_box import XArmPegInBoxEnv
from graphirl_envs.xarm.push import XArmPushEnv
from graphirl_envs.xarm.reach import XArmReachEnv


@dataclass(frozen=True)
class GoalLayout:
    """Where a task's goal lives: its state vector's entries that stay in
    ``observation`` (the goal's, and anything relative to it, move out), the object
    whose position is the achieved goal (a method of the task), how many of its
    coordinates count (2: on the table, 3: in space) and the graph node that marks the
    goal (its geoms sit on the goal's mocap body, so they move with the goal)."""

    goal_free_state: np.ndarray
    achieved: str
    goal_dims: int
    goal_node: str


# Reach's state: TCP position and velocity (0:6), goal (6:9), goal minus TCP (9:12).
# Push's: TCP (0:6), cube position (6:9), orientation (9:13), velocities (13:19), goal
# (19:22), cube minus TCP (22:25), goal minus cube (25:28). PegInBox's: TCP (0:6), peg
# position (6:9), goal (9:12), goal minus peg (12:15).
GOAL_LAYOUTS: dict[type, GoalLayout] = {
    XArmReachEnv: GoalLayout(np.r_[0:6], "tcp_position", 2, "goal"),
    XArmPushEnv: GoalLayout(np.r_[0:19, 22:25], "cube_position", 2, "goal"),
    XArmPegInBoxEnv: GoalLayout(np.r_[0:9], "peg_position", 3, "box"),
}
GOAL_FREE_STATE = GOAL_LAYOUTS[XArmPushEnv].goal_free_state  # Push's, as before the goal ids
STATE_SIZE = 28  # Push's state vector


def goal_layout(task: XArmEnv) -> GoalLayout:
    for kind, layout in GOAL_LAYOUTS.items():
        if isinstance(task, kind):
            return layout
    raise TypeError(f"no goal layout for {type(task).__name__}; the goal envs are "
                    f"{[kind.__name__ for kind in GOAL_LAYOUTS]}")


class GoalProjector:
    """The boxes of a task's goal node, in every graph camera, for any goal position.

    The goal node's geoms are rigid on the goal's mocap body, which never turns: their
    world outline is a fixed set of points translated by the goal position. A goal of
    ``goal_dims`` 2 lies at the goal's own height. Called with goals (B, 2 or 3) it
    returns boxes float32 (B, C, 4) and visibility (B, C), one column per graph camera,
    for the nodes ``self.node_indices`` of ``task.node_names``.
    """

    def __init__(self, task: XArmEnv, node: str | None = None):
        model, data = task.model, task.data
        layout = goal_layout(task)
        node = layout.goal_node if node is None else node
        self.goal_dims = layout.goal_dims
        mujoco.mj_forward(model, data)
        goal = np.array(task.goal_position(), dtype=np.float64)
        outlines = [geom_outline_points(model, g) @ data.geom_xmat[g].reshape(3, 3).T + (data.geom_xpos[g] - goal)
                    for g in task.node_geom_ids[node]]
        self._outline = np.concatenate(outlines)
        self._height = float(goal[2])
        self._cameras = []
        for name in task.graph_cameras:
            cam = model.camera(name).id
            self._cameras.append((data.cam_xpos[cam].copy(), data.cam_xmat[cam].reshape(3, 3).copy(),
                                  float(model.cam_fovy[cam])))
        self.node_indices = np.array([task.node_names.index(view_node_name(node, c)) for c in task.graph_cameras])

    def __call__(self, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        goals = np.asarray(goals, dtype=np.float64).reshape(-1, self.goal_dims)
        centres = goals if self.goal_dims == 3 else np.column_stack([goals, np.full(len(goals), self._height)])
        points = (centres[:, None, :] + self._outline[None]).reshape(-1, 3)
        starts = np.arange(len(goals)) * len(self._outline)
        boxes, visible = [], []
        for camera in self._cameras:
            uv, depth = project_points(points, *camera, width=1, height=1)
            b, v = boxes_from_points(uv, depth, starts)
            boxes.append(b)
            visible.append(v)
        return np.stack(boxes, axis=1).astype(np.float32), np.stack(visible, axis=1)


class GoalRewards:
    """The goal layout of one task and the rewards of transitions with any goal: the
    env's ``-||achieved - desired||^2`` or a learned reward's, relabelled from the
    transitions' boxes. One implementation for the goal envs and GoalConditionedPush."""

    def __init__(self, task: XArmEnv):
        self.task = task
        self.layout = goal_layout(task)
        self.project_goal = GoalProjector(task)
        dims = self.layout.goal_dims
        goal = spaces.Box(-np.inf, np.inf, shape=(dims,), dtype=np.float32)
        self.observation_space = spaces.Dict({
            "observation": spaces.Box(-np.inf, np.inf, shape=(len(self.layout.goal_free_state),), dtype=np.float32),
            "achieved_goal": goal,
            "desired_goal": goal,
        })

    def observation(self, state: np.ndarray) -> dict[str, np.ndarray]:
        dims = self.layout.goal_dims
        return {
            "observation": state[self.layout.goal_free_state],
            "achieved_goal": getattr(self.task, self.layout.achieved)()[:dims].astype(np.float32),
            "desired_goal": self.task.goal_position()[:dims].astype(np.float32),
        }

    def _goals(self, goals, name: str) -> np.ndarray:
        goals = np.asarray(goals, dtype=np.float64)
        dims = self.layout.goal_dims
        if goals.ndim not in (1, 2) or goals.shape[-1] != dims:
            raise ValueError(f"{type(self.task).__name__}: {name} must have shape ({dims},) or (B, {dims}), "
                             f"got {goals.shape}")
        return goals.reshape(-1, dims)

    def _goal_pairs(self, achieved_goal, desired_goal) -> tuple[np.ndarray, np.ndarray]:
        achieved = self._goals(achieved_goal, "achieved_goal")
        desired = self._goals(desired_goal, "desired_goal")
        if len(achieved) != len(desired):
            raise ValueError(f"{len(achieved)} achieved goals but {len(desired)} desired goals")
        return achieved, desired

    def rewards(self, reward_model, achieved_goal, desired_goal, info) -> np.ndarray:
        """Rewards (B,) of transitions (the env's if ``reward_model`` is None)."""
        achieved, desired = self._goal_pairs(achieved_goal, desired_goal)
        if reward_model is None:
            return -np.square(achieved - desired).sum(axis=1)
        infos = [info] if isinstance(info, dict) else list(info)
        if len(infos) != len(desired):
            raise ValueError(f"compute_reward got {len(desired)} goals but {len(infos)} info dicts")
        if any("boxes" not in i or "boxes_visible" not in i for i in infos):
            raise KeyError("compute_reward needs each transition's info['boxes'] and info['boxes_visible'] "
                           "(HER: copy_info_dict=True)")
        boxes = np.stack([i["boxes"] for i in infos]).astype(np.float32)
        visible = np.stack([i["boxes_visible"] for i in infos]).astype(bool)
        nodes = self.project_goal.node_indices
        boxes[:, nodes], visible[:, nodes] = self.project_goal(desired)
        return np.asarray(reward_model.predict(boxes, visible), dtype=np.float64)

    def compute_reward(self, reward_model, achieved_goal, desired_goal, info):
        """A scalar for one transition (goals (D,), one info dict), else an array (B,)."""
        rewards = self.rewards(reward_model, achieved_goal, desired_goal, info)
        return float(rewards[0]) if np.ndim(desired_goal) == 1 else rewards

    def never(self, achieved_goal, desired_goal) -> bool | np.ndarray:
        """The tasks never end by themselves: False for each transition."""
        _, desired = self._goal_pairs(achieved_goal, desired_goal)
        return False if np.ndim(desired_goal) == 1 else np.zeros(len(desired), dtype=bool)


class XArmGoalEnv:
    """The task's state-mode env as a ``gymnasium_robotics.core.GoalEnv`` (mixed in
    before the task class; the concrete classes below).

    Observations: ``observation`` the state vector without the goal's entries,
    ``achieved_goal`` the task object's position, ``desired_goal`` the goal's, float32.
    The step reward is ``compute_reward(achieved_goal, desired_goal, info)``: the
    task's reward from the float32 goals. ``compute_terminated`` and
    ``compute_truncated`` are False (the 50-step limit is gym.make's ``TimeLimit``).
    """

    _goal: GoalRewards

    def __init__(self, obs_mode: str = "state", **kwargs):
        if obs_mode != "state":
            raise ValueError(f"{type(self).__name__} observes the state vector only (obs_mode='state'), "
                             f"got obs_mode={obs_mode!r}; render_mode='rgb_array' still renders frames")
        super().__init__(obs_mode="state", **kwargs)
        self._goal = GoalRewards(self)
        self.observation_space = self._goal.observation_space

    def _observation(self, boxes: np.ndarray):
        return self._goal.observation(self._state_vector())

    def step(self, action):
        obs, _, terminated, truncated, info = super().step(action)
        reward = self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        return obs, reward, terminated, truncated, info

    def compute_reward(self, achieved_goal, desired_goal, info):
        """The env reward of one transition (goals (D,): a float) or of a batch ((B, D): (B,))."""
        return self._goal.compute_reward(None, achieved_goal, desired_goal, info)

    def compute_learned_reward(self, reward_model, achieved_goal, desired_goal, info):
        """``compute_reward`` for a learned reward (``LearnedGraphReward``'s): the reward of
        each transition's boxes (``info``: one dict or one per transition) with the
        goal node's boxes moved to ``desired_goal``."""
        return self._goal.compute_reward(reward_model, achieved_goal, desired_goal, info)

    def compute_terminated(self, achieved_goal, desired_goal, info):
        return self._goal.never(achieved_goal, desired_goal)

    def compute_truncated(self, achieved_goal, desired_goal, info):
        return self._goal.never(achieved_goal, desired_goal)


def _goal_docstring(task: type) -> str:
    layout = GOAL_LAYOUTS[task]
    where = {2: "xy on the table", 3: "xyz"}[layout.goal_dims]
    return (f"{task.__name__[:-3]} as a goal env (gymnasium-robotics' GoalEnv, for HER).\n\n"
            f"``observation`` ({len(layout.goal_free_state)},): the state vector without the goal's "
            f"entries; ``achieved_goal`` ({layout.goal_dims},): the {layout.achieved[:-9]} position, {where}; "
            f"``desired_goal`` ({layout.goal_dims},): the goal's (graph node {layout.goal_node!r}). "
            f"Arguments, action space, dynamics and info as ``{task.__name__}`` in obs_mode='state'; see "
            f":class:`XArmGoalEnv`.\n\n## Version History\n* v0: first release.")


class XArmReachGoalEnv(XArmGoalEnv, XArmReachEnv, GoalEnv):
    __doc__ = _goal_docstring(XArmReachEnv)


class XArmPushGoalEnv(XArmGoalEnv, XArmPushEnv, GoalEnv):
    __doc__ = _goal_docstring(XArmPushEnv)


class XArmPegInBoxGoalEnv(XArmGoalEnv, XArmPegInBoxEnv, GoalEnv):
    __doc__ = _goal_docstring(XArmPegInBoxEnv)


class GoalConditionedPush(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """XArmPush (state mode, any reward wrappers inside) in the goal-env layout: the
    wrapper the ``GraphIRL/XArmPushGoal-v0`` id replaces, kept for existing code. Its
    ``compute_reward`` is the wrapped env's reward: the learned one if a
    :class:`~graphirl_envs.wrappers.LearnedGraphReward` is inside, else the env's."""

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)  # no arguments: env.spec rebuilds it
        gym.Wrapper.__init__(self, env)
        task = env.unwrapped
        if not isinstance(task, XArmPushEnv) or isinstance(task, XArmGoalEnv):
            raise TypeError(f"GoalConditionedPush needs XArmPush, got {type(task).__name__}")
        if task.obs_mode != "state":
            raise ValueError(f"GoalConditionedPush needs obs_mode='state', got {task.obs_mode!r}")
        if env.observation_space.shape != (STATE_SIZE,):
            raise ValueError(f"GoalConditionedPush expects XArmPush's {STATE_SIZE}-number state vector, "
                             f"got observations of shape {env.observation_space.shape}")
        try:  # anywhere in the wrapper stack, so no learned reward is missed
            self._reward_model = env.get_wrapper_attr("reward_model")
        except AttributeError:
            self._reward_model = None
        self._goal = GoalRewards(task)
        self.observation_space = self._goal.observation_space

    def reset(self, **kwargs):
        state, info = self.env.reset(**kwargs)
        return self._goal.observation(state), info

    def step(self, action):
        state, reward, terminated, truncated, info = self.env.step(action)
        return self._goal.observation(state), reward, terminated, truncated, info

    def compute_reward(self, achieved_goal, desired_goal, info: Any | Sequence[dict]):
        return self._goal.compute_reward(self._reward_model, achieved_goal, desired_goal, info)

    def compute_terminated(self, achieved_goal, desired_goal, info):
        return self._goal.never(achieved_goal, desired_goal)

    def compute_truncated(self, achieved_goal, desired_goal, info):
        return self._goal.never(achieved_goal, desired_goal)
