"""Demonstration box sequences: the on-disk format, validation and loading.

Only numpy is needed here, so the demonstration generator and data-ingestion
scripts can write this format without installing torch.

In memory
---------
A video is a :class:`BoxVideo`:

- ``boxes`` float32 ``(T, N, 4)``: per frame and node ``(x1, y1, x2, y2)`` in image
  coordinates normalised by the image width and height, ``(0, 0)`` top-left,
  ``(1, 1)`` bottom-right, ``x1 <= x2`` and ``y1 <= y2``.
- ``mask`` bool ``(T, N)``: ``True`` where the node was detected / visible. Boxes of
  invisible nodes are ignored (they must still be finite and in ``[0, 1]``; writers
  should store zeros).
- ``node_names``: the N node names in the order of the box axis (for example
  ``("gripper", "object", "goal")``). Unique, non-empty strings.
- ``fps``: frames per second, or ``None`` when unknown.
- ``source``: a :class:`Source` naming the task, embodiment, domain and detector.
- ``success``: whether the episode completed the task (demonstrations: ``True``;
  rollouts written for evaluation may be ``False``).
- ``extra``: any further JSON-serialisable metadata (seed, camera, ...).
- ``name``: the video's id; the loaders set it from the file path.

On disk (format ``graphirl-boxes``, version 1)
-----------------------------------------------
One ``.npz`` file per video, readable with ``np.load(path, allow_pickle=False)``:

- ``boxes``: float32 ``(T, N, 4)``;
- ``mask``: bool ``(T, N)``;
- ``metadata``: a 0-d unicode array holding a JSON object::

      {"format": "graphirl-boxes", "version": 1,
       "node_names": ["gripper", "object", "goal"], "fps": 25.0,
       "task": "push", "embodiment": "xarm", "domain": "sim-standard",
       "detector": "sim-projection", "success": true, "extra": {}}

A data set is a directory of such files (searched recursively); a video's id is its
path relative to that directory, without the ``.npz`` suffix.

The authors' published layout (``<split>/bboxes/<class>/<video>/000000.txt``, one
``label x1 y1 x2 y2`` line per detected object and frame, normalised coordinates) is
read by :func:`load_bbox_txt_split`; the class folder becomes the embodiment and the
labels become node names. :func:`load_dataset` recognises either layout.

This module loads data sets (either layout) and describes them; the rest lives in
:mod:`~reward_models.box_video` (the video in memory, validation, limits),
:mod:`~reward_models.npz_format` (one ``.npz`` file) and :mod:`~reward_models.bbox_txt`
(the authors' layout), whose public names are importable from here too.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from reward_models.bbox_txt import load_bbox_txt_split, load_bbox_txt_video
from reward_models.box_video import (BOX_TOLERANCE, FORMAT_NAME, FORMAT_VERSION, MAX_DATASET_FRAMES,
                                     MAX_FRAME_GAP_RATIO, MAX_METADATA_CHARS, MAX_NODES, MAX_VIDEO_FRAMES,
                                     MIN_VIDEO_FRAMES, BoxVideo, DataError, Source, positive_finite)
from reward_models.npz_format import load_video, save_video, video_frames

# Re-exported: the names users import from here.
__all__ = ["BOX_TOLERANCE", "FORMAT_NAME", "FORMAT_VERSION", "MAX_DATASET_FRAMES", "MAX_FRAME_GAP_RATIO",
           "MAX_METADATA_CHARS", "MAX_NODES", "MAX_VIDEO_FRAMES", "MIN_VIDEO_FRAMES", "BoxVideo", "DataError", "Source",
           "dataset_fingerprint", "describe_sources", "load_bbox_txt_split", "load_bbox_txt_video", "load_dataset",
           "load_video", "positive_finite", "save_video", "video_digest", "video_frames"]


def load_dataset(
    path: str | os.PathLike,
    *,
    node_names: Sequence[str] | None = None,
    embodiments: Sequence[str] | None = None,
    exclude_embodiments: Sequence[str] | None = None,
    require_filter_matches: bool = True,
    max_video_frames: int = MAX_VIDEO_FRAMES,
    max_dataset_frames: int = MAX_DATASET_FRAMES,
    **txt_options,
) -> list[BoxVideo]:
    """Load every video under ``path``, all with the same nodes in the same order.

    ``path`` is a directory of ``.npz`` videos (searched recursively) or one split of
    the authors' layout (a directory holding ``bboxes/``); ``txt_options`` (task,
    domain, detector, fps) describe the latter. Nodes are put in the order of
    ``node_names``, or of the first video; a video with other node names raises
    :class:`DataError`. ``embodiments`` / ``exclude_embodiments`` filter by
    ``source.embodiment``, ignoring case (the cross-embodiment protocol trains on some
    and tests on others); a name that matches no video raises :class:`DataError` unless
    ``require_filter_matches`` is false (a held-out set of other embodiments).
    A video of more than ``max_video_frames`` frames, or a data set of more than
    ``max_dataset_frames`` in all, raises :class:`DataError`; for ``.npz`` files both
    are checked from the headers before any array is read.
    """
    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: no such data directory")
    if path.is_file():
        _check_total(path, [(path, video_frames(path, max_video_frames))], max_dataset_frames)
        videos = [load_video(path, max_frames=max_video_frames)]
    elif (path / "bboxes").is_dir():
        videos = load_bbox_txt_split(path, node_names=node_names, max_video_frames=max_video_frames, **txt_options)
        _check_total(path, [(v.name, v.num_frames) for v in videos], max_dataset_frames)
    else:
        if txt_options:
            raise DataError(f"{path}: options {sorted(txt_options)} only apply to the bboxes/ txt layout")
        files = _npz_files(path)
        _check_total(path, [(f, video_frames(f, max_video_frames)) for f in files], max_dataset_frames)
        videos = [load_video(f, name=f.relative_to(path).with_suffix("").as_posix(), max_frames=max_video_frames)
                  for f in files]
    if videos and require_filter_matches:
        # A misspelt exclusion would silently train on the held-out embodiment. Case
        # is ignored: the sweep sets store "longstick" under folders named LongStick.
        present = sorted({v.source.embodiment for v in videos})
        known = {e.lower() for e in present}
        for option, names in (("embodiments", embodiments), ("exclude_embodiments", exclude_embodiments)):
            unknown = [n for n in names or () if n.lower() not in known]
            if unknown:
                raise DataError(f"{path}: {option} {unknown} match no video; its embodiments are {present}")
    if embodiments:
        wanted = {n.lower() for n in embodiments}
        videos = [v for v in videos if v.source.embodiment.lower() in wanted]
    if exclude_embodiments:
        unwanted = {n.lower() for n in exclude_embodiments}
        videos = [v for v in videos if v.source.embodiment.lower() not in unwanted]
    if not videos:
        raise DataError(
            f"{path}: empty data set (no .npz videos or bboxes/<class>/<video>/ folders"
            + (" after the embodiment filter" if embodiments or exclude_embodiments else "")
            + ")"
        )
    reference = tuple(node_names) if node_names is not None else videos[0].node_names
    first = "the requested node_names" if node_names is not None else f"the first video {videos[0].name!r}"
    aligned = []
    for video in videos:
        try:
            aligned.append(video.select_nodes(reference, where=f"{path}: video {video.name!r}"))
        except DataError as exc:
            raise DataError(f"mismatched data set: {exc} (nodes are taken from {first})") from None
    return aligned


def _check_total(path: Path, frames: Sequence[tuple], limit: int) -> None:
    """Refuse a data set of more than ``limit`` frames in all, naming its longest videos."""
    total = sum(count for _, count in frames)
    if total > limit:
        longest = sorted(frames, key=lambda item: -item[1])[:3]
        raise DataError(f"{path}: {len(frames)} videos of {total} frames in all, more than the {limit} a data set may "
                        f"have (MAX_DATASET_FRAMES; load_dataset takes max_dataset_frames=, graphirl-train-reward "
                        f"--max-dataset-frames); longest: " + ", ".join(f"{name} ({count})" for name, count in longest))


def _npz_files(root: Path) -> list[Path]:
    """The ``.npz`` files under ``root``, sorted, through symlinked folders too (each
    real folder once). Dot-files and dot-folders are skipped: a write killed mid-way
    leaves its ".<name>.*.npz" temporary."""
    files, seen = [], set()
    for folder, subfolders, names in os.walk(root, followlinks=True):
        real = os.path.realpath(folder)
        if real in seen:  # a link back up the tree, or two links to one folder
            subfolders[:] = []
            continue
        seen.add(real)
        subfolders[:] = [d for d in subfolders if not d.startswith(".")]
        files += [Path(folder) / n for n in names if n.endswith(".npz") and not n.startswith(".")]
    return sorted(files)


def describe_sources(videos: Sequence[BoxVideo]) -> dict:
    """Counts of videos per task, embodiment, domain and detector (for checkpoint metadata)."""
    summary: dict[str, dict[str, int]] = {"task": {}, "embodiment": {}, "domain": {}, "detector": {}}
    for video in videos:
        for key, counts in summary.items():
            value = getattr(video.source, key)
            counts[value] = counts.get(value, 0) + 1
    return summary


def dataset_fingerprint(videos: Sequence[BoxVideo]) -> str:
    """SHA-256 over names, nodes and boxes: tells whether two runs saw the same data."""
    digest = hashlib.sha256()
    for video in videos:
        digest.update(video.name.encode())
        digest.update("\0".join(video.node_names).encode())
        digest.update(np.ascontiguousarray(video.boxes, dtype=np.float32).tobytes())
        digest.update(np.ascontiguousarray(video.mask, dtype=bool).tobytes())
    return digest.hexdigest()


def video_digest(video: BoxVideo) -> str:
    """SHA-256 of one video's boxes and mask: the same episode, whatever its name."""
    boxes = np.ascontiguousarray(video.boxes, dtype=np.float32)
    return hashlib.sha256(boxes.tobytes() + np.ascontiguousarray(video.mask, dtype=bool).tobytes()).hexdigest()
