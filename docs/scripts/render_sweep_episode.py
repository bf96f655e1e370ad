"""Render the SweepToTop episode image of the docs (docs/sweep_to_top_episode.png).

    python docs/scripts/render_sweep_episode.py

Four frames of the scripted expert on SweepToTop-Gripper-Diverse-v0 (seed 0), from the
env's own ``rgb_array`` render: the start, two moments in between and the last step.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import gymnasium as gym
import numpy as np

import graphirl_envs  # noqa: F401  (registers the ids)
from graphirl_envs.experts import make_expert


def episode_frames(env_id: str, seed: int, size: int) -> list[np.ndarray]:
    env = gym.make(env_id, obs_mode="state", render_mode="rgb_array", render_size=size)
    env.reset(seed=seed)
    expert = make_expert(env)
    expert.reset()
    frames = [env.render()]
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(expert.act())
        frames.append(env.render())
        done = terminated or truncated or info["eval_score"] == 1.0
    env.close()
    return frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env-id", default="GraphIRL/SweepToTop-Gripper-Diverse-v0")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent.parent / "sweep_to_top_episode.png")
    args = parser.parse_args()
    frames = episode_frames(args.env_id, args.seed, args.size)
    picks = np.linspace(0, len(frames) - 1, 4).round().astype(int)
    gap = np.full((args.size, 6, 3), 255, np.uint8)
    row = [part for i in picks for part in (frames[i], gap)][:-1]
    image = np.concatenate(row, axis=1)
    cv2.imwrite(str(args.out), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    print(f"{args.out}: steps {picks.tolist()} of {len(frames) - 1}")


if __name__ == "__main__":
    main()
