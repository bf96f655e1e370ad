"""Where SweepToTop demonstrations spend their frames, and what a reward pays along them.

    python bench/probe_sweep_demos.py --data data/demos/sweep/Standard [--checkpoints NAME_OR_PATH ...]

For each embodiment's set (``<data>/<Embodiment>/boxes``): the share of frames with
0/1/2/3 blocks in the band (a block's box inside the goal node's, as in the env) and
the frames after the last block is in; then, per reward, its mean by blocks in the
band along those demonstrations, and the spread of the last frames about the goal
embedding (mean distance of each last frame's embedding to it, in reward units: the
reward of a video's own last frame). Not a speed benchmark; it prints markdown tables.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from graphirl_envs import SWEEP_EMBODIMENTS, pretrained
from reward_models.data import load_dataset
from reward_models.reward import LearnedReward

GOAL, BLOCKS = 4, [1, 2, 3]


def blocks_in_band(boxes: np.ndarray) -> np.ndarray:
    """Per frame of ``boxes`` (T, N, 4), how many blocks lie inside the goal node's box
    (the band runs off the image's top: its lower edge, y2, is what counts)."""
    goal = boxes[:, GOAL]
    inside = (boxes[:, BLOCKS, 3] <= goal[:, None, 3] + 1e-6) & (boxes[:, BLOCKS, 1] >= goal[:, None, 1] - 1e-6)
    return inside.sum(1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="a variant's folder: <out>/sweep/<Variant>")
    parser.add_argument("--checkpoints", nargs="*", default=[])
    parser.add_argument("--videos", type=int, default=200, help="first this many videos of each set")
    args = parser.parse_args()
    sets = {e: load_dataset(args.data / e / "boxes")[: args.videos] for e in SWEEP_EMBODIMENTS
            if (args.data / e / "boxes").is_dir()}
    print("| set | videos | frames (mean) | share of frames with 0 / 1 / 2 / 3 blocks in | frames after the last "
          "block is in (mean) |")
    print("|---|---:|---:|---|---:|")
    counts = {}
    for name, videos in sets.items():
        counts[name] = [blocks_in_band(v.boxes) for v in videos]
        pooled = np.concatenate(counts[name])
        share = " / ".join(f"{(pooled == k).mean():.2f}" for k in range(4))
        after = np.mean([len(c) - 1 - np.flatnonzero(c < 3).max() for c in counts[name]])
        print(f"| {name} | {len(videos)} | {np.mean([v.num_frames for v in videos]):.1f} | {share} | {after:.1f} |")
    if not args.checkpoints:
        return
    print("\n| reward | set | mean reward by blocks in the band 0 / 1 / 2 / 3 | last frames' reward (mean; "
          "10th-90th percentile) |")
    print("|---|---|---|---|")
    for checkpoint in args.checkpoints:
        reward = LearnedReward.load(pretrained.resolve(checkpoint))
        for name, videos in sets.items():
            curves = [reward.predict(v.boxes, v.mask) for v in videos]
            pooled, blocks = np.concatenate(curves), np.concatenate(counts[name])
            means = " / ".join(f"{pooled[blocks == k].mean():.2f}" if (blocks == k).any() else "–" for k in range(4))
            last = np.array([c[-1] for c in curves])
            print(f"| `{checkpoint}` | {name} | {means} | {last.mean():.2f} ({np.percentile(last, 10):.2f} to "
                  f"{np.percentile(last, 90):.2f}) |")


if __name__ == "__main__":
    main()
