"""The authors' published layout: ``<split>/bboxes/<class>/<video>/000000.txt``, one
``label x1 y1 x2 y2`` line per detected object and frame, in normalised coordinates."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from reward_models.box_video import BOX_TOLERANCE, MAX_FRAME_GAP_RATIO, MAX_VIDEO_FRAMES, BoxVideo, DataError, Source


def load_bbox_txt_video(
    directory: str | os.PathLike,
    *,
    embodiment: str,
    task: str = "unknown",
    domain: str = "unknown",
    detector: str = "unknown",
    fps: float | None = None,
    node_names: Sequence[str] | None = None,
    name: str | None = None,
    max_frames: int = MAX_VIDEO_FRAMES,
) -> BoxVideo:
    """Read one video of the authors' layout: ``<directory>/000000.txt``, ``000001.txt``, ...

    Each file holds one ``label x1 y1 x2 y2`` line per detected object. A label
    missing from a frame is an invisible node in that frame, and a missing frame
    number between the first and the last file a frame with every node invisible
    (the video starts at its first file). Without ``node_names`` the nodes are the
    labels in order of first appearance.
    """
    directory = Path(directory)
    frame_files = sorted(f for f in directory.glob("*.txt") if f.is_file())
    if not frame_files:
        raise DataError(f"{directory}: empty video (no frame .txt files)")
    indexed = []
    for file in frame_files:
        if not (file.stem.isascii() and file.stem.isdigit()):
            raise DataError(f"{file}: frame file names must be frame numbers like 000000.txt")
        indexed.append((int(file.stem), file))
    indexed.sort()
    span = indexed[-1][0] - indexed[0][0] + 1
    if span > MAX_FRAME_GAP_RATIO * len(indexed):
        # Most likely a mistyped frame number; it would also allocate the whole span.
        raise DataError(f"{directory}: frame numbers {indexed[0][0]} to {indexed[-1][0]} but only {len(indexed)} "
                        f"frame files (more than {MAX_FRAME_GAP_RATIO}x as many frames missing as present)")
    if span > max_frames:
        raise DataError(f"{directory}: frame numbers {indexed[0][0]} to {indexed[-1][0]}: {span} frames, more than the "
                        f"{max_frames} a video may have (MAX_VIDEO_FRAMES)")
    by_index: dict[int, dict[str, list[float]]] = {}
    order: list[str] = []
    for index, file in indexed:
        if index in by_index:
            raise DataError(f"{file}: a second file for frame {index}")
        detections: dict[str, list[float]] = by_index.setdefault(index, {})
        try:
            text = file.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise DataError(f"{file}: cannot read this frame file ({type(exc).__name__}: {exc})") from None
        for line_no, line in enumerate(text.splitlines(), start=1):
            if not line.strip():
                continue
            parts = line.split()
            if len(parts) != 5:
                raise DataError(f"{file}:{line_no}: expected 'label x1 y1 x2 y2', got {line.strip()!r}")
            label = parts[0]
            try:
                coords = [float(v) for v in parts[1:]]
            except ValueError:
                raise DataError(f"{file}:{line_no}: coordinates are not numbers: {line.strip()!r}") from None
            # Checked here, not only in the assembled video, so the error names the file.
            if not all(-BOX_TOLERANCE <= v <= 1.0 + BOX_TOLERANCE for v in coords):
                raise DataError(f"{file}:{line_no}: coordinates must be normalised to [0, 1], got {line.strip()!r}")
            x1, y1, x2, y2 = np.clip(np.float32(coords), 0.0, 1.0)  # as BoxVideo.validated compares them
            if x2 < x1 or y2 < y1:
                raise DataError(f"{file}:{line_no}: box has x2 < x1 or y2 < y1: {line.strip()!r}")
            if label in detections:
                raise DataError(f"{file}:{line_no}: label {label!r} appears twice in one frame")
            detections[label] = coords
            if label not in order:
                order.append(label)
    # A frame number with no file is a frame in which nothing was detected: keep it, so
    # that time (which TCC aligns) is not squeezed.
    frames = [by_index.get(index, {}) for index in range(indexed[0][0], indexed[-1][0] + 1)]
    where = str(directory)
    names = tuple(node_names) if node_names is not None else tuple(order)
    unknown = sorted(set(order) - set(names))
    if unknown:
        raise DataError(f"{where}: unknown node names {unknown} (expected {list(names)})")
    boxes = np.zeros((len(frames), len(names), 4), dtype=np.float32)
    mask = np.zeros((len(frames), len(names)), dtype=bool)
    for t, detections in enumerate(frames):
        for n, label in enumerate(names):
            if label in detections:
                boxes[t, n] = detections[label]
                mask[t, n] = True
    video = BoxVideo(
        boxes=boxes,
        mask=mask,
        node_names=names,
        fps=fps,
        source=Source(task, embodiment, domain, detector),
        name=name if name is not None else directory.name,
    )
    return video.validated(where=where)


def load_bbox_txt_split(
    split_dir: str | os.PathLike,
    *,
    task: str = "unknown",
    domain: str = "unknown",
    detector: str = "unknown",
    fps: float | None = None,
    node_names: Sequence[str] | None = None,
    max_video_frames: int = MAX_VIDEO_FRAMES,
) -> list[BoxVideo]:
    """Read every video of one split of the authors' layout, ``<split_dir>/bboxes/<class>/<video>/``."""
    split_dir = Path(split_dir)
    root = split_dir / "bboxes"
    if not root.is_dir():
        raise DataError(f"{split_dir}: no 'bboxes' folder (expected <split>/bboxes/<class>/<video>/000000.txt)")
    videos = []
    for class_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        for video_dir in sorted(p for p in class_dir.iterdir() if p.is_dir()):
            videos.append(
                load_bbox_txt_video(
                    video_dir,
                    embodiment=class_dir.name,
                    task=task,
                    domain=domain,
                    detector=detector,
                    fps=fps,
                    node_names=node_names,
                    name=f"{class_dir.name}/{video_dir.name}",
                    max_frames=max_video_frames,
                )
            )
    if node_names is None:
        # Every label any video has: a video that never detected one has it invisible.
        every = tuple(dict.fromkeys(n for v in videos for n in v.node_names))
        videos = [_with_nodes(v, every) for v in videos]
    return videos


def _with_nodes(video: BoxVideo, names: tuple[str, ...]) -> BoxVideo:
    """``video`` with the nodes ``names``, in that order; nodes it lacks are never visible."""
    if video.node_names == names:
        return video
    boxes = np.zeros((video.num_frames, len(names), 4), dtype=np.float32)
    mask = np.zeros((video.num_frames, len(names)), dtype=bool)
    for new, name in enumerate(names):
        if name in video.node_names:
            old = video.node_names.index(name)
            boxes[:, new], mask[:, new] = video.boxes[:, old], video.mask[:, old]
    return dataclasses.replace(video, boxes=boxes, mask=mask, node_names=names)
