"""A trained state policy against the scripted expert, on the reward it trained on.

    python bench/probe_policy.py RUN_DIR [RUN_DIR ...] [--episodes 50]

RUN_DIR is a ``train_sac`` output (``policy.safetensors``, ``config.json``; for the
SAC table's runs, ``bench/bench_sac.py --run --keep DIR``). Each policy runs the
evaluation episodes of its training run (seed 1,000,000 + its seed), and so does the
scripted expert: their success (SweepToTop: the final fraction of blocks in the goal)
and their return from the run's reward. A policy that earns the expert's return with
less success shows a reward, not SAC, at fault.

On XArmPush each episode is also sorted by where the cube ended:

* **success**: the cube came within the success radius of the goal;
* **untouched**: the cube moved less than 2 cm;
* **short**: the cube was pushed, and ended nearer the goal than it started but not
  within the radius at any step;
* **wrong way**: the cube ended farther from the goal than it started.

with the mean final cube-to-goal distance and the TCP-to-cube distance at the end, and
per outcome the last reward and where the TCP ended. Not a speed benchmark.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import graphirl_envs  # noqa: F401  (headless GL before mujoco loads)

import gymnasium as gym
import numpy as np

from graphirl_envs.experts import make_expert
from graphirl_envs.rl import SavedPolicy, episode_score
from graphirl_envs.wrappers import LearnedGraphReward
from graphirl_envs.xarm.push import XArmPushEnv

MOVED = 0.02  # m: less than this, the cube was not pushed


def run_episode(env, make_act, seed: int) -> dict:
    """One episode; ``make_act()``, called after the reset, gives the obs -> action map."""
    obs, _ = env.reset(seed=seed)
    act = make_act()
    task = env.unwrapped
    push = isinstance(task, XArmPushEnv)
    if push:
        start = task.goal_distance()
        cube_start = task.cube_position()[:2].copy()
    total, done, info = 0.0, False, {}
    while not done:
        obs, reward, terminated, truncated, info = env.step(act(obs))
        total += reward
        done = terminated or truncated
    if not push:
        return {"score": episode_score(info), "return": total}
    end = task.goal_distance()
    moved = float(np.linalg.norm(task.cube_position()[:2] - cube_start))
    if info["episode_success"]:
        outcome = "success"
    elif moved < MOVED:
        outcome = "untouched"
    elif end > start:
        outcome = "wrong way"
    else:
        outcome = "short"
    tcp_to_goal = float(np.linalg.norm(task.tcp_position()[:2] - task.goal_position()[:2]))
    return {"score": episode_score(info), "outcome": outcome, "return": total, "last_reward": float(reward),
            "start": start, "end": end,
            "tcp_to_cube": float(info["gripper_to_cube_distance"]), "tcp_to_goal": tcp_to_goal}


def probe(run: Path, episodes: int) -> dict[str, list[dict]]:
    config = json.loads((run / "config.json").read_text())
    if config["policy"] != "state":
        raise SystemExit(f"{run}: a {config['policy']!r} policy run; this probe runs state policies")
    env = gym.make(config["env_id"], obs_mode="state")
    if config["reward"] == "learned":
        env = LearnedGraphReward(env, checkpoint=config["checkpoint"], distance=config["distance"])
    policy = SavedPolicy(run / "policy.safetensors", env.action_space)
    seed = 1_000_000 + config["seed"]
    def expert():
        scripted = make_expert(env)
        if hasattr(scripted, "reset"):  # SweepToTop's expert plans per episode
            scripted.reset()
        return lambda _obs: np.clip(scripted.act(), -1, 1).astype(np.float32)

    expert_runs, policy_runs = [], []
    for episode in range(episodes):
        expert_runs.append(run_episode(env, expert, seed + episode))
        policy_runs.append(run_episode(env, lambda: policy, seed + episode))
    env.close()
    return {"policy": policy_runs, "expert": expert_runs}


OUTCOMES = ("success", "untouched", "short", "wrong way")


def score_row(name: str, runs: dict[str, list[dict]]) -> str:
    policy, expert = runs["policy"], runs["expert"]
    return (f"| {name} | {np.mean([r['score'] for r in policy]):.2f} / {np.mean([r['score'] for r in expert]):.2f} | "
            f"{np.mean([r['return'] for r in policy]):.2f} / {np.mean([r['return'] for r in expert]):.2f} |")


def summary_row(name: str, runs: list[dict]) -> str:
    shares = " | ".join(f"{np.mean([r['outcome'] == o for r in runs]):.2f}" for o in OUTCOMES)
    return (f"| {name} | {shares} | {np.mean([r['return'] for r in runs]):.1f} | "
            f"{np.mean([r['start'] for r in runs]):.3f} -> {np.mean([r['end'] for r in runs]):.3f} | "
            f"{np.mean([r['tcp_to_cube'] for r in runs]):.3f} |")


def outcome_rows(name: str, runs: list[dict]) -> list[str]:
    """Per outcome: how the episodes end (the last reward is what parking there earns)."""
    rows = []
    for outcome in OUTCOMES:
        chosen = [r for r in runs if r["outcome"] == outcome]
        if chosen:
            mean = {k: np.mean([r[k] for r in chosen]) for k in ("last_reward", "end", "tcp_to_cube", "tcp_to_goal")}
            rows.append(f"| {name} | {outcome} | {len(chosen)} | {mean['last_reward']:.2f} | {mean['end']:.3f} | "
                        f"{mean['tcp_to_cube']:.3f} | {mean['tcp_to_goal']:.3f} |")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--episodes", type=int, default=50)
    args = parser.parse_args()
    results = {run: probe(run, args.episodes) for run in args.runs}
    print("| run | success: policy / expert | return: policy / expert |")
    print("|---|---:|---:|")
    for run, result in results.items():
        print(score_row(run.name, result))
    pushes = {run: result for run, result in results.items() if "outcome" in result["policy"][0]}
    if not pushes:
        return
    print("\n| run | success | untouched | short | wrong way | return | cube to goal (m), start -> end | "
          "TCP to cube at the end (m) |")
    print("|---|---:|---:|---:|---:|---:|---|---:|")
    details = []
    for run, result in pushes.items():
        print(summary_row(run.name, result["policy"]))
        print(summary_row(f"{run.name}: scripted expert", result["expert"]))
        details += outcome_rows(run.name, result["policy"]) + outcome_rows(f"{run.name}: expert", result["expert"])
    print("\n| run | outcome | episodes | last reward | cube to goal (m) | TCP to cube (m) | TCP to goal (m) |")
    print("|---|---|---:|---:|---:|---:|---:|")
    print("\n".join(details))


if __name__ == "__main__":
    main()
