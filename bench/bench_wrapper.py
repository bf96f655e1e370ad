"""What LearnedGraphReward costs: state-mode steps per second with and without it.

    python bench/bench_wrapper.py [--steps 500] [--repeats 15] [--tasks ENV_ID ...]

Single env: ``gym.make(id, obs_mode="state")`` against the same env wrapped in
``LearnedGraphReward``. Vectorised: 8 envs in one process, a gymnasium sync vector
env against the same wrapped in ``LearnedGraphRewardVector`` (one encoder call per
step for all 8). The wrapper uses the shipped reward of each task (a checkpoint of the
paper's size). Pinned to one core, CPU time (--clock wall for wall-clock). Each repeat
times the unwrapped env and then the wrapped one, back to back, so the overhead is the
median of the repeats' own ratios: on a shared machine, other jobs slow both halves of a
pair alike, where comparing medians taken minutes apart mixes their noise in.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

# CPU time of this process: other jobs on a shared machine do not inflate it
# (--clock wall for wall-clock time).
CLOCK = time.process_time

import graphirl_envs  # noqa: F401  (headless GL before mujoco loads)

import gymnasium as gym
import numpy as np
import torch
from threadpoolctl import threadpool_limits

from graphirl_envs.wrappers import LearnedGraphReward, LearnedGraphRewardVector

TASKS = ["GraphIRL/XArmReach-v0", "GraphIRL/XArmPush-v0", "GraphIRL/XArmPegInBox-v0",
         "GraphIRL/SweepToTop-LongStick-Diverse-v0"]


def steps_per_second(env, actions: np.ndarray, vector: bool) -> float:
    env.reset(seed=0)
    start = CLOCK()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if not vector and (terminated or truncated):
            env.reset()
    elapsed = CLOCK() - start
    return len(actions) * (actions.shape[1] if vector else 1) / elapsed


def products_alone_seconds(reward_model, batch: int, calls: int = 2000) -> float:
    """CPU seconds per call of the encoder's matrix products alone, for ``batch`` frames."""
    encoder = reward_model.encoder
    nodes, size = encoder.num_nodes, encoder.feature_size
    hidden, embedding = encoder.hidden_size, encoder.embedding_size
    rng = np.random.default_rng(0)

    def array(*shape):
        return rng.standard_normal(shape).astype(np.float32)

    # The shapes the reward's kernels use (SpatialInteractionEncoder.numpy_weights): the
    # third product's rows padded to a multiple of 4 and ending in (1, partner count); the
    # one-frame kernel's first product has a bias row too.
    rows, bias_row = batch * nodes, int(batch == 1)
    features, first_w = array(rows, size + bias_row), array(size + bias_row, 3 * hidden)
    partners, pairs = array(batch, nodes, 1, nodes), array(batch, nodes, nodes, hidden)
    node_hidden, second_then_agg = array(rows + (-rows) % 4, 2 * hidden + 2), array(2 * hidden + 2, hidden)
    pooled, out_w = array(batch, hidden), array(hidden, embedding)
    times = []
    for _ in range(5):
        start = CLOCK()
        for _ in range(calls):
            features @ first_w
            partners @ pairs
            node_hidden @ second_then_agg
            pooled @ out_w
        times.append((CLOCK() - start) / calls)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--clock", choices=("cpu", "wall"), default="cpu")
    parser.add_argument("--tasks", nargs="+", default=TASKS, metavar="ENV_ID", help="env ids (default: %(default)s)")
    args = parser.parse_args()
    global CLOCK
    CLOCK = time.process_time if args.clock == "cpu" else time.perf_counter
    torch.set_num_threads(1)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    print(f"State-mode env steps/s, one core, {args.clock} clock, {args.steps} steps x {args.repeats} repeats "
          "(steps/s: medians; overhead: median of the repeats' paired ratios)\n")
    print(f"| task | single | single + reward | overhead | added per step | products alone | {args.num_envs} envs | "
          f"{args.num_envs} envs + reward | overhead | added per env step | products alone |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for env_id in args.tasks:
        plain_env = gym.make(env_id, obs_mode="state")
        wrapped_env = LearnedGraphReward(gym.make(env_id, obs_mode="state"))
        rng = np.random.default_rng(0)
        single = rng.uniform(-1, 1, (args.steps, *plain_env.action_space.shape)).astype(np.float32)
        vec_steps = max(1, args.steps // args.num_envs)
        batched = rng.uniform(-1, 1, (vec_steps, args.num_envs, *plain_env.action_space.shape)).astype(np.float32)
        plain_vec = gym.make_vec(env_id, num_envs=args.num_envs, vectorization_mode="sync", obs_mode="state")
        wrapped_vec = LearnedGraphRewardVector(
            gym.make_vec(env_id, num_envs=args.num_envs, vectorization_mode="sync", obs_mode="state"))
        rates = {k: [] for k in ("single", "wrapped", "vec", "wrapped_vec")}
        for _ in range(args.repeats):
            rates["single"].append(steps_per_second(plain_env, single, vector=False))
            rates["wrapped"].append(steps_per_second(wrapped_env, single, vector=False))
            rates["vec"].append(steps_per_second(plain_vec, batched, vector=True))
            rates["wrapped_vec"].append(steps_per_second(wrapped_vec, batched, vector=True))
        med = {k: statistics.median(v) for k, v in rates.items()}
        single_cost = statistics.median(p / w for p, w in zip(rates["single"], rates["wrapped"])) - 1.0
        vec_cost = statistics.median(p / w for p, w in zip(rates["vec"], rates["wrapped_vec"])) - 1.0
        with threadpool_limits(1, user_api="blas"):
            single_floor = products_alone_seconds(wrapped_env.reward_model, 1) * med["single"]
            vec_floor = products_alone_seconds(wrapped_env.reward_model, args.num_envs) * med["vec"] / args.num_envs
        # The same overheads as absolute costs: microseconds added to each env step.
        single_us = 1e6 * single_cost / med["single"]
        vec_us = 1e6 * vec_cost / med["vec"]
        print(f"| {env_id.split('/')[1]} | {med['single']:,.0f} | {med['wrapped']:,.0f} | {100 * single_cost:+.0f}% | "
              f"{single_us:.0f} us | {100 * single_floor:.0f}% | {med['vec']:,.0f} | {med['wrapped_vec']:,.0f} | "
              f"{100 * vec_cost:+.0f}% | {vec_us:.0f} us | {100 * vec_floor:.0f}% |")
        for env in (plain_env, wrapped_env, plain_vec, wrapped_vec):
            env.close()


if __name__ == "__main__":
    main()
