"""What LearnedGraphReward costs: state-mode steps per second with and without it, its
share of SAC's training time, and predict against the encoder's matrix-product floor.

    python bench/bench_wrapper.py [--steps 500] [--repeats 15] [--tasks ENV_ID ...]

Single env: ``gym.make(id, obs_mode="state")`` against the same env wrapped in
``LearnedGraphReward``. Vectorised: 8 envs in one process, a gymnasium sync vector
env against the same wrapped in ``LearnedGraphRewardVector`` (one encoder call per
step for all 8). The wrapper uses the shipped reward of each task (a checkpoint of the
paper's size). Pinned to one core, CPU time (--clock wall for wall-clock). Each repeat
times the unwrapped env and then the wrapped one, back to back, so the overhead is the
median of the repeats' own ratios: on a shared machine, other jobs slow both halves of a
pair alike, where comparing medians taken minutes apart mixes their noise in.

Two more tables, with their targets:

- **Share of SAC**: the reward's added time per env step (single env, and per env step
  over the 8 envs) against stable-baselines3 SAC's ``learn()`` time per env step at the
  main job's settings (:class:`graphirl_envs.rl.SACArgs` defaults: 4 sub-envs,
  one gradient step per vector step, batch 256, 2x256 networks, state policy, env
  reward, torch on one thread), timed in the same repeats. Target: at most 2%.
- **predict vs floor**: ``predict`` on batches of 8 frames or more (boxes from the
  task's own random rollouts) against the encoder's matrix products alone, the shapes
  its numpy kernels multiply (``NumpyEncoder.product_shapes``) written into
  preallocated outputs, and the torch encoder (one thread) for comparison, interleaved
  within each repeat (the ratio is the median of the repeats' own ratios). Target: at
  most 2x the floor.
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


def products_alone_seconds(reward_model, batch: int, calls: int = 2000, runs: int = 5) -> float:
    """CPU seconds per call of the encoder's matrix products alone, for ``batch`` frames:
    the shapes its numpy kernels multiply (``NumpyEncoder.product_shapes``), C-ordered
    float32 as theirs are, written into preallocated outputs as theirs are."""
    rng = np.random.default_rng(0)
    products = []
    for left, right in reward_model.encoder.product_shapes(batch):
        a = rng.standard_normal(left).astype(np.float32)
        b = rng.standard_normal(right).astype(np.float32)
        products.append((a, b, np.matmul(a, b)))
    times = []
    for _ in range(runs):
        start = CLOCK()
        for _ in range(calls):
            for a, b, out in products:
                np.matmul(a, b, out=out)
        times.append((CLOCK() - start) / calls)
    return statistics.median(times)


def sac_seconds_per_env_step(env_id: str, steps: int):
    """A SAC model at the main job's settings on ``env_id`` (env reward), its buffer filled
    past ``learning_starts``, and a function timing ``learn()`` over ``steps`` env steps."""
    from graphirl_envs.rl import SACArgs
    from graphirl_envs.rl.envs import make_training_venv
    from graphirl_envs.rl.loop import build_sac

    args = SACArgs(env_id=env_id, reward="env", learning_starts=512)
    model = build_sac(args, make_training_venv(args))
    model.learn(args.learning_starts + 8 * args.n_envs)  # untimed: the buffer past learning_starts

    def timed() -> float:
        start = CLOCK()
        model.learn(steps, reset_num_timesteps=False)
        return (CLOCK() - start) / steps

    return model, timed


def rollout_frames(env_id: str, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Boxes and visibility of ``count`` post-step frames of random-action episodes."""
    env = gym.make(env_id, obs_mode="state")
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    boxes, visible = [], []
    while len(boxes) < count:
        _, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        boxes.append(info["boxes"])
        visible.append(info["boxes_visible"])
        if terminated or truncated:
            env.reset()
    env.close()
    return np.stack(boxes), np.stack(visible)


def per_frame_seconds(function, batch: int, repeats: int) -> float:
    """Median CPU seconds per frame of ``function()`` on ``batch`` frames."""
    calls = max(3, 4000 // batch)
    function()
    times = []
    for _ in range(repeats):
        start = CLOCK()
        for _ in range(calls):
            function()
        times.append((CLOCK() - start) / calls / batch)
    return statistics.median(times)


def torch_embedder(reward_model):
    """The torch module of the reward's encoder (one thread), on numpy boxes: what predict
    would cost in torch."""
    from reward_models.features import graph_features
    from reward_models.models import build_encoder

    module = build_encoder(**reward_model.encoder.config())
    module.load_state_dict({k: torch.from_numpy(v) for k, v in reward_model.encoder.state_dict().items()})
    forward = module.eval().frozen_forward()

    def embed(boxes, visible):
        with torch.inference_mode():
            return forward(torch.from_numpy(graph_features(boxes, visible)), torch.from_numpy(visible)).numpy()

    return embed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--clock", choices=("cpu", "wall"), default="cpu")
    parser.add_argument("--tasks", nargs="+", default=TASKS, metavar="ENV_ID", help="env ids (default: %(default)s)")
    parser.add_argument("--sac-steps", type=int, default=400, help="env steps per timed SAC learn() (default: 400)")
    parser.add_argument("--batches", type=int, nargs="+", default=[8, 16, 64, 256, 1024],
                        help="predict batch sizes (default: %(default)s)")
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
    shares, floors = [], []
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
        sac_model, sac_timed = sac_seconds_per_env_step(env_id, args.sac_steps)
        sac_times = []
        for _ in range(args.repeats):
            rates["single"].append(steps_per_second(plain_env, single, vector=False))
            rates["wrapped"].append(steps_per_second(wrapped_env, single, vector=False))
            rates["vec"].append(steps_per_second(plain_vec, batched, vector=True))
            rates["wrapped_vec"].append(steps_per_second(wrapped_vec, batched, vector=True))
            sac_times.append(sac_timed())
        sac_model.get_env().close()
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
        sac_us = 1e6 * statistics.median(sac_times)
        shares.append(f"| {env_id.split('/')[1]} | {sac_us:,.0f} us | {single_us:.0f} us | "
                      f"{100 * single_us / sac_us:.1f}% "
                      f"| {vec_us:.0f} us | {100 * vec_us / sac_us:.1f}% |")
        reward_model = wrapped_env.reward_model
        boxes, visible = rollout_frames(env_id, max(args.batches))
        embed_torch = torch_embedder(reward_model)
        for batch in args.batches:
            b, v = boxes[:batch], visible[:batch]
            # Interleaved, one of each per repeat: the ratio is the median of the repeats' own
            # ratios, so other jobs' load slows both sides of each pair alike.
            times = {"predict": [], "floor": [], "torch": []}
            for _ in range(args.repeats):
                times["predict"].append(per_frame_seconds(lambda: reward_model.predict(b, v), batch, 1))
                with threadpool_limits(1, user_api="blas"):
                    calls = max(3, 4000 // batch)
                    times["floor"].append(products_alone_seconds(reward_model, batch, calls, runs=1) / batch)
                times["torch"].append(per_frame_seconds(lambda: embed_torch(b, v), batch, 1))
            predict, floor, in_torch = (statistics.median(times[k]) for k in ("predict", "floor", "torch"))
            ratio = statistics.median(p / f for p, f in zip(times["predict"], times["floor"]))
            floors.append(f"| {env_id.split('/')[1]} | {batch} | {1e6 * predict:.2f} us | {1e6 * floor:.2f} us | "
                          f"{ratio:.2f}x | {1e6 * in_torch:.2f} us |")
        for env in (plain_env, wrapped_env, plain_vec, wrapped_vec):
            env.close()
    print(f"\nShare of SAC: the reward's added time per env step against SB3 SAC's learn() time per env step "
          f"(SACArgs defaults: 4 sub-envs, 1 gradient step per vector step, batch 256, 2x256, torch 1 thread; "
          f"{args.sac_steps} env steps x {args.repeats} repeats). Target: at most 2%.\n")
    print(f"| task | SAC learn per env step | single: reward per step | share | {args.num_envs} envs: reward per env "
          f"step | share |")
    print("|---|---:|---:|---:|---:|---:|")
    print("\n".join(shares))
    print("\npredict vs the encoder's matrix-product floor, per frame (boxes of the task's random rollouts; torch: "
          "the same encoder in torch, one thread, features included). Target: at most 2x the floor.\n")
    print("(predict, floor, torch: medians; ratio: median of the repeats' paired ratios)\n")
    print("| task | batch | predict | products floor | ratio | torch encoder |")
    print("|---|---:|---:|---:|---:|---:|")
    print("\n".join(floors))


if __name__ == "__main__":
    main()
