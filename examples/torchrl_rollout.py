"""TorchRL: a learned-reward id as a TorchRL env, one env and a batch of them.

    pip install torchrl
    python examples/torchrl_rollout.py --env-id GraphIRL/XArmPush-GraphIRL-v0

``GymEnv`` takes the id like any gymnasium id. For a batch, wrap ``gym.make_vec`` of the
id (one reward call per step for all sub-envs) in ``GymWrapper``: TorchRL takes vector
envs that reset within the step, ``autoreset_mode="SameStep"``.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import torch
from torchrl.envs import GymEnv, GymWrapper

import graphirl_envs  # noqa: F401  (registers the ids)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env-id", default="GraphIRL/XArmReach-GraphIRL-v0", help="a -GraphIRL- id")
    parser.add_argument("--steps", type=int, default=100, help="steps of each rollout")
    parser.add_argument("--num-envs", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    env = GymEnv(args.env_id, obs_mode="state")
    env.set_seed(args.seed)
    start = time.perf_counter()
    single = env.rollout(args.steps)  # random actions, up to the end of the episode
    single_seconds = time.perf_counter() - start
    env.close()

    envs = GymWrapper(gym.make_vec(args.env_id, args.num_envs, obs_mode="state", autoreset_mode="SameStep"))
    envs.set_seed(args.seed)
    start = time.perf_counter()
    batch = envs.rollout(args.steps, break_when_any_done=False)  # sub-envs reset as their episodes end
    batch_seconds = time.perf_counter() - start
    envs.close()

    # The vector env's info entries come along in the batch (learned_reward, env_reward,
    # ...); a sub-env that ended and reset within a step has its in final_info instead.
    nxt = batch["next"]
    stepped = ~nxt["done"].squeeze(-1)
    result = {
        "env_id": args.env_id,
        "steps": single.shape[0],
        "return": float(single["next", "reward"].sum()),
        "batch_shape": list(batch.shape),
        "batch_episodes_ended": int(nxt["done"].sum()),
        "batch_reward_is_learned": bool(torch.allclose(nxt["reward"].squeeze(-1)[stepped].double(),
                                                       nxt["learned_reward"][stepped], atol=1e-5)),
        "batch_reward_is_not_the_env_reward": bool((nxt["reward"].squeeze(-1).double() != nxt["env_reward"]).all()),
        "steps_per_second": {"one_env": round(single.shape[0] / single_seconds, 1),
                             f"{args.num_envs}_envs": round(batch.numel() / batch_seconds, 1)},
    }
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
