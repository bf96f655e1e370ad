"""Benchmark of reward_models: TCC training throughput and reward inference latency.

    python bench/bench_reward_models.py            # full: 5 runs of each measurement
    python bench/bench_reward_models.py --runs 3 --train-iterations 200

Prints a Markdown table of medians over ``--runs`` runs, with the targets:

- training: the paper's 12,000 TCC iterations (90 frames, 2 videos a batch, 3 nodes,
  default augmentation, a held-out evaluation every 500 iterations) in under 5
  minutes on 2 cores;
- inference: ``LearnedReward.predict`` under 50 us per frame at batch 64 and under
  200 us for a single frame (one thread, as in an RL worker; at these batch sizes
  ``predict`` runs the regrouped numpy encoder, torch only above 64 frames).

Data are the synthetic push videos of ``reward_models.synthetic``; only the sizes
matter for speed. The machine may be shared, so compare medians, not single runs.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from reward_models.checkpoint import RewardCheckpoint, save_checkpoint
from reward_models.reward import LearnedReward
from reward_models.synthetic import push_videos
from reward_models.train import TrainConfig, Trainer, goal_and_scales

PAPER_ITERATIONS = 12000


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def bench_training(threads: int, iterations: int, runs: int) -> dict:
    torch.set_num_threads(threads)
    videos = push_videos(60, seed=0)
    trainer = Trainer(TrainConfig(data=""), videos[:54], np.random.default_rng(0))
    heldout = videos[54:]
    for _ in range(20):  # warm-up: allocator, first-call dispatch
        trainer.step()
    rates = []
    for _ in range(runs):
        start = time.perf_counter()
        for _ in range(iterations):
            trainer.step()
        rates.append(iterations / (time.perf_counter() - start))
    evaluations = []
    for _ in range(runs):
        start = time.perf_counter()
        trainer.score(heldout)
        evaluations.append(time.perf_counter() - start)
    rate = statistics.median(rates)
    evaluation = statistics.median(evaluations)
    projected = PAPER_ITERATIONS / rate + (PAPER_ITERATIONS // 500 + 1) * evaluation
    return {"rate": rate, "projected_s": projected, "trainer": trainer, "videos": videos}


def bench_predict(reward: LearnedReward, batch: int, calls: int, runs: int, masked: bool) -> float:
    rng = np.random.default_rng(batch)
    corner = rng.uniform(0.0, 0.8, size=(batch, reward.num_nodes, 2)).astype(np.float32)
    boxes = np.concatenate([corner, corner + 0.1], axis=-1)
    mask = np.ones((batch, reward.num_nodes), dtype=bool)
    if masked:
        mask[:, -1] = False
    mask_arg = mask if masked else None
    for _ in range(200):
        reward.predict(boxes, mask_arg)
    per_frame = []
    for _ in range(runs):
        start = time.perf_counter()
        for _ in range(calls):
            reward.predict(boxes, mask_arg)
        per_frame.append((time.perf_counter() - start) / (calls * batch))
    return statistics.median(per_frame) * 1e6


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5, help="repetitions per measurement (median reported)")
    parser.add_argument("--train-iterations", type=int, default=300, help="TCC iterations per timed run")
    parser.add_argument("--torch-threads", default="1,2", help="torch thread counts for training, comma-separated")
    args = parser.parse_args(argv)

    load_before = os.getloadavg()[0]
    rows = []
    trained = None
    for threads in [int(t) for t in args.torch_threads.split(",")]:
        result = bench_training(threads, args.train_iterations, args.runs)
        trained = trained or result
        minutes = result["projected_s"] / 60
        default = " (training default)" if threads == TrainConfig(data="").torch_threads else ""
        rows.append((f"TCC training, {threads} torch thread(s){default}", f"{result['rate']:.0f} it/s", "", "", ""))
        rows.append(
            (
                f"12,000 iterations, {threads} thread(s), incl. held-out evaluations (projected)",
                f"{minutes:.1f} min",
                "< 5 min on 2 cores",
                "yes" if minutes < 5 else "no",
                "",
            )
        )

    torch.set_num_threads(1)
    trainer = trained["trainer"]
    goal, scales = goal_and_scales(trainer.encoder, trained["videos"][:54])
    with tempfile.TemporaryDirectory() as tmp:
        path = save_checkpoint(
            os.path.join(tmp, "bench.safetensors"),
            RewardCheckpoint(trainer.encoder, goal, scales, trainer.node_names),
        )
        reward = LearnedReward.load(path)
    for batch, calls, target in ((1, 3000, 200.0), (64, 300, 50.0)):
        for masked in (False, True):
            us = bench_predict(reward, batch, calls, args.runs, masked)
            label = f"predict, batch {batch}{', one node masked' if masked else ''}"
            rows.append((label, f"{us:.1f} us/frame", f"< {target:.0f} us", "yes" if us < target else "no", f"{us * batch:.0f} us/call"))

    print(f"reward_models benchmark, {datetime.date.today().isoformat()}")
    print(f"machine: {cpu_name()}, {os.cpu_count()} logical cores; torch {torch.__version__}, "
          f"python {platform.python_version()}; median of {args.runs} runs")
    print(f"1-minute load average: {load_before:.1f} at start, {os.getloadavg()[0]:.1f} at end (above 0 = shared)")
    print()
    print("| measurement | median | target | met | note |")
    print("|---|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
