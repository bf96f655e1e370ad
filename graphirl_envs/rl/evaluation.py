"""Running a policy deterministically: the evaluations of the learning curve and the
episodes of ``eval.mp4``."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from graphirl_envs.rl.envs import make_env
from graphirl_envs.video import Mp4Writer

if TYPE_CHECKING:
    from graphirl_envs.rl.options import SACArgs


def episode_score(info: dict) -> float:
    """Success of a finished episode: the sticky flag, or SweepToTop's final score."""
    if "eval_score" in info:
        return float(info["eval_score"])
    return float(info.get("episode_success", info.get("is_success", False)))


def identity(obs):
    return obs


def evaluate(model, env, episodes: int, seed: int, prepare=identity) -> dict:
    """Deterministic episodes; ``prepare`` maps the env's observation to the policy's
    input (the training obs normalisation)."""
    scores, learned, env_returns = [], [], []
    for episode in range(episodes):
        obs, info = env.reset(seed=seed + episode)
        done, total, total_env = False, 0.0, 0.0
        while not done:
            action, _ = model.predict(prepare(obs), deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            total += reward
            total_env += info.get("env_reward", reward)
            done = terminated or truncated
        scores.append(episode_score(info))
        learned.append(total)
        env_returns.append(total_env)
    return {"success_rate": float(np.mean(scores)), "return": float(np.mean(learned)),
            "env_return": float(np.mean(env_returns))}


def write_video(model, args: SACArgs, path: Path, prepare=identity) -> None:
    """``args.video_episodes`` deterministic episodes of ``model`` as an mp4."""
    env = make_env(args, render=True)
    video = Mp4Writer(path, env.metadata.get("render_fps", 25))
    try:
        for episode in range(args.video_episodes):
            obs, _ = env.reset(seed=10_000 + episode)
            done = False
            while True:
                video.write(env.render())
                if done:
                    break
                action, _ = model.predict(prepare(obs), deterministic=True)
                obs, _, terminated, truncated, _ = env.step(action)
                done = terminated or truncated
    finally:
        video.close()
        env.close()
