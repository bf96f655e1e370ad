"""RLlib: SAC on a learned-reward id, named by its string like any gymnasium id.

    pip install "ray[rllib]"
    python examples/rllib_sac.py --env-id GraphIRL/XArmReach-GraphIRL-v0 --iterations 20

The ``graphirl_envs:`` prefix makes every RLlib worker import the package (which
registers the ids) before it makes the env. ``gym_env_vectorize_mode="vector_entry_point"``
has RLlib build each runner's sub-envs with the id's vector entry point: one reward
call per step for all of them (RLlib's default, "sync", wraps every sub-env on its own:
the same rewards, one call per sub-env).
"""

from __future__ import annotations

import argparse
import json
import time

import torch


def main(argv: list[str] | None = None) -> dict:
    from ray.rllib.algorithms.sac import SACConfig

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env-id", default="GraphIRL/XArmReach-GraphIRL-v0", help="a -GraphIRL- id")
    parser.add_argument("--iterations", type=int, default=20, help="RLlib training iterations")
    parser.add_argument("--num-envs", type=int, default=4, help="sub-envs of the (local) env runner")
    parser.add_argument("--learning-starts", type=int, default=2_000, help="env steps before the first update")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)  # small networks: more threads only slow them down

    config = (
        SACConfig()
        .environment(f"graphirl_envs:{args.env_id}", env_config={"obs_mode": "state"})
        .env_runners(num_env_runners=0, num_envs_per_env_runner=args.num_envs,
                     gym_env_vectorize_mode="vector_entry_point")
        .training(gamma=0.95, num_steps_sampled_before_learning_starts=args.learning_starts)
        .debugging(seed=args.seed)
    )
    algo = config.build_algo()
    start = time.perf_counter()
    returns = []
    try:
        for _ in range(args.iterations):
            result = algo.train()
            mean = result["env_runners"].get("episode_return_mean")
            returns.append(None if mean is None or mean != mean else float(mean))  # no episode ended: NaN
        steps = result["env_runners"]["num_env_steps_sampled_lifetime"]
    finally:
        algo.stop()
    summary = {"env_id": args.env_id, "env_steps": int(steps),
               "steps_per_second": round(steps / (time.perf_counter() - start), 1),
               "learned_return_mean": returns}
    print(json.dumps(summary, indent=2))
    return summary


if __name__ == "__main__":
    main()
