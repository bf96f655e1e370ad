"""Benchmark the SweepToTop environments: steps per second per embodiment.

For every embodiment (Standard variant) this times ``env.step`` through
``gymnasium.make`` in ``obs_mode="state"`` and in ``obs_mode="multiview"`` (84x84
images), and, in the same run, two bare pymunk loops of the same space along the
very same trajectory:

- ``bare loop``: per environment step, the robot's control-body update (the joint
  set-up any pymunk loop must do to drive this robot: ``Robot.command`` on the
  already validated action) and the ten ``space.step`` calls; the target's baseline;
- ``space.step only``: the ten ``space.step`` calls alone, the command being set
  outside the timed region.

Each figure is the median over several repeats of one episode's worth of seeded
random actions from a seeded reset, the columns interleaved so that load on a shared
machine hits them alike; every loop is timed as a whole, with no clock calls inside
it. Resets are timed on their own. Each bare run is checked to end in exactly the
state the environment's run does. Run it on a quiet machine::

    python bench/bench_sweep.py [--repeats 9] [--steps 100] [--clock wall|cpu]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import time

import gymnasium as gym
import numpy as np
import pymunk

import graphirl_envs
from graphirl_envs.sweep.physics import SUBSTEP_SECONDS, SUBSTEPS

CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}
clock = time.perf_counter  # set from --clock in main()

STATE_TARGET_SPS = 3000
STATE_TARGET_RATIO = 1.5
MULTIVIEW_TARGET_SPS = 800


def _actions(env: gym.Env, steps: int, seed: int) -> list[np.ndarray]:
    env.action_space.seed(seed)
    return [env.action_space.sample() for _ in range(steps)]


def time_env(env: gym.Env, actions: list[np.ndarray], seed: int) -> float:
    """Seconds for ``len(actions)`` steps after a seeded reset (the reset is not timed)."""
    env.reset(seed=seed)
    step = env.step
    start = clock()
    for action in actions:
        step(action)
    return clock() - start


def time_reset(env: gym.Env, seed: int) -> float:
    """Seconds for one seeded reset (it builds a fresh pymunk world)."""
    start = clock()
    env.reset(seed=seed)
    return clock() - start


def _commands(actions: list[np.ndarray]) -> list[list[float]]:
    # What the environment's action check hands the robot: the action as floats.
    return [action.tolist() for action in actions]


def time_bare_loop(env: gym.Env, commands: list[list[float]], seed: int) -> float:
    """Seconds for the bare pymunk loop of the env's own space over the same run:
    per step, the control-body update and the ten ``space.step`` calls."""
    env.reset(seed=seed)
    world = env.unwrapped.world
    command = world.robot.command
    space_step = world.space.step
    start = clock()
    for values in commands:
        command(values)
        for _ in range(SUBSTEPS):
            space_step(SUBSTEP_SECONDS)
    return clock() - start


def time_space_steps(env: gym.Env, commands: list[list[float]], seed: int) -> float:
    """Seconds in the ten ``space.step`` calls per step alone, over the same run (the
    command is set between the timed stretches)."""
    env.reset(seed=seed)
    world = env.unwrapped.world
    command = world.robot.command
    space_step = world.space.step
    total = 0.0
    for values in commands:
        command(values)
        start = clock()
        for _ in range(SUBSTEPS):
            space_step(SUBSTEP_SECONDS)
        total += clock() - start
    return total


def final_state(env: gym.Env) -> list[tuple[float, float, float]]:
    """Every body's pose: what a bare loop must reproduce to be the same run."""
    bodies = env.unwrapped.world.space.bodies
    return [(*body.position, body.angle) for body in bodies]


def check_same_trajectory(envs: dict[str, gym.Env], actions: list[np.ndarray], commands: list[list[float]]) -> None:
    """Fail loudly if a bare loop does not follow the environment's trajectory."""
    time_env(envs["state"], actions, seed=0)
    reference = final_state(envs["state"])
    for loop in (time_bare_loop, time_space_steps):
        loop(envs["state"], commands, seed=0)
        if final_state(envs["state"]) != reference:
            raise RuntimeError(f"{loop.__name__} left the environment's trajectory")


def machine() -> str:
    """CPU model and core count, for the table's caption."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            model = next(line.split(":", 1)[1].strip() for line in cpuinfo if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{model}, {os.cpu_count()} cores"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=9, help="runs per figure; the median is reported")
    parser.add_argument("--steps", type=int, default=100, help="steps per run")
    parser.add_argument(
        "--clock",
        choices=sorted(CLOCKS),
        default="wall",
        help="wall: elapsed time; cpu: this process's CPU time, steadier on a busy machine",
    )
    args = parser.parse_args()
    global clock
    clock = CLOCKS[args.clock]

    rows = []
    for embodiment in graphirl_envs.SWEEP_EMBODIMENTS:
        env_id = graphirl_envs.SWEEP_ID.format(embodiment=embodiment, variant="Standard")
        envs = {
            "state": gym.make(env_id, obs_mode="state", max_episode_steps=args.steps),
            "multiview": gym.make(env_id, obs_mode="multiview", image_size=84, max_episode_steps=args.steps),
        }
        actions = _actions(envs["state"], args.steps, seed=0)
        commands = _commands(actions)
        check_same_trajectory(envs, actions, commands)
        for name in ("state", "multiview"):
            time_env(envs[name], actions, seed=0)  # warm up (first-step checks, caches)
        times = {"space_step": [], "bare": [], "state": [], "multiview": []}
        resets = []
        for repeat in range(args.repeats):
            # Interleave so that load on a shared machine hits every column alike.
            times["space_step"].append(time_space_steps(envs["state"], commands, seed=repeat))
            times["bare"].append(time_bare_loop(envs["state"], commands, seed=repeat))
            times["state"].append(time_env(envs["state"], actions, seed=repeat))
            times["multiview"].append(time_env(envs["multiview"], actions, seed=repeat))
            resets.append(time_reset(envs["state"], seed=repeat))
        sps = {name: args.steps / statistics.median(t) for name, t in times.items()}
        rows.append((embodiment, sps, statistics.median(resets)))
        for env in envs.values():
            env.close()

    print(f"SweepToTop steps/s ({args.clock} clock), median of {args.repeats} x {args.steps} steps; {datetime.date.today()}, "
          f"{machine()}, Python {platform.python_version()}, pymunk {pymunk.version}")
    print()
    print(
        "| embodiment | space.step only | bare loop | state | bare / state | space.step only / state "
        "| multiview 84x84 | reset (ms) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for embodiment, sps, reset in rows:
        print(
            f"| {embodiment} | {sps['space_step']:,.0f} | {sps['bare']:,.0f} | {sps['state']:,.0f} "
            f"| {sps['bare'] / sps['state']:.2f}x | {sps['space_step'] / sps['state']:.2f}x "
            f"| {sps['multiview']:,.0f} | {1e3 * reset:.2f} |"
        )
    print()
    print(f"targets: state >= {STATE_TARGET_SPS:,} steps/s and within {STATE_TARGET_RATIO}x of the bare loop; "
          f"multiview >= {MULTIVIEW_TARGET_SPS:,} steps/s")
    for embodiment, sps, _ in rows:
        misses = []
        if sps["state"] < STATE_TARGET_SPS:
            misses.append("state steps/s")
        if sps["bare"] / sps["state"] > STATE_TARGET_RATIO:
            misses.append("state vs bare loop")
        if sps["multiview"] < MULTIVIEW_TARGET_SPS:
            misses.append("multiview steps/s")
        print(f"  {embodiment}: {'all met' if not misses else 'missed: ' + ', '.join(misses)}")


if __name__ == "__main__":
    main()
