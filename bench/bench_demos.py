"""Demonstration generation speed: frames per second of simulate + render + detect.

    python bench/bench_demos.py [--videos 8] [--repeats 3]
    python bench/bench_demos.py --paper-push        # also time the full 198-video Push set, 2 workers

Per task, hand demonstrations are generated in-process, pinned to one core, and the
per-frame cost is split into simulation, rendering and detection by timing those
stages alone along replays of recorded episodes (a frame: every view of the task's
graph, PegInBox's two). Wall-clock time. Prints markdown tables (medians over the
repeats).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import graphirl_envs  # noqa: F401  (selects the headless GL back end before mujoco loads)

import numpy as np

from graphirl_envs.demos.detector import ColourDetector
from graphirl_envs.demos.generate import (PAPER_SIZES, HandDemoSettings, episode_rng, generate_hand_dataset,
                                          record_hand_episode)


def stage_costs(task: str, settings: HandDemoSettings, episodes: int) -> dict[str, float]:
    """Milliseconds per frame of each stage, each timed alone along recorded episodes.

    An episode is recorded, then replayed from its seed with the hand's recorded
    actions: the renders and steps are timed in the states the pipeline met (the
    replay is checked frame by frame against the recording), and the detector is
    timed on the recorded frames and the replayed other views.
    """
    from graphirl_envs.demos.appearance import sample_appearance
    from graphirl_envs.demos.hand_scene import HandScene

    detector = ColourDetector()
    render_ms, detect_ms, sim_ms = [], [], []
    for index in range(episodes):
        episode = record_hand_episode(task, 0, index, settings)
        rng = episode_rng(0, index)
        scene = HandScene(task, sample_appearance(task, rng), settings.frame_size)
        scene.reset(rng)
        scene.render()  # the first render creates the GL context: keep it out of the timing
        render_s = sim_s = 0.0
        other_views = []
        for t, recorded in enumerate(episode.frames):
            start = time.perf_counter()
            views = [scene.render(camera) for camera in scene.cameras]
            render_s += time.perf_counter() - start
            if not np.array_equal(views[0], recorded):
                raise RuntimeError(f"{task} episode {index}: the replay left the recording at frame {t}")
            other_views.extend(views[1:])
            if t < len(episode.actions):
                start = time.perf_counter()
                scene.step(episode.actions[t])
                sim_s += time.perf_counter() - start
        scene.close()
        start = time.perf_counter()
        for frame in [*episode.frames, *other_views]:
            detector(frame)
        detect_s = time.perf_counter() - start
        frames = len(episode.frames)
        for stage, seconds in ((render_ms, render_s), (sim_ms, sim_s), (detect_ms, detect_s)):
            stage.append(1000 * seconds / frames)
    return {"simulate": statistics.median(sim_ms), "render": statistics.median(render_ms),
            "detect": statistics.median(detect_ms)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--videos", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--paper-push", action="store_true", help="time the full 198-video Push set with 2 workers")
    args = parser.parse_args()
    settings = HandDemoSettings()
    all_cores = os.sched_getaffinity(0) if hasattr(os, "sched_setaffinity") else None
    if all_cores:
        os.sched_setaffinity(0, {min(all_cores)})  # the per-task tables: one core
    print(f"Hand demonstrations, {settings.frame_size}x{settings.frame_size} frames, {platform.machine()}, one core, "
          f"{args.videos} videos x {args.repeats} repeats (medians)\n")
    print("| task | frames/s (whole pipeline) | s per video | simulate ms/frame | render ms/frame | detect ms/frame |")
    print("|---|---:|---:|---:|---:|---:|")
    for task in PAPER_SIZES:
        rates, per_video = [], []
        for repeat in range(args.repeats):
            with tempfile.TemporaryDirectory() as tmp:
                manifest = generate_hand_dataset(task, Path(tmp), args.videos, seed=repeat, settings=settings,
                                                 progress=False)
            rates.append(manifest["frames"]["total"] / manifest["seconds"])
            per_video.append(manifest["seconds"] / manifest["videos"])
        costs = stage_costs(task, settings, episodes=3)
        print(f"| {task} | {statistics.median(rates):.0f} | {statistics.median(per_video):.2f} | "
              f"{costs['simulate']:.2f} | {costs['render']:.2f} | {costs['detect']:.2f} |")
    if args.paper_push:
        if all_cores:
            os.sched_setaffinity(0, all_cores)  # the workers inherit it
        with tempfile.TemporaryDirectory() as tmp:
            manifest = generate_hand_dataset("push", Path(tmp), PAPER_SIZES["push"], seed=0, settings=settings,
                                             progress=False, workers=2)
        print(f"\nPaper-sized Push set: {manifest['videos']} videos ({manifest['frames']['total']} frames, "
              f"{manifest['attempts']} attempts) in {manifest['seconds'] / 60:.1f} min with 2 workers; "
              f"detector mean IoU {manifest['detector_accuracy']['mean_iou']:.3f}, "
              f"frames with every node {manifest['detector_accuracy']['frames_all_found']:.3f}")


if __name__ == "__main__":
    main()
