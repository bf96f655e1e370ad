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
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from reward_models.atomic import atomic_write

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


# --------------------------------------------------------------------------- npz format


def save_video(path: str | os.PathLike, video: BoxVideo) -> Path:
    """Validate ``video`` and write it to ``path`` (``.npz`` appended if missing).

    The write is atomic (temporary file, then rename), so a crashed generator never
    leaves a half-written video that a later training run would trip over.
    """
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    video = video.validated(where=str(path))
    metadata = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "node_names": list(video.node_names),
        "fps": video.fps,
        "task": video.source.task,
        "embodiment": video.source.embodiment,
        "domain": video.source.domain,
        "detector": video.source.detector,
        "success": video.success,
        "extra": video.extra,
    }
    try:
        text = json.dumps(metadata, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{path}: metadata is not JSON-serialisable: {exc}") from exc
    path.parent.mkdir(parents=True, exist_ok=True)

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:  # a file, not a name: np.savez would add ".npz" to the name
            np.savez_compressed(fh, boxes=video.boxes, mask=video.mask, metadata=np.array(text))

    atomic_write(path, write)  # shared: mode 0o644
    return path


def load_video(path: str | os.PathLike, name: str | None = None, max_frames: int = MAX_VIDEO_FRAMES) -> BoxVideo:
    """Read and validate one ``.npz`` video; raise :class:`DataError` naming the problem.
    Array shapes and dtypes are checked from the file's headers first (at most
    ``max_frames`` frames), so a file claiming a huge array is refused before it is read."""
    path = Path(path)
    try:
        _check_magic(path)
        with np.load(path, allow_pickle=False) as npz:
            missing = [key for key in ("boxes", "mask", "metadata") if key not in npz.files]
            if missing:
                raise DataError(f"{path}: missing arrays {missing} (has {sorted(npz.files)})")
            _check_headers(npz, path, max_frames)
            boxes = npz["boxes"]
            mask = npz["mask"]
            meta_array = npz["metadata"]
    except DataError:
        raise
    except FileNotFoundError:
        raise DataError(f"{path}: no such file") from None
    except Exception as exc:  # zipfile, pickle refusal, truncated data ...
        raise DataError(f"{path}: not a readable .npz file ({type(exc).__name__}: {exc})") from exc
    if meta_array.shape != () or meta_array.dtype.kind != "U":
        raise DataError(f"{path}: 'metadata' must be a 0-d string array holding JSON")
    try:
        meta = json.loads(str(meta_array))
    except (ValueError, RecursionError) as exc:  # JSONDecodeError is a ValueError; nesting past the stack
        raise DataError(f"{path}: 'metadata' is not valid JSON ({type(exc).__name__}: {exc})") from exc
    if not isinstance(meta, dict):
        raise DataError(f"{path}: 'metadata' must be a JSON object")
    if meta.get("format") != FORMAT_NAME:
        raise DataError(f"{path}: metadata format is {meta.get('format')!r}, expected {FORMAT_NAME!r}")
    if meta.get("version") != FORMAT_VERSION:
        raise DataError(
            f"{path}: format version {meta.get('version')!r} is not supported (this package reads {FORMAT_VERSION})"
        )
    missing = [key for key in ("node_names", "fps", "task", "embodiment", "domain", "detector", "success")
               if key not in meta]
    if missing:
        raise DataError(f"{path}: metadata lacks keys {missing}")
    video = BoxVideo(
        boxes=boxes,
        mask=mask,
        node_names=meta["node_names"],
        fps=meta["fps"],
        source=Source(meta["task"], meta["embodiment"], meta["domain"], meta["detector"]),
        success=meta["success"],
        extra=meta.get("extra", {}),
        name=name if name is not None else path.stem,
    )
    return video.validated(where=str(path))


def _npy_header(npz, key: str, path: Path) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype of array ``key`` of an open ``np.load`` archive, from its .npy
    header alone (the member is decompressed only that far)."""
    from numpy.lib import format as npy

    with npz.zip.open(f"{key}.npy") as member:
        version = npy.read_magic(member)
        if version == (1, 0):
            shape, _, dtype = npy.read_array_header_1_0(member)
        elif version == (2, 0):
            shape, _, dtype = npy.read_array_header_2_0(member)
        else:
            raise DataError(f"{path}: array {key!r} is in .npy format version {version}, not 1.0 or 2.0")
    return tuple(int(n) for n in shape), dtype


def _check_headers(npz, path: Path, max_frames: int) -> int:
    """Check the shapes and dtypes of an archive's arrays from their headers; return the
    frame count. Refuses what reading would be too large or of the wrong kind."""
    shapes = {key: _npy_header(npz, key, path) for key in ("boxes", "mask", "metadata")}
    (boxes, boxes_dtype), (mask, mask_dtype), (meta, meta_dtype) = shapes.values()
    if len(boxes) != 3 or boxes[2] != 4 or boxes_dtype.kind not in "biuf":
        raise DataError(f"{path}: 'boxes' must be a numeric (T, N, 4) array, its header says shape {boxes}, "
                        f"dtype {boxes_dtype}")
    if mask != boxes[:2] or mask_dtype.kind not in "biu":
        raise DataError(f"{path}: 'mask' must be a boolean {boxes[:2]} (T, N) array to match 'boxes' {boxes}, its "
                        f"header says shape {mask}, dtype {mask_dtype}")
    frames, nodes = boxes[:2]
    if frames > max_frames:
        raise DataError(f"{path}: 'boxes' has shape {boxes}: {frames} frames, more than the {max_frames} a video may "
                        "have (MAX_VIDEO_FRAMES; load_video / load_dataset take max_video_frames=, "
                        "graphirl-train-reward --max-video-frames)")
    if nodes > MAX_NODES:
        raise DataError(f"{path}: 'boxes' has shape {boxes}: {nodes} nodes per frame, more than the {MAX_NODES} "
                        "a graph may have")
    if meta != () or meta_dtype.kind != "U" or meta_dtype.itemsize > 4 * MAX_METADATA_CHARS:
        raise DataError(f"{path}: 'metadata' must be a 0-d string array of at most {MAX_METADATA_CHARS} characters, "
                        f"its header says shape {meta}, dtype {meta_dtype}")
    return frames


def video_frames(path: str | os.PathLike, max_frames: int = MAX_VIDEO_FRAMES) -> int:
    """The frame count of an ``.npz`` video, from its headers, without reading its arrays
    (checked as :func:`load_video` checks them)."""
    path = Path(path)
    try:
        _check_magic(path)
        with np.load(path, allow_pickle=False) as npz:
            missing = [key for key in ("boxes", "mask", "metadata") if key not in npz.files]
            if missing:
                raise DataError(f"{path}: missing arrays {missing} (has {sorted(npz.files)})")
            return _check_headers(npz, path, max_frames)
    except DataError:
        raise
    except FileNotFoundError:
        raise DataError(f"{path}: no such file") from None
    except Exception as exc:  # zipfile, truncated data ...
        raise DataError(f"{path}: not a readable .npz file ({type(exc).__name__}: {exc})") from exc


def _check_magic(path: Path) -> None:
    with open(path, "rb") as file:
        magic = file.read(4)
    if magic != b"PK\x03\x04":  # anything else np.load would try to read as .npy or as a pickle
        raise DataError(f"{path}: not an .npz archive (a zip of arrays, as np.savez writes); "
                        f"its first bytes are {magic!r}")


def positive_finite(value) -> bool:
    """Whether ``value`` is a positive, finite int or float (not a bool; an int too
    large for a float is not finite)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value) and value > 0
    except OverflowError:
        return False


# --------------------------------------------------------------------------- authors' txt layout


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


# --------------------------------------------------------------------------- data sets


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
