"""Steps per second of the xArm7 envs against the raw cost of the same work.

For each task and obs mode the env runs a fixed random action sequence; the same run
then replays the TCP commands the env produced on a bare MuJoCo model (move the mocap
target there in the env's stages, 20 substeps) and renders the two camera views with a bare renderer. The env's
overhead is its time over that raw cost. Also measures what MuJoCo's default render
quality (4096 shadow map, 4x multisampling) would cost per frame.

    python bench/bench_xarm.py [--steps 500] [--repeats 5]

Pinned to one core; CPU time by default (--clock wall for wall-clock). Prints a markdown
table (medians over the repeats).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

# CPU time of this process: other jobs on a shared machine do not inflate it
# (--clock wall for wall-clock time).
CLOCK = time.process_time

import graphirl_envs  # first: it selects the headless GL back end before mujoco loads

import gymnasium as gym
import mujoco
import numpy as np

TASKS = [f"GraphIRL/{name}" for name in graphirl_envs.XARM_TASKS]


def run_env(env_id: str, obs_mode: str, actions: np.ndarray, episode_len: int):
    """Time the env on ``actions``; return seconds and the TCP commands per step."""
    env = gym.make(env_id, obs_mode=obs_mode)
    task = env.unwrapped
    starts, targets = [], []
    env.reset(seed=0)
    env.step(actions[0])  # first renders create the GL context: keep them out of the timing
    elapsed = 0.0
    for first in range(0, len(actions), episode_len):
        # Only the steps are timed: the raw loop has no reset, so timing the env's (and
        # the start-state copy) would count them as step overhead.
        env.reset(seed=first)
        starts.append(mujoco.MjData(task.model))
        mujoco.mj_copyData(starts[-1], task.model, task.data)
        episode_targets = []
        start = CLOCK()
        for action in actions[first:first + episode_len]:
            env.step(action)
            episode_targets.append(task.data.mocap_pos[task._ee_mocap].copy())
        elapsed += CLOCK() - start
        targets.extend(episode_targets)
    env.close()
    return elapsed, starts, np.array(targets), task


def run_raw_physics(task, starts, targets, episode_len: int) -> float:
    model = task.model
    data = mujoco.MjData(model)
    ee, ramp = task._ee_mocap, task.command_ramp
    stride = task.substeps // ramp
    elapsed = 0.0
    for episode, first in enumerate(range(0, len(targets), episode_len)):
        mujoco.mj_copyData(data, model, starts[episode])
        start = CLOCK()
        for target in targets[first:first + episode_len]:
            previous = data.mocap_pos[ee].copy()
            for k in range(1, ramp + 1):  # the command moves there in even stages, as the env's does
                data.mocap_pos[ee] = previous + (target - previous) * (k / ramp)
                mujoco.mj_step(model, data, nstep=stride)
        elapsed += CLOCK() - start
    return elapsed


def run_raw_renders(task, steps: int, size: int = 84) -> float:
    renderer = mujoco.Renderer(task.model, size, size)
    cameras = [task.model.camera(name).id for name in ("third_person", "first_person")]
    renderer.update_scene(task.data, camera=cameras[0])
    renderer.render()
    start = CLOCK()
    for _ in range(steps):
        for cam in cameras:
            renderer.update_scene(task.data, camera=cam)
            renderer.render()
    elapsed = CLOCK() - start
    renderer.close()
    return elapsed


def frame_cost_ms(task, shadowsize: int, offsamples: int, frames: int = 100, size: int = 84) -> float:
    model = task.model
    saved = (model.vis.quality.shadowsize, model.vis.quality.offsamples)
    model.vis.quality.shadowsize, model.vis.quality.offsamples = shadowsize, offsamples
    light_shadows = model.light_castshadow.copy()
    model.light_castshadow[:] = shadowsize > 0
    renderer = mujoco.Renderer(model, size, size)
    renderer.update_scene(task.data, camera="third_person")
    renderer.render()
    start = CLOCK()
    for _ in range(frames):
        renderer.update_scene(task.data, camera="third_person")
        renderer.render()
    elapsed = CLOCK() - start
    renderer.close()
    model.vis.quality.shadowsize, model.vis.quality.offsamples = saved
    model.light_castshadow[:] = light_shadows
    return 1000.0 * elapsed / frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--clock", choices=("cpu", "wall"), default="cpu")
    args = parser.parse_args()
    global CLOCK
    CLOCK = time.process_time if args.clock == "cpu" else time.perf_counter
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    episode_len = 50

    print(f"xArm7 envs, {platform.processor() or platform.machine()}, one core, {args.clock} clock, "
          f"MuJoCo {mujoco.__version__}, {args.steps} steps x {args.repeats} repeats (medians)\n")
    print("| task | obs mode | env steps/s | raw steps/s | env overhead |")
    print("|---|---|---:|---:|---:|")
    quality = {}
    for env_id in TASKS:
        rng = np.random.default_rng(0)
        env = gym.make(env_id)
        actions = rng.uniform(-1, 1, (args.steps, *env.action_space.shape)).astype(np.float32)
        env.close()
        for obs_mode in ("state", "multiview"):
            env_times, raw_times = [], []
            for _ in range(args.repeats):
                elapsed, starts, targets, task = run_env(env_id, obs_mode, actions, episode_len)
                raw = run_raw_physics(task, starts, targets, episode_len)
                if obs_mode == "multiview":
                    raw += run_raw_renders(task, len(targets))
                env_times.append(elapsed)
                raw_times.append(raw)
            env_rate = args.steps / statistics.median(env_times)
            raw_rate = args.steps / statistics.median(raw_times)
            overhead = statistics.median(e / r - 1.0 for e, r in zip(env_times, raw_times))
            name = env_id.split("/")[1]
            print(f"| {name} | {obs_mode} | {env_rate:,.0f} | {raw_rate:,.0f} | {100 * overhead:+.0f}% |")
        quality[env_id] = task
    task = quality[TASKS[1]]
    print("\nRender cost of one 84x84 third-person frame (Push scene):\n")
    print("| quality | ms/frame |")
    print("|---|---:|")
    for label, shadow, samples in (("shipped: no shadows, no multisampling", 0, 0),
                                   ("no shadows, 4x multisampling", 0, 4),
                                   ("MuJoCo default: 4096 shadow map, 4x multisampling", 4096, 4)):
        print(f"| {label} | {statistics.median(frame_cost_ms(task, shadow, samples) for _ in range(3)):.1f} |")


if __name__ == "__main__":
    main()
