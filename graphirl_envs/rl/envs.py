"""The envs of a SAC run: the evaluation env, the training vector env with the learned
reward scoring all sub-envs at once, and the goal env HER trains on."""

from __future__ import annotations

from typing import TYPE_CHECKING

import gymnasium as gym

from graphirl_envs import XARM_GOAL_IDS
from graphirl_envs.wrappers import LearnedGraphReward

if TYPE_CHECKING:
    from graphirl_envs.rl.options import SACArgs


def make_env(args: SACArgs, render: bool = False, learned_reward: bool = True) -> gym.Env:
    """One env as SAC sees it; ``learned_reward=False`` leaves the reward to a vector wrapper."""
    kwargs = {"obs_mode": "state" if args.policy == "state" else "multiview"}
    if render:
        kwargs["render_mode"] = "rgb_array"
    env = gym.make(her_env_id(args.env_id) if args.her else args.env_id, **kwargs)
    if args.reward == "learned" and learned_reward:
        # On a goal env it also gives the learned compute_reward that HER relabels with.
        env = LearnedGraphReward(env, checkpoint=args.checkpoint, distance=args.distance)
    if args.reward == "image":  # rendered and scored in each env (one encoder call per env step)
        from graphirl_envs.image_wrappers import LearnedImageReward

        env = LearnedImageReward(env, checkpoint=args.checkpoint, distance=args.distance)
    return env


def her_env_id(env_id: str) -> str:
    """The goal env HER trains on for an xArm task's id (its goal id taken as it is)."""
    goal_ids = {f"GraphIRL/{name}": goal for name, goal in XARM_GOAL_IDS.items()}
    if env_id in goal_ids.values():
        return env_id
    if env_id not in goal_ids:
        raise ValueError(f"her needs an xArm task, {sorted(goal_ids)} or their goal envs "
                         f"{sorted(goal_ids.values())}, got {env_id}")
    return goal_ids[env_id]


def make_training_venv(args: SACArgs):
    """``n_envs`` sub-envs in one process; the learned reward scores all of them in one
    encoder call per step; the monitor outside it records learned-reward returns."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    from graphirl_envs.sb3 import VecLearnedGraphReward

    if args.her:
        # HER recomputes rewards through each env's compute_reward, which needs the
        # learned reward inside the env: one encoder call per env step.
        return VecMonitor(DummyVecEnv([lambda: make_env(args) for _ in range(args.n_envs)]))
    venv = DummyVecEnv([lambda: make_env(args, learned_reward=False) for _ in range(args.n_envs)])
    if args.reward == "learned":
        venv = VecLearnedGraphReward(venv, checkpoint=args.checkpoint, distance=args.distance)
    return VecMonitor(venv)


def check_env_and_reward(args: SACArgs) -> None:
    """Make the env once as SAC will see it: an unknown env id or checkpoint, a reward for
    another task or HER on another env fail here, before an earlier run's files in
    ``out`` are removed."""
    make_env(args).close()
