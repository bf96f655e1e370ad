"""How often an xArm joint swings fast: per task, the episodes (random actions, and the
scripted expert's) in which some arm joint's speed exceeds a threshold after a step.

    python bench/probe_elbow_speed.py [--episodes 200] [--threshold 10]

Nothing holds the arm's redundant seventh degree of freedom, so near a stretched or
folded pose the elbow can swing fast; this counts how often, without changing the
dynamics. Prints a markdown table (episodes with a joint above the threshold, and
the fastest joint speed seen).
"""

from __future__ import annotations

import argparse

import graphirl_envs  # first: it selects the headless GL back end before mujoco loads

import gymnasium as gym
import mujoco
import numpy as np

from graphirl_envs.experts import make_expert

TASKS = [f"GraphIRL/{name}" for name in graphirl_envs.XARM_TASKS]


def episode_peaks(env, seed: int, policy) -> tuple[float, float]:
    """The fastest arm-joint speed (rad/s) of one whole episode (to its time limit):
    at the ends of the 40 ms control steps, and at any 2 ms physics substep."""
    task = env.unwrapped
    dofs = task._arm_dofs
    substep_peak = [0.0]

    def watch(model, data):  # MuJoCo calls it in every mj_step; it only reads
        substep_peak[0] = max(substep_peak[0], float(np.abs(data.qvel[dofs]).max()))

    env.reset(seed=seed)
    act = policy(seed)
    step_peak = 0.0
    substep_peak[0] = 0.0
    mujoco.set_mjcb_control(watch)
    try:
        while True:
            _, _, terminated, truncated, _ = env.step(act())
            step_peak = max(step_peak, float(np.abs(task.data.qvel[dofs]).max()))
            if terminated or truncated:
                return step_peak, max(substep_peak[0], step_peak)
    finally:
        mujoco.set_mjcb_control(None)


_EXPERTS: dict = {}


def expert_policy(env):
    """The scripted expert of ``env`` as a policy factory (one per env, cached)."""
    if id(env) not in _EXPERTS:
        expert = make_expert(env, noise_scale=0.0, seed=0)

        def factory(seed):
            expert.reset()
            return expert.act

        _EXPERTS[id(env)] = factory
    return _EXPERTS[id(env)]


def random_policy(env):
    def factory(seed):
        env.action_space.seed(seed)
        return env.action_space.sample

    return factory


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--threshold", type=float, default=10.0, help="rad/s")
    args = parser.parse_args()
    print(f"| task | policy | episodes with a joint above {args.threshold:g} rad/s: at step ends | "
          "at any substep | fastest (rad/s) |")
    print("|---|---|---|---|---|")
    for env_id in TASKS:
        env = gym.make(env_id, obs_mode="state")
        for name, make_policy in (("random", random_policy), ("expert", expert_policy)):
            policy = make_policy(env)
            peaks = np.array([episode_peaks(env, seed, policy) for seed in range(args.episodes)])
            fast = (peaks > args.threshold).sum(axis=0)
            print(f"| {env_id.split('/')[-1]} | {name} | {fast[0]} of {args.episodes} | {fast[1]} of {args.episodes} "
                  f"| {peaks[:, 1].max():.1f} |", flush=True)
        env.close()


if __name__ == "__main__":
    main()
