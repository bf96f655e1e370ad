"""Bring your own RL code: stable-baselines3 SAC on a learned-reward id, written as for
any gymnasium env (the package's own trainer is ``graphirl``).

    python examples/sb3_own_code.py                                    # XArmReach, 20,000 steps
    python examples/sb3_own_code.py --env-id GraphIRL/XArmPush-GraphIRL-v0 --steps 300000

The id ``GraphIRL/<Env>-GraphIRL-v0`` is the env with its shipped GraphIRL reward built
in; ``info["env_reward"]`` keeps the env's own.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env

import graphirl_envs  # noqa: F401  (registers the ids)


def success(info: dict) -> float:
    """A finished episode's success: SweepToTop's final score, the xArm tasks' flag."""
    return float(info["eval_score"]) if "eval_score" in info else float(info["episode_success"])


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env-id", default="GraphIRL/XArmReach-GraphIRL-v0", help="a -GraphIRL- id")
    parser.add_argument("--steps", type=int, default=20_000, help="env steps, all sub-envs together")
    parser.add_argument("--n-envs", type=int, default=4)
    parser.add_argument("--learning-starts", type=int, default=2_000)
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    # These networks are small: torch's default of one thread per core makes SAC several
    # times slower (5 to 13x measured on 2 cores), never faster.
    torch.set_num_threads(1)
    # obs_mode="state": one flat vector, what MlpPolicy takes. The default "multiview"
    # observation is a dict of images, boxes and state, which needs MultiInputPolicy (a CNN).
    venv = make_vec_env(args.env_id, n_envs=args.n_envs, seed=args.seed, env_kwargs={"obs_mode": "state"})
    # make_vec_env puts a Monitor on each env, outside the reward built into the id: the
    # episode returns SB3 records (ep_rew_mean) are learned-reward returns. With a reward
    # wrapper of your own, put the statistics outside it as well.
    model = SAC("MlpPolicy", venv, learning_starts=args.learning_starts, gamma=0.95, seed=args.seed, verbose=0)
    start = time.perf_counter()
    model.learn(args.steps)
    seconds = time.perf_counter() - start

    env = gym.make(args.env_id, obs_mode="state")
    scores, returns, env_returns = [], [], []
    for episode in range(args.eval_episodes):
        obs, info = env.reset(seed=1_000 + episode)
        done, total, total_env = False, 0.0, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            total += reward
            total_env += info["env_reward"]
            done = terminated or truncated
        scores.append(success(info))
        returns.append(total)
        env_returns.append(total_env)
    env.close()
    venv.close()
    result = {"env_id": args.env_id, "steps": args.steps, "steps_per_second": round(args.steps / seconds, 1),
              "success_rate": float(np.mean(scores)), "learned_return": float(np.mean(returns)),
              "env_return": float(np.mean(env_returns))}
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
