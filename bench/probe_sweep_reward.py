"""How much a learned SweepToTop reward pays for finishing the sweep.

    python bench/probe_sweep_reward.py [--checkpoints sweep_longstick_from_standard ...]

A SAC policy on the LongStick earned the scripted expert's learned return while putting
about 0.6 of the blocks in the goal, against the expert's 0.96: the reward did not pay
the last few centimetres. This probe takes the final frame of scripted-expert episodes
(every block in the band) and edits its boxes, with no physics step:

* every block moved down by 0.1, 0.2 or 0.3 world units (0.1 already takes most
  blocks out of the band, whose lower edge is 0.76);
* one block moved down by 0.3 (a partial sweep), with the share of episodes where
  that pays at least as much as the finished frame;
* the robot's box made 2x or 3x as tall about its centre (a tilted stick: the
  LongStick's box is 0.73 wide, and other embodiments' boxes are taller).

A reward that trains the finish falls clearly with the blocks moved down, and does not
rise when the robot's box changes shape. Not a speed benchmark; it prints a markdown table.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

from graphirl_envs.experts import expert_episode, make_expert
from graphirl_envs.sweep.sweep_to_top import _NORMALISED_PER_WORLD_UNIT as PER_UNIT
from graphirl_envs.wrappers import LearnedGraphReward

ROBOT, BLOCKS = 0, slice(1, 4)
DROPS = (0.1, 0.2, 0.3)  # world units
TALLER = (2.0, 3.0)


def moved_down(boxes: np.ndarray, nodes, distance: float) -> np.ndarray:
    """``boxes`` with ``nodes`` moved ``distance`` world units down the arena (image v grows)."""
    out = boxes.copy()
    out[nodes, 1::2] += distance * PER_UNIT
    return out


def taller(boxes: np.ndarray, node: int, factor: float) -> np.ndarray:
    out = boxes.copy()
    centre, half = 0.5 * (out[node, 1] + out[node, 3]), 0.5 * (out[node, 3] - out[node, 1]) * factor
    out[node, 1], out[node, 3] = centre - half, centre + half
    return out


def final_frames(env_id: str, episodes: int, seed: int) -> list[np.ndarray]:
    """The last boxes of the scripted expert's successful episodes."""
    env = gym.make(env_id, obs_mode="state")
    frames = []
    for episode in range(episodes):
        infos = expert_episode(env, make_expert(env, noise_scale=0.0, seed=seed + episode), seed + episode)
        if infos[-1]["is_success"] and infos[-1]["boxes_visible"].all():
            frames.append(infos[-1]["boxes"])
    env.close()
    if not frames:
        raise SystemExit(f"no scripted-expert episode of {env_id} ended with every block in the goal")
    return frames


def probe(checkpoint: str | None, env_id: str, frames: list[np.ndarray]) -> dict:
    env = LearnedGraphReward(gym.make(env_id, obs_mode="state"), checkpoint=checkpoint)
    predict = env.reward_model.predict
    variants = {"final": lambda b: b}
    variants |= {f"all down {d}": (lambda d: lambda b: moved_down(b, BLOCKS, d))(d) for d in DROPS}
    variants |= {f"robot x{f} tall": (lambda f: lambda b: taller(b, ROBOT, f))(f) for f in TALLER}
    rewards = {name: predict(np.stack([edit(b) for b in frames])) for name, edit in variants.items()}
    # One block left behind: the best of the three choices, as a policy would find it.
    one_down = np.array([max(predict(moved_down(b, [k], 0.3)[None])[0] for k in range(1, 4)) for b in frames])
    env.close()
    return {"name": checkpoint or "shipped default", "episodes": len(frames),
            "mean": {k: float(v.mean()) for k, v in rewards.items()},
            "one down": float(one_down.mean()), "one down >= final": float((one_down >= rewards["final"]).mean())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoints", nargs="+", default=["sweep_longstick_from_standard",
                                                              "sweep_longstick_from_standard_mlp"])
    parser.add_argument("--env-id", default="GraphIRL/SweepToTop-LongStick-Diverse-v0")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=2000)
    args = parser.parse_args()
    frames = final_frames(args.env_id, args.episodes, args.seed)
    results = [probe(c, args.env_id, frames) for c in args.checkpoints]
    print(f"{args.env_id}, final frames of {len(frames)} scripted-expert successes\n")
    print("| reward | final | every block down " + " / ".join(map(str, DROPS)) + " | one block down 0.3 (best) | "
          "episodes where one down >= final | robot box " + " / ".join(f"{f:g}x" for f in TALLER) + " as tall |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in results:
        m = r["mean"]
        drops = " / ".join(f"{m[f'all down {d}']:.2f}" for d in DROPS)
        tall = " / ".join(f"{m[f'robot x{f} tall']:.2f}" for f in TALLER)
        print(f"| {r['name']} | {m['final']:.2f} | {drops} | {r['one down']:.2f} | {r['one down >= final']:.2f} | {tall} |")


if __name__ == "__main__":
    main()
