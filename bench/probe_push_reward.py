"""Where a learned Push reward pays most: scripted-policy returns and probes of its landscape.

    python bench/probe_push_reward.py [--checkpoint xarm_push] [--episodes 20]

A reward can rise along expert episodes and still lead SAC astray: a policy looks for
the reward's maximum anywhere. Four probes, all on XArmPush-v0 with simulator boxes:

* returns of scripted policies: the expert, "park" (drive the gripper to the goal and
  stay; it pushes the cube only when the cube is in its way) and "stay";
* the hover peak: the best reward over a grid of TCP positions with the cube still at
  its start, against the expert's final reward (the gap is what pushing earns);
* back-off: the reward at the expert's final state with the TCP moved straight back
  from the cube by 0 to 12 cm (a reward that peaks away from contact pays for
  hovering behind the cube, not for touching it);
* the last stretch: the cube put 30 to 0 cm from the goal on its start-to-goal line,
  the reward with the TCP pushing it (touching its far side) against the best over
  the grid of TCP positions (a reward that pays more for the TCP elsewhere than for
  pushing lets SAC stop short and park).

Not a speed benchmark; it prints a markdown table like the others.
"""

from __future__ import annotations

import argparse

import graphirl_envs  # noqa: F401  (headless GL before mujoco loads)

import gymnasium as gym
import mujoco
import numpy as np

from graphirl_envs.experts import make_expert
from graphirl_envs.wrappers import LearnedGraphReward
from graphirl_envs.xarm.base import GRIPPER_DOWN_QUAT, IK_POSTURE, TCP_TO_LINK7
from graphirl_envs.xarm.kinematics import solve_ik

BACK_OFFS = (0.0, 0.02, 0.04, 0.06, 0.08, 0.12)
CUBE_TO_GOAL = (0.30, 0.20, 0.15, 0.10, 0.05, 0.0)
PUSH_CONTACT = 0.012  # TCP this far behind the cube's face: the fingers touch it (as the expert)
ROLE_SWAPS = {"none": (0, 1, 2), "gripper <-> cube": (1, 0, 2), "gripper <-> goal": (2, 1, 0),
              "cube <-> goal": (0, 2, 1)}  # node orders of ("gripper", "cube", "goal")


def rollout(env, policy, seed: int) -> tuple[float, float, bool]:
    """One 50-step episode: learned return, last reward, episode success."""
    env.reset(seed=seed)
    expert = make_expert(env)
    total, reward, info = 0.0, 0.0, {}
    for _ in range(50):
        _, reward, _, _, info = env.step(np.clip(policy(expert), -1, 1).astype(np.float32))
        total += reward
    return total, reward, bool(info["episode_success"])


def scripted_return(env, policy, episodes: int, seed: int) -> tuple[float, float]:
    runs = [rollout(env, policy, seed + episode) for episode in range(episodes)]
    return float(np.mean([r[0] for r in runs])), float(np.mean([r[2] for r in runs]))


def reward_with_tcp_at(env, xy: np.ndarray) -> float:
    """The learned reward with the arm moved (by IK, no physics step) to put the TCP at ``xy``."""
    task = env.unwrapped
    target = np.array([xy[0], xy[1], task.tcp_position()[2]]) + TCP_TO_LINK7
    solve_ik(task.model, task.data, task._link7, target, GRIPPER_DOWN_QUAT, task._arm_qpos, task._arm_dofs, IK_POSTURE)
    mujoco.mj_forward(task.model, task.data)
    boxes, visible = task.node_boxes()
    return float(env.reward_model.predict(boxes[None], visible[None])[0])


def best_tcp_reward(env, xs: np.ndarray, ys: np.ndarray) -> float:
    """The best reward over a grid of TCP positions outside the cube (cube where it is)."""
    task = env.unwrapped
    cube = task.cube_position()[:2].copy()
    clear = 2 * task.cube_half_size - 0.015
    return max(reward_with_tcp_at(env, np.array([x, y])) for x in xs for y in ys
               if np.hypot(x - cube[0], y - cube[1]) > clear)


def place_cube(task, xy: np.ndarray) -> None:
    q = task._cube_qpos
    task.data.qpos[q : q + 2] = xy
    task.data.qpos[q + 3 : q + 7] = [1.0, 0.0, 0.0, 0.0]


def landscape(env, episodes: int, seed: int) -> dict:
    task = env.unwrapped
    xs = np.linspace(task.workspace.low[0], task.workspace.high[0], 12)
    ys = np.linspace(task.workspace.low[1], task.workspace.high[1], 11)
    hover, final, back_off, pushing, best_tcp, swapped = [], [], [], [], [], []
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        hover.append(best_tcp_reward(env, xs, ys))
        start, goal = task.cube_position()[:2].copy(), task.goal_position()[:2].copy()
        line = (goal - start) / np.linalg.norm(goal - start)
        pushing.append([])
        best_tcp.append([])
        for distance in CUBE_TO_GOAL:
            place_cube(task, goal - distance * line)
            pushing[-1].append(reward_with_tcp_at(env, goal - (distance + task.cube_half_size + PUSH_CONTACT) * line))
            best_tcp[-1].append(best_tcp_reward(env, xs, ys))
        final.append(rollout(env, lambda expert: expert.act(), seed + episode)[1])
        tcp, cube = task.tcp_position()[:2].copy(), task.cube_position()[:2].copy()
        away = (tcp - cube) / np.linalg.norm(tcp - cube)
        boxes, visible = task.node_boxes()
        swapped.append([float(env.reward_model.predict(boxes[None, list(order)], visible[None, list(order)])[0])
                        for order in ROLE_SWAPS.values()])
        back_off.append([reward_with_tcp_at(env, tcp + extra * away) for extra in BACK_OFFS])
    return {"hover": float(np.mean(hover)), "final": float(np.mean(final)), "back_off": np.mean(back_off, axis=0),
            "pushing": np.mean(pushing, axis=0), "best_tcp": np.mean(best_tcp, axis=0),
            "swapped": np.mean(swapped, axis=0)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", default=None, help="shipped name or path (default: the shipped Push reward)")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per scripted policy")
    parser.add_argument("--landscape-episodes", type=int, default=8)
    parser.add_argument("--seed", type=int, default=500)
    args = parser.parse_args()
    env = LearnedGraphReward(gym.make("GraphIRL/XArmPush-v0", obs_mode="state"), checkpoint=args.checkpoint)
    task = env.unwrapped

    def towards(point):
        return (point - task.tcp_position()[:2]) / task.action_scale

    policies = {
        "expert": lambda expert: expert.act(),
        "park on the goal": lambda expert: towards(task.goal_position()[:2]),
        "stay": lambda expert: np.zeros(2),
    }
    print(f"Learned reward {env.reward_model!r} on XArmPush-v0, {args.episodes} episodes per policy\n")
    print("| policy | learned return | success |")
    print("|---|---:|---:|")
    for name, policy in policies.items():
        mean_return, success = scripted_return(env, policy, args.episodes, args.seed)
        print(f"| {name} | {mean_return:.1f} | {success:.2f} |")
    probe = landscape(env, args.landscape_episodes, args.seed + 200)
    print(f"\nHover peak (best TCP position, cube unmoved) {probe['hover']:.2f}; expert's final reward "
          f"{probe['final']:.2f}; gap {probe['final'] - probe['hover']:.2f}")
    print("Expert's final state, TCP moved back from the cube by "
          + ", ".join(f"{100 * d:.0f}" for d in BACK_OFFS) + " cm: "
          + ", ".join(f"{r:.2f}" for r in probe["back_off"]))
    print("\n| cube to goal | " + " | ".join(f"{100 * d:.0f} cm" for d in CUBE_TO_GOAL) + " |")
    print("|---|" + "---:|" * len(CUBE_TO_GOAL))
    for key, label in (("pushing", "TCP pushing the cube"), ("best_tcp", "best TCP position on the grid")):
        print(f"| {label} | " + " | ".join(f"{r:.2f}" for r in probe[key]) + " |")
    print("\nExpert's final boxes, two nodes' boxes exchanged: "
          + ", ".join(f"{name} {r:.2f}" for name, r in zip(ROLE_SWAPS, probe["swapped"])))
    env.close()


if __name__ == "__main__":
    main()
