"""Where a learned PegInBox reward pays most: the reward over a grid of peg positions.

    python bench/probe_peg_reward.py [--checkpoints xarm_peg_in_box xarm_peg_in_box_mlp]

Points on one camera ray project to the same image position, so the boxes of the peg
and the open box in one camera's image cannot tell a peg inside the box from one
nearer the camera and higher up, except by the peg's box being a little larger. The
env's graph therefore has a second view (the ``side`` camera); a reward trained on
the paper's one-view graph is probed on ``graph_cameras=("third_person",)``. This
probe puts the peg (no arm, no physics step) on a grid around the box of each of a few
episodes and compares the best reward within the success radius (8 cm of the box
floor's centre) with the best outside it, and says where that outside maximum is. A
best-outside reward as high as the best inside one lets SAC's policy drift off the
task with no loss of reward.

Not a speed benchmark; it prints a markdown table like the others.
"""

from __future__ import annotations

import argparse

import graphirl_envs  # noqa: F401  (headless GL before mujoco loads)

import gymnasium as gym
import mujoco
import numpy as np

from graphirl_envs import pretrained
from graphirl_envs.wrappers import LearnedGraphReward
from graphirl_envs.xarm.peg_in_box import PEG_HALF_HEIGHT
from reward_models.checkpoint import load_checkpoint

SIDE = np.arange(-0.24, 0.2401, 0.03)  # peg offsets from the box floor's centre in x and y (m)
HEIGHTS = np.arange(0.0, 0.2801, 0.035)  # peg bottom above the box floor (m)


def peg_grid_rewards(env) -> tuple[np.ndarray, np.ndarray]:
    """Peg-centre offsets from the goal ``(P, 3)`` and the learned reward at each."""
    task = env.unwrapped
    goal = task.goal_position().copy()
    offsets = np.array([(x, y, z + PEG_HALF_HEIGHT) for x in SIDE for y in SIDE for z in HEIGHTS])
    qpos = task._peg_qpos
    boxes, visible = [], []
    for offset in offsets:
        task.data.qpos[qpos : qpos + 3] = goal + offset
        task.data.qpos[qpos + 3 : qpos + 7] = [1.0, 0.0, 0.0, 0.0]
        mujoco.mj_kinematics(task.model, task.data)
        b, v = task.node_boxes()
        boxes.append(b)
        visible.append(v)
    return offsets, env.reward_model.predict(np.stack(boxes), np.stack(visible))


def probe(checkpoint: str, episodes: int, seed: int) -> dict:
    one_view = load_checkpoint(pretrained.resolve(checkpoint, task=None)).node_names == ("peg", "box")
    cameras = ("third_person",) if one_view else None
    env = LearnedGraphReward(gym.make("GraphIRL/XArmPegInBox-v0", obs_mode="state", graph_cameras=cameras),
                             checkpoint=checkpoint)
    task = env.unwrapped
    inside, outside, where, resting = [], [], [], []
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        offsets, rewards = peg_grid_rewards(env)
        success = np.linalg.norm(offsets, axis=1) < task.success_threshold
        inside.append(rewards[success].max())
        outside.append(rewards[~success].max())
        where.append(offsets[~success][np.argmax(rewards[~success])])
        floor = np.argmin(np.linalg.norm(offsets - [0.0, 0.0, PEG_HALF_HEIGHT], axis=1))
        resting.append(rewards[floor])
    env.close()
    return {"name": repr(env.reward_model), "inside": float(np.mean(inside)), "outside": float(np.mean(outside)),
            "resting": float(np.mean(resting)), "where": np.mean(where, axis=0),
            "outside_wins": float(np.mean(np.array(outside) >= np.array(inside)))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoints", nargs="+", default=["xarm_peg_in_box", "xarm_peg_in_box_mlp"],
                        help="shipped names or paths")
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--seed", type=int, default=300)
    args = parser.parse_args()
    print(f"XArmPegInBox-v0, {args.episodes} episodes; peg on a {len(SIDE)}x{len(SIDE)}x{len(HEIGHTS)} grid; "
          "offsets (x towards the camera, y, z up) from the box floor's centre\n")
    print("| reward | peg resting on the floor's centre | best within 8 cm | best outside | "
          "where the best outside is (x, y, z cm) | episodes where outside >= within |")
    print("|---|---:|---:|---:|---|---:|")
    for checkpoint in args.checkpoints:
        r = probe(checkpoint, args.episodes, args.seed)
        x, y, z = 100 * r["where"]
        print(f"| {checkpoint} | {r['resting']:.2f} | {r['inside']:.2f} | {r['outside']:.2f} | "
              f"({x:+.0f}, {y:+.0f}, {z:+.0f}) | {r['outside_wins']:.2f} |")


if __name__ == "__main__":
    main()
