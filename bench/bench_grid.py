"""What the Ray grid costs: a run through ``graphirl grid`` against the same training run directly.

    python bench/bench_grid.py [--steps 1000] [--repeats 3] [--eval-episodes 2]

XArmReach with the env reward, ``--steps`` env steps (SAC training from step 100 on),
one evaluation at the start and one at the end. Each repeat times, back to back (wall
clock, whole processes):

- one run as ``python -m graphirl_envs.train_sac`` and as ``python -m graphirl_envs.grid``
  (which starts its own local Ray and a worker, and writes the record, table and curves);
- the same run through ``run_grid`` on a Ray already up in this process, as each run of
  a long grid sees it (Ray reuses its started workers);
- two runs (seeds 0 and 1) as two plain processes side by side, as one ``graphirl grid
  --num-cpus 2`` and through ``run_grid`` on the Ray already up (2 CPUs).

The overheads are medians of each repeat's own differences and ratios (other jobs on a
shared machine slow both halves of a pair alike). The overhead for a 10k-step run is
the measured overhead in seconds over the 10k-step run's time estimated from the direct
runs' speed: a run's overhead does not grow with its length.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

LEARNING_STARTS = 100  # short runs train from their first hundred steps on, at SAC's speed
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "RAY_USAGE_STATS_ENABLED": "0"}


def train_command(steps: int, episodes: int, seed: int, out: Path) -> list[str]:
    return [sys.executable, "-m", "graphirl_envs.train_sac", "--env-id", "GraphIRL/XArmReach-v0", "--reward", "env",
            "--total-steps", str(steps), "--eval-every", str(steps), "--eval-episodes", str(episodes),
            "--learning-starts", str(LEARNING_STARTS), "--video-episodes", "0", "--no-progress", "--seed", str(seed),
            "--out", str(out)]


def grid_command(steps: int, episodes: int, seeds: list[int], out: Path) -> list[str]:
    return [sys.executable, "-m", "graphirl_envs.grid", "--tasks", "reach", "--rewards", "env",
            "--seeds", *map(str, seeds), "--out", str(out), "--num-cpus", str(len(seeds)), "--progress-every", "0",
            "--total-steps", str(steps), "--eval-every", str(steps), "--eval-episodes", str(episodes),
            "--learning-starts", str(LEARNING_STARTS)]


def timed(*commands: list[str]) -> tuple[float, list[str]]:
    """Wall time of the commands run side by side, and their outputs."""
    start = time.perf_counter()
    procs = [subprocess.Popen(c, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for c in commands]
    outputs = [p.communicate()[0] for p in procs]
    seconds = time.perf_counter() - start
    for command, proc, output in zip(commands, procs, outputs):
        if proc.returncode:
            raise SystemExit(f"{' '.join(command)} failed ({proc.returncode}):\n{output[-3000:]}")
    return seconds, outputs


def warm_grid(seeds: list[int], out: Path, steps: int, episodes: int) -> tuple[float, list[dict]]:
    """Wall time of a grid through ``run_grid`` on the Ray running in this process, and its records."""
    from graphirl_envs.rl import grid

    runs = grid.plan(["reach"], [grid.parse_reward("env")], seeds,
                     {"total_steps": steps, "eval_every": steps, "eval_episodes": episodes,
                      "learning_starts": LEARNING_STARTS})
    start = time.perf_counter()
    grid.run_grid(runs, out, progress_every=0, echo=lambda line: None)
    seconds = time.perf_counter() - start
    return seconds, [json.loads((out / f"{run.name}.json").read_text()) for run in runs]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--eval-episodes", type=int, default=2)
    args = parser.parse_args()

    from graphirl_envs.rl import grid

    keys = ("direct", "grid", "warm", "sched", "warm2", "direct2", "grid2", "sps")
    rows: dict[str, list[float]] = {k: [] for k in keys}
    os.environ["OMP_NUM_THREADS"] = "1"  # as Ray sets it for a task of one CPU
    grid.start_ray(num_cpus=2)  # this process's Ray: the runs of a long grid see it up, its workers started
    import ray

    try:
        with tempfile.TemporaryDirectory() as scratch:
            scratch = Path(scratch)
            warm_grid([0, 1], scratch / "first", 200, 1)  # starts Ray's two workers
            for k in range(args.repeats):
                seconds, (output,) = timed(train_command(args.steps, args.eval_episodes, 0, scratch / f"d{k}"))
                rows["direct"].append(seconds)
                rows["sps"].append(json.JSONDecoder().raw_decode(output, output.index("{"))[0]["steps_per_second"])
                rows["grid"].append(timed(grid_command(args.steps, args.eval_episodes, [0], scratch / f"g{k}"))[0])
                seconds, (record,) = warm_grid([0], scratch / f"w{k}", args.steps, args.eval_episodes)
                rows["warm"].append(seconds)
                rows["sched"].append(seconds - record["wall_seconds"])
                rows["warm2"].append(warm_grid([0, 1], scratch / f"v{k}", args.steps, args.eval_episodes)[0])
                rows["direct2"].append(timed(*(train_command(args.steps, args.eval_episodes, s, scratch / f"p{k}_{s}")
                                               for s in (0, 1)))[0])
                rows["grid2"].append(timed(grid_command(args.steps, args.eval_episodes, [0, 1], scratch / f"q{k}"))[0])
                print(f"repeat {k + 1}/{args.repeats}: " + ", ".join(f"{key} {v[-1]:.1f}" for key, v in rows.items()),
                      flush=True)
    finally:
        ray.shutdown()

    def median(values):
        return statistics.median(values)

    over = [g - d for g, d in zip(rows["grid"], rows["direct"])]
    warm_over = [w - d for w, d in zip(rows["warm"], rows["direct"])]
    # A 10k-step run's time: the direct run's fixed part (start-up, evaluations) plus 10k steps at its speed.
    fixed = [d - args.steps / s for d, s in zip(rows["direct"], rows["sps"])]
    t10k = [f + 10_000 / s for f, s in zip(fixed, rows["sps"])]
    print(f"\n{args.steps}-step runs (XArmReach, env reward, {args.eval_episodes} evaluation episodes), "
          f"median of {args.repeats} repeats, wall clock:\n")
    print("| what | seconds | overhead against direct |")
    print("|---|---:|---:|")
    print(f"| one run, `python -m graphirl_envs.train_sac` | {median(rows['direct']):.1f} | |")
    print(f"| one run, `graphirl grid` (starts its own Ray) | {median(rows['grid']):.1f} | "
          f"{median(over):+.1f} s ({median([o / d for o, d in zip(over, rows['direct'])]):+.1%}) |")
    print(f"| one run, `run_grid` on a Ray already up (each run of a long grid) | {median(rows['warm']):.1f} | "
          f"{median(warm_over):+.1f} s ({median([o / d for o, d in zip(warm_over, rows['direct'])]):+.1%}) |")
    print(f"| of which Ray's own part per run (elapsed minus the worker's time in `train`) | "
          f"{median(rows['sched']):.2f} | "
          f"{median([o / t for o, t in zip(rows['sched'], t10k)]):+.2%} of a 10k-step run |")
    print(f"| a 10k-step run, estimated ({median(rows['sps']):.0f} steps/s) | {median(t10k):.1f} | "
          f"own Ray {median([o / t for o, t in zip(over, t10k)]):+.1%}, Ray up "
          f"{median([o / t for o, t in zip(warm_over, t10k)]):+.1%} |")
    print(f"| two runs, two plain processes side by side | {median(rows['direct2']):.1f} | |")
    print(f"| two runs, `graphirl grid --num-cpus 2` (starts its own Ray) | {median(rows['grid2']):.1f} | "
          f"throughput {median([d / g for d, g in zip(rows['direct2'], rows['grid2'])]):.2f}x the plain "
          f"processes' |")
    print(f"| two runs, `run_grid` on a Ray of 2 CPUs already up | {median(rows['warm2']):.1f} | "
          f"throughput {median([d / g for d, g in zip(rows['direct2'], rows['warm2'])]):.2f}x |")
    # Two 10k-step runs: the same extra steps, side by side on the two cores, in each way of running them.
    extra = [t - d for t, d in zip(t10k, rows["direct"])]
    for key, what in (("grid2", "`graphirl grid --num-cpus 2`"), ("warm2", "`run_grid` on a Ray already up")):
        print(f"| two 10k-step runs, estimated: {what} | {median([g + e for g, e in zip(rows[key], extra)]):.1f} | "
              f"throughput {median([(d + e) / (g + e) for d, g, e in zip(rows['direct2'], rows[key], extra)]):.2f}x |")


if __name__ == "__main__":
    main()
