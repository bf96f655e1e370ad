"""Demonstration generation speed: frames per second of simulate + render + detect.

    python bench/bench_demos.py [--videos 8] [--repeats 3]
    python bench/bench_demos.py --paper-push        # also time the full 198-video Push set, 2 workers

Per task, hand demonstrations are generated in-process (one core) and the per-frame
cost is split into simulation, rendering and detection by timing those stages alone
on the same frames (a frame: every view of the task's graph, PegInBox's two). Prints
markdown tables (medians over the repeats).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time
from pathlib import Path

import graphirl_envs  # noqa: F401  (selects the headless GL back end before mujoco loads)

import numpy as np

from graphirl_envs.demos.detector import ColourDetector
from graphirl_envs.demos.generate import PAPER_SIZES, HandDemoSettings, generate_hand_dataset, record_hand_episode


def stage_costs(task: str, settings: HandDemoSettings, episodes: int) -> dict[str, float]:
    """Milliseconds per frame of each stage, measured on recorded episodes."""
    from graphirl_envs.demos.appearance import sample_appearance
    from graphirl_envs.demos.hand_scene import HandScene

    detector = ColourDetector()
    render_ms, detect_ms, sim_ms = [], [], []
    for index in range(episodes):
        episode = record_hand_episode(task, 0, index, settings)
        rng = np.random.default_rng(index)
        scene = HandScene(task, sample_appearance(task, rng), settings.frame_size)
        scene.reset(rng)
        # Every view of the graph is rendered and detected (PegInBox: two).
        other_views = [scene.render(camera) for camera in scene.cameras[1:]]
        start = time.perf_counter()
        for frame in episode.frames:
            detector(frame)
            for view in other_views:
                detector(view)
        detect_ms.append(1000 * (time.perf_counter() - start) / len(episode.frames))
        scene.render()
        start = time.perf_counter()
        for _ in range(len(episode.frames)):
            for camera in scene.cameras:
                scene.render(camera)
        render_ms.append(1000 * (time.perf_counter() - start) / len(episode.frames))
        start = time.perf_counter()
        for _ in range(len(episode.frames)):
            scene.step(np.zeros(scene.action_axes))
        sim_ms.append(1000 * (time.perf_counter() - start) / len(episode.frames))
        scene.close()
    return {"simulate": statistics.median(sim_ms), "render": statistics.median(render_ms),
            "detect": statistics.median(detect_ms)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--videos", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--paper-push", action="store_true", help="time the full 198-video Push set with 2 workers")
    args = parser.parse_args()
    settings = HandDemoSettings()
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
        with tempfile.TemporaryDirectory() as tmp:
            manifest = generate_hand_dataset("push", Path(tmp), PAPER_SIZES["push"], seed=0, settings=settings,
                                             progress=False, workers=2)
        print(f"\nPaper-sized Push set: {manifest['videos']} videos ({manifest['frames']['total']} frames, "
              f"{manifest['attempts']} attempts) in {manifest['seconds'] / 60:.1f} min with 2 workers; "
              f"detector mean IoU {manifest['detector_accuracy']['mean_iou']:.3f}, "
              f"frames with every node {manifest['detector_accuracy']['frames_all_found']:.3f}")


if __name__ == "__main__":
    main()
