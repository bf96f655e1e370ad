"""The ``.npz`` file of one video (format ``graphirl-boxes``, described in
:mod:`reward_models.data`): writing it atomically, reading and checking it, headers first."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from reward_models.atomic import atomic_write
from reward_models.box_video import (FORMAT_NAME, FORMAT_VERSION, MAX_METADATA_CHARS, MAX_NODES, MAX_VIDEO_FRAMES,
                                     BoxVideo, DataError, Source)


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
    _, (boxes, mask, meta_array) = _read_checked(path, max_frames, ("boxes", "mask", "metadata"))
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
    return _read_checked(Path(path), max_frames)[0]


def _read_checked(path: Path, max_frames: int, keys: tuple[str, ...] = ()) -> tuple[int, list[np.ndarray]]:
    """The frame count, from the headers once they are checked, and then the arrays named
    in ``keys``; any problem is a :class:`DataError` naming the file."""
    try:
        _check_magic(path)
        with np.load(path, allow_pickle=False) as npz:
            missing = [key for key in ("boxes", "mask", "metadata") if key not in npz.files]
            if missing:
                raise DataError(f"{path}: missing arrays {missing} (has {sorted(npz.files)})")
            frames = _check_headers(npz, path, max_frames)
            return frames, [npz[key] for key in keys]
    except DataError:
        raise
    except FileNotFoundError:
        raise DataError(f"{path}: no such file") from None
    except Exception as exc:  # zipfile, pickle refusal, truncated data ...
        raise DataError(f"{path}: not a readable .npz file ({type(exc).__name__}: {exc})") from exc


def _check_magic(path: Path) -> None:
    with open(path, "rb") as file:
        magic = file.read(4)
    if magic != b"PK\x03\x04":  # anything else np.load would try to read as .npy or as a pickle
        raise DataError(f"{path}: not an .npz archive (a zip of arrays, as np.savez writes); "
                        f"its first bytes are {magic!r}")
