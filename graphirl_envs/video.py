"""RGB frames to an mp4 file, in one place.

Videos people watch (``eval.mp4``, rollouts) are H.264, yuv420p, with the index at the
front (``movflags=faststart``), written by PyAV (FFmpeg's libx264, or OpenH264, from its
wheel): browsers, Jupyter, VS Code and TensorBoard play them. H.264 in yuv420p needs
even frame sides: an odd one gets a copy of its last row or column. Demonstration sets
keep OpenCV's MPEG-4 Part 2 (``codec="mp4v"``), the codec their frames were read from.
"""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path
from typing import Iterable

import numpy as np

CODECS = ("h264", "mp4v")
H264_ENCODERS = ("libx264", "libopenh264")  # the first the FFmpeg build has


def h264_encoder() -> str:
    """The name of an H.264 encoder in PyAV's FFmpeg build."""
    import av

    for name in H264_ENCODERS:
        try:
            av.codec.Codec(name, "w")
        except ValueError:  # UnknownCodecError
            continue
        return name
    raise OSError(f"PyAV {av.__version__}'s FFmpeg has no H.264 encoder ({' or '.join(H264_ENCODERS)}); "
                  "reinstall av from its wheel (pip install --force-reinstall av)")


def even_frame(frame: np.ndarray) -> np.ndarray:
    """The frame with odd sides made even by repeating the last row or column."""
    height, width = frame.shape[:2]
    if height % 2 == 0 and width % 2 == 0:
        return frame
    return np.pad(frame, ((0, height % 2), (0, width % 2), (0, 0)), mode="edge")


class Mp4Writer:
    """``with Mp4Writer(path, fps) as video: video.write(rgb_frame)``: uint8 RGB frames
    (H, W, 3) of the first frame's size; nothing is written until a frame comes.
    ``codec`` is ``"h264"`` (PyAV) or ``"mp4v"`` (OpenCV, for demonstration sets)."""

    def __init__(self, path: str | os.PathLike, fps: float, codec: str = "h264"):
        if codec not in CODECS:
            raise ValueError(f"codec must be one of {CODECS}, got {codec!r}")
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be a finite number > 0, got {fps!r}")
        self.path, self.fps, self.codec = Path(path), float(fps), codec
        self._size: tuple[int, int] | None = None
        self._container = self._stream = self._writer = None

    def write(self, frame: np.ndarray) -> None:
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(f"{self.path}: frames must be uint8 RGB (H, W, 3), got {frame.dtype} {frame.shape}")
        if self._size is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._size = frame.shape[:2]
            self._open(*frame.shape[:2])
        elif frame.shape[:2] != self._size:
            raise ValueError(f"{self.path}: frame of size {frame.shape[:2]} after frames of {self._size}")
        if self.codec == "mp4v":
            self._writer.write(np.ascontiguousarray(frame[..., ::-1]))  # OpenCV takes BGR
            return
        import av

        picture = av.VideoFrame.from_ndarray(np.ascontiguousarray(even_frame(frame)), format="rgb24")
        self._container.mux(self._stream.encode(picture))

    def _open(self, height: int, width: int) -> None:
        if self.codec == "mp4v":
            import cv2

            self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (width, height))
            if not self._writer.isOpened():
                raise OSError(f"OpenCV cannot write an mp4 video to {self.path} (no mp4v encoder?)")
            return
        import av

        encoder = h264_encoder()
        self._container = av.open(str(self.path), mode="w", format="mp4", options={"movflags": "+faststart"})
        self._stream = self._container.add_stream(encoder, rate=Fraction(self.fps).limit_denominator(1001))
        self._stream.height, self._stream.width = height + height % 2, width + width % 2
        self._stream.pix_fmt = "yuv420p"
        if encoder == "libx264":
            self._stream.options = {"crf": "20", "preset": "veryfast"}

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        if self._container is not None:
            try:
                self._container.mux(self._stream.encode(None))  # the frames the encoder still holds
            finally:
                self._container.close()
                self._container = self._stream = None

    def __enter__(self) -> "Mp4Writer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_mp4(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: float, codec: str = "h264") -> None:
    with Mp4Writer(path, fps, codec) as video:
        for frame in frames:
            video.write(frame)
