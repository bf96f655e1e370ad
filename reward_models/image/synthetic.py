"""Toy videos for tests and benchmarks: a square moving across a plain background."""

from __future__ import annotations

import numpy as np


def moving_square_videos(count: int, frames: int = 30, size: int = 32, seed: int = 0) -> list[np.ndarray]:
    """``count`` uint8 videos ``(frames, size, size, 3)``: a square travels from the left
    edge to the right one at a per-video pace, over a per-video background colour and
    pixel noise; every video shows the same progress at the same normalised time."""
    rng = np.random.default_rng(seed)
    side = max(2, size // 6)
    videos = []
    for _ in range(count):
        background = rng.integers(0, 120, 3)
        colour = rng.integers(160, 256, 3)
        row = int(rng.integers(0, size - side))
        # A monotone, per-video pace: progress t**p with p in [0.7, 1.4].
        pace = rng.uniform(0.7, 1.4)
        video = np.empty((frames, size, size, 3), np.uint8)
        for t in range(frames):
            progress = (t / max(frames - 1, 1)) ** pace
            column = int(round(progress * (size - side)))
            image = np.clip(background + rng.normal(0, 8, (size, size, 3)), 0, 255)
            image[row:row + side, column:column + side] = colour
            video[t] = image.astype(np.uint8)
        videos.append(video)
    return videos
