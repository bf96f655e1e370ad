"""Turn your own videos into a demonstration data set.

    graphirl-ingest --task push --out data/my_push videos/*.mp4 frames_dir/
    graphirl-ingest --task push --label cube="blue object" --out data/my_push clip.mp4

Each input is a video file FFmpeg can read (mp4, avi, mov, mkv, webm, ...) or a
folder of frame images (in the order of the numbers in their names, so ``2.png``
comes before ``10.png``). A detector (the default
:class:`~graphirl_envs.demos.detector.ColourDetector`, or any callable passed to
:func:`ingest_video`) runs on every frame; :mod:`graphirl_envs.demos.tracking` assigns
detections to the task's nodes consistently over time, fills short gaps and marks
long ones in the mask. One ``reward_models`` box file per input lands in ``--out``.

Video files are decoded by FFmpeg (PyAV) with its error detection on: a damaged file,
one that ends before the frame count (or duration) its container declares, a still image under a
video suffix and an input of fewer than 2 frames (too short to train on) are refused,
each error naming the file.

An input is one camera's view, so a PegInBox set gets the nodes ``("peg", "box")``
only: a reward trained on it fits the env made with ``graph_cameras=("third_person",)``
(the shipped PegInBox reward also sees a side camera).
"""

from __future__ import annotations

import argparse
import json
import os
import re
from pathlib import Path
from typing import TYPE_CHECKING, Iterator, Mapping, Sequence

import numpy as np

from graphirl_envs.demos.tracking import TASK_NODE_ROLES, TrackingError, detections_to_nodes
from reward_models.cli_args import add_renamed_option

if TYPE_CHECKING:
    from graphirl_envs.demos.detector import Detector

# 8-bit still-image formats OpenCV reads (not its float ones, .pfm, .hdr, .exr: read as
# 8-bit colour, their [0, 1] values would come out black).
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".jpe", ".bmp", ".dib", ".tif", ".tiff", ".webp", ".jp2", ".ppm", ".pgm",
                  ".pbm", ".pnm", ".sr", ".ras", ".gif"}
# Only to say what a folder given as one input holds instead: any file OpenCV reads is an input.
VIDEO_SUFFIXES = {".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv"}


class IngestError(ValueError):
    """An input cannot be ingested; the message names the input and the problem."""


def frame_order(path: Path) -> list:
    """Sort key of a frame file: its name with digit runs as numbers (``%d.png`` frames)."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", path.name)]


def read_frames(source: Path) -> tuple[Iterator[np.ndarray], float | None]:
    """RGB frames of a video file or a folder of images, and the fps if known."""
    import cv2

    source = Path(source)
    if source.is_dir():
        files = sorted((p for p in source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES), key=frame_order)
        if not files:
            videos = sorted(p.name for p in source.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES)
            hint = (f"; it holds video files ({len(videos)}): pass them as files ({source}/*{Path(videos[0]).suffix})"
                    if videos else "")
            raise IngestError(f"{source}: folder holds no frame images ({', '.join(sorted(IMAGE_SUFFIXES))}){hint}")

        def images():
            size = None
            for path in files:
                image = cv2.imread(str(path), cv2.IMREAD_COLOR)
                if image is None:
                    raise IngestError(f"{path}: not a readable image")
                # Boxes are normalised per frame: frames of mixed sizes would mix scales.
                size = size or (image.shape[:2], path)
                if image.shape[:2] != size[0]:
                    raise IngestError(f"{path}: frame of {image.shape[1]}x{image.shape[0]} pixels, but "
                                      f"{size[1].name} is {size[0][1]}x{size[0][0]}; a video's frames share one size")
                yield cv2.cvtColor(image, cv2.COLOR_BGR2RGB)

        return images(), None
    if not source.is_file():
        raise IngestError(f"{source}: no such video file or frame folder")
    return _video_frames(source)


def _video_frames(source: Path) -> tuple[Iterator[np.ndarray], float | None]:
    """RGB frames of a video file, decoded by FFmpeg (PyAV) so that damage is an error:
    the decoder stops at the first corrupt packet instead of concealing it, and a video
    that ends before the frame count (or duration) its container declares is refused."""
    import av
    import cv2

    if cv2.haveImageReader(str(source)):  # FFmpeg would read a still image as a video of one frame
        raise IngestError(f"{source}: a still image, not a video; put a video's frames as images in a folder and "
                          "pass the folder")
    try:
        container = av.open(str(source))
    except av.error.FFmpegError as exc:
        raise IngestError(f"{source}: not a readable video ({exc.strerror or exc})") from None
    if not container.streams.video:
        container.close()
        raise IngestError(f"{source}: holds no video stream")
    stream = container.streams.video[0]
    stream.codec_context.options = {"err_detect": "explode"}  # fail on damage, do not conceal it
    declared = int(stream.frames or 0)  # 0: the container does not say
    rate = stream.average_rate
    fps = float(rate) if rate else None

    # Without a frame count (mkv, webm), the container's duration tells a cut-short file;
    # it is the longest stream's, and an audio track may run on a little.
    duration = container.duration / av.time_base if container.duration else None
    start = container.start_time / av.time_base if container.start_time else 0.0
    slack = 2.5 / fps if fps else 0.0
    if len(container.streams) > 1:
        slack = max(slack, 1.0)

    def frames():
        count, last = 0, None
        try:
            for frame in container.decode(stream):
                count += 1
                last = frame.time
                yield frame.to_ndarray(format="rgb24")
        except av.error.FFmpegError as exc:
            raise IngestError(f"{source}: decoding failed after {count} of its "
                              f"{declared or 'unknown number of'} frames ({exc.strerror or exc}): the file is damaged"
                              ) from None
        finally:
            container.close()
        if count == 0:
            raise IngestError(f"{source}: the video has no readable frames")
        if declared and count != declared:
            raise IngestError(f"{source}: decoded {count} frames, but its container declares {declared}: the file is "
                              "damaged or cut short")
        if not declared and duration and fps and last is not None and last - start + slack < duration:
            raise IngestError(f"{source}: its frames end at {last - start + 1 / fps:.2f} s, but its container says "
                              f"{duration:.2f} s: the file is cut short")

    return frames(), fps


def ingest_video(source: Path, task: str, detector: Detector | None = None, labels: Mapping[str, str] | None = None,
                 max_gap: int = 5, fps: float | None = None, success: bool = True):
    """Detect and track one input; return a validated ``BoxVideo`` (not yet written),
    marked as a successful episode unless ``success`` is False (training skips failed
    ones; evaluation scores them as failures)."""
    from graphirl_envs.demos.detector import ColourDetector
    from reward_models.data import MIN_VIDEO_FRAMES, BoxVideo, DataError, Source

    if task not in TASK_NODE_ROLES:
        raise IngestError(f"unknown task {task!r}; expected one of {sorted(TASK_NODE_ROLES)}")
    detector = detector or ColourDetector()
    frames, video_fps = read_frames(source)
    detections = [detector(frame) for frame in frames]
    if len(detections) < MIN_VIDEO_FRAMES:  # training would refuse it later
        raise IngestError(f"{source}: {len(detections)} frame{'s' * (len(detections) != 1)}; a demonstration needs "
                          f"at least {MIN_VIDEO_FRAMES} (TCC aligns frames of two videos)")
    try:
        boxes, mask = detections_to_nodes(detections, TASK_NODE_ROLES[task], labels, max_gap)
    except TrackingError as exc:
        raise IngestError(f"{source}: {exc}") from exc
    node_names = tuple(TASK_NODE_ROLES[task])
    source_info = Source(task=task, embodiment="video", domain="ingested", detector=getattr(detector, "name", "custom"))
    extra = {"input": input_name(source), "frames": len(detections),
             "frames_with_all_nodes": float(mask.all(axis=1).mean())}
    try:
        # A video file's own frame rate wins; ``fps`` is for frame folders, which have none.
        return BoxVideo(boxes, mask, node_names, video_fps or fps, source_info, success, extra).validated(str(source))
    except DataError as exc:  # e.g. a custom detector that returns pixel coordinates
        raise IngestError(str(exc)) from exc


def ingest(sources: Sequence[Path], task: str, out: Path, labels: Mapping[str, str] | None = None,
           max_gap: int = 5, fps: float | None = None, progress: bool = True, overwrite: bool = False,
           success: bool = True) -> list[Path]:
    """Ingest every input into ``out`` (one ``<input name>.npz`` each, all marked with
    ``success``); nothing is written unless every input can be ingested, and an existing
    file is replaced only with ``overwrite``."""
    from tqdm import tqdm

    from reward_models.cli_args import unwritable
    from reward_models.data import save_video

    if not sources:
        raise IngestError("no inputs given")
    if max_gap < 0:
        raise IngestError(f"max_gap (--max-gap) must be >= 0 frames, got {max_gap}")
    problem = unwritable(out, folder=True)
    if problem:
        raise IngestError(f"output folder: {problem}")
    by_name: dict[str, list[str]] = {}
    for source in sources:
        by_name.setdefault(input_name(source), []).append(str(source))
    clashes = {name: inputs for name, inputs in by_name.items() if len(inputs) > 1}
    if clashes:
        raise IngestError(f"inputs would overwrite each other's {out}/<name>.npz (rename or ingest them into "
                          f"separate --out folders): {clashes}")
    folders = sorted(f"{name}.npz" for name in by_name if (Path(out) / f"{name}.npz").is_dir())
    if folders:
        raise IngestError(f"{out} has folders where the outputs would go, which are never replaced: {folders}")
    existing = sorted(name for name in by_name if (Path(out) / f"{name}.npz").exists())
    if existing and not overwrite:
        raise IngestError(f"{out} already holds {[f'{name}.npz' for name in existing]}; pass --overwrite "
                          "(overwrite=True) to replace them")
    # Every input first, then the files: an input that fails leaves no partial data set.
    videos = [ingest_video(Path(source), task, labels=labels, max_gap=max_gap, fps=fps, success=success)
              for source in tqdm(list(sources), desc="ingest", disable=not progress, unit="video")]
    return [save_video(Path(out) / input_name(source), video) for source, video in zip(sources, videos)]


def input_name(source: str | os.PathLike) -> str:
    """The output name of an input: a video file's stem, a frame folder's whole name
    (``take.1/`` is ``take.1``; ``.`` is the folder's own name), without leading dots
    (``.take/`` is ``take``), which data sets read as hidden files."""
    path = Path(source)
    name = (path.resolve().name if path.is_dir() else path.stem).lstrip(".")  # data sets skip dot-files
    if not name:
        raise IngestError(f"{source}: no output name left once the leading dots are dropped")
    return name


def _parse_labels(items: Sequence[str]) -> dict[str, str]:
    labels = {}
    for item in items:
        node, sep, label = item.partition("=")
        if not sep or not node or not label:
            raise IngestError(f"--label expects NODE=DETECTOR_LABEL, got {item!r}")
        labels[node] = label
    return labels


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="graphirl-ingest", description=__doc__.split("\n\n")[0])
    parser.add_argument("inputs", nargs="+", type=Path, help="video files or folders of frame images")
    parser.add_argument("--task", required=True, choices=sorted(TASK_NODE_ROLES), help="the task the videos show")
    parser.add_argument("--out", type=Path, required=True, help="output data-set directory")
    parser.add_argument("--label", action="append", default=[], metavar="NODE=LABEL",
                        help="take this node from the detections with this label (else found by its role)")
    parser.add_argument("--max-gap", type=int, default=5, help="interpolate detection gaps up to this many frames")
    parser.add_argument("--fps", type=float, default=None, help="frame rate of frame folders (a video file's own rate is used for it)")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True, help="show a progress bar")
    add_renamed_option(parser, "--quiet", "--no-progress", "progress", flag_value=False)
    parser.add_argument("--overwrite", action="store_true", help="replace files of the same names already in --out")
    parser.add_argument("--failed", action="store_true",
                        help="the inputs are failed attempts: marked so, training skips them and evaluation scores "
                             "them as failures (by default every input is a success)")
    args = parser.parse_args(argv)
    try:
        written = ingest(args.inputs, args.task, args.out, _parse_labels(args.label), args.max_gap, args.fps,
                         progress=args.progress, overwrite=args.overwrite, success=not args.failed)
    except IngestError as exc:
        raise SystemExit(f"graphirl-ingest: {exc}") from None
    print(json.dumps({"written": [str(p) for p in written]}, indent=2))


if __name__ == "__main__":
    main()
