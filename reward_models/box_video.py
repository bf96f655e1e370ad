"""A demonstration video in memory (:class:`BoxVideo`), its validation and the data
limits; the format as a whole is described in :mod:`reward_models.data`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

FORMAT_NAME = "graphirl-boxes"
FORMAT_VERSION = 1

# Box coordinates are rounded floats from detectors or projections: accept this much
# beyond [0, 1] as rounding and clip it, reject anything further out.
BOX_TOLERANCE = 1e-6
# The authors' txt layout: a video may skip frame numbers (nothing detected there), but
# not this many times more than it has files.
MAX_FRAME_GAP_RATIO = 10
# Size limits, checked from the .npy headers inside an .npz before any array is read (a
# 1 MB file of compressed zeros can claim 20 million frames). A video of 100,000 frames
# is over an hour at 25 fps; 2,000,000 frames are thousands of demonstrations.
# load_video / load_dataset (and graphirl-train-reward's options) take higher limits.
MAX_VIDEO_FRAMES = 100_000
MAX_DATASET_FRAMES = 2_000_000
MAX_NODES = 256  # nodes per frame
MAX_METADATA_CHARS = 1_000_000
# TCC aligns frames of two videos: a single frame aligns with anything.
MIN_VIDEO_FRAMES = 2


class DataError(ValueError):
    """A demonstration file or data set is malformed; the message names file and problem."""


@dataclass(frozen=True)
class Source:
    """Where a video came from."""

    task: str
    embodiment: str
    domain: str
    detector: str


@dataclass
class BoxVideo:
    """One demonstration (or evaluation episode) as a sequence of node boxes."""

    boxes: np.ndarray
    mask: np.ndarray
    node_names: tuple[str, ...]
    fps: float | None
    source: Source
    success: bool = True
    extra: dict = field(default_factory=dict)
    name: str = ""

    @property
    def num_frames(self) -> int:
        return int(self.boxes.shape[0])

    @property
    def num_nodes(self) -> int:
        return len(self.node_names)

    def validated(self, where: str | None = None) -> "BoxVideo":
        """Return a checked copy with canonical dtypes; raise :class:`DataError` if bad."""
        where = where or self.name or "video"
        names = _check_node_names(self.node_names, where)
        boxes = np.asarray(self.boxes)
        mask = np.asarray(self.mask)
        if boxes.ndim != 3 or boxes.shape[2] != 4:
            raise DataError(f"{where}: boxes must have shape (T, N, 4), got {boxes.shape}")
        if boxes.shape[0] == 0:
            raise DataError(f"{where}: empty video (0 frames)")
        if boxes.shape[1] != len(names):
            raise DataError(
                f"{where}: boxes have {boxes.shape[1]} nodes but node_names has {len(names)} ({list(names)})"
            )
        if mask.shape != boxes.shape[:2]:
            raise DataError(f"{where}: mask must have shape {boxes.shape[:2]} (T, N), got {mask.shape}")
        if mask.dtype != np.bool_:
            if not np.issubdtype(mask.dtype, np.integer) or not np.isin(mask, (0, 1)).all():
                raise DataError(f"{where}: mask must be boolean (or 0/1), got dtype {mask.dtype}")
            mask = mask.astype(bool)
        if not np.issubdtype(boxes.dtype, np.floating) and not np.issubdtype(boxes.dtype, np.integer):
            raise DataError(f"{where}: boxes must be numeric, got dtype {boxes.dtype}")
        if not mask.any():
            raise DataError(f"{where}: no node is visible in any of its {boxes.shape[0]} frames")
        boxes = boxes.astype(np.float32)
        bad = ~np.isfinite(boxes)
        if bad.any():
            t, n, _ = np.argwhere(bad)[0]
            raise DataError(f"{where}: boxes contain NaN or infinity (first at frame {t}, node {names[n]!r})")
        outside = (boxes < -BOX_TOLERANCE) | (boxes > 1.0 + BOX_TOLERANCE)
        if outside.any():
            t, n, k = np.argwhere(outside)[0]
            raise DataError(
                f"{where}: boxes must be normalised to [0, 1]; frame {t}, node {names[n]!r} has "
                f"{'x1 y1 x2 y2'.split()[k]} = {boxes[t, n, k]:.6g}"
            )
        boxes = np.clip(boxes, 0.0, 1.0)
        inverted = mask & ((boxes[..., 2] < boxes[..., 0]) | (boxes[..., 3] < boxes[..., 1]))
        if inverted.any():
            t, n = np.argwhere(inverted)[0]
            raise DataError(
                f"{where}: box of visible node {names[n]!r} at frame {t} has x2 < x1 or y2 < y1: "
                f"{boxes[t, n].tolist()}"
            )
        fps = self.fps
        if fps is not None:
            if not positive_finite(fps):
                raise DataError(f"{where}: fps must be a positive number or None, got {repr(fps)[:40]}")
            fps = float(fps)
        if not isinstance(self.source, Source):
            raise DataError(f"{where}: source must be a Source, got {type(self.source).__name__}")
        for key in ("task", "embodiment", "domain", "detector"):
            if not isinstance(getattr(self.source, key), str):
                raise DataError(f"{where}: source {key} must be a string, got {getattr(self.source, key)!r}")
        if not isinstance(self.success, (bool, np.bool_)):
            raise DataError(f"{where}: success must be true or false, got {self.success!r}")
        if not isinstance(self.extra, dict):
            raise DataError(f"{where}: extra must be a dict, got {type(self.extra).__name__}")
        return BoxVideo(
            boxes=np.ascontiguousarray(boxes),
            mask=np.ascontiguousarray(mask),
            node_names=names,
            fps=fps,
            source=self.source,
            success=bool(self.success),
            extra=dict(self.extra),
            name=self.name,
        )

    def select_nodes(self, node_names: Sequence[str], where: str | None = None) -> "BoxVideo":
        """The same video with its nodes reordered to ``node_names`` (same set required)."""
        where = where or self.name or "video"
        wanted = tuple(node_names)
        if wanted == self.node_names:
            return self
        unknown = sorted(set(self.node_names) - set(wanted))
        missing = sorted(set(wanted) - set(self.node_names))
        if unknown or missing or len(wanted) != len(self.node_names):
            raise DataError(
                f"{where}: node names {list(self.node_names)} do not match the expected {list(wanted)}"
                + (f"; unknown node names {unknown}" if unknown else "")
                + (f"; missing {missing}" if missing else "")
            )
        order = [self.node_names.index(name) for name in wanted]
        return BoxVideo(
            boxes=self.boxes[:, order],
            mask=self.mask[:, order],
            node_names=wanted,
            fps=self.fps,
            source=self.source,
            success=self.success,
            extra=self.extra,
            name=self.name,
        )


def _check_node_names(node_names, where: str) -> tuple[str, ...]:
    if isinstance(node_names, str) or not isinstance(node_names, Iterable):
        raise DataError(f"{where}: node_names must be a list of strings, got {node_names!r}")
    names = tuple(node_names)
    if not names:
        raise DataError(f"{where}: node_names is empty")
    for name in names:
        if not isinstance(name, str) or not name.strip():
            raise DataError(f"{where}: node names must be non-empty strings, got {name!r}")
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise DataError(f"{where}: duplicate node names {duplicates}")
    return names


def positive_finite(value) -> bool:
    """Whether ``value`` is a positive, finite int or float (not a bool; an int too
    large for a float is not finite)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value) and value > 0
    except OverflowError:
        return False
