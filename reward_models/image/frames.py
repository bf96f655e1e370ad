"""Videos as frames for the pixel baselines: reading, resizing, augmentation.

Training reads any folder of videos: the demonstration sets' mp4s (``<set>/<task>/videos``,
written by ``graphirl-demos``; ``failures/`` folders are left out) or the user's own.
Every frame is resized to the encoder's square size (112 px, XIRL's; a non-square
frame is squashed, not cropped, so nothing of the scene is lost). A file that cannot be
decoded, or has a video suffix this package does not read, is refused with its name.

Augmentation (XIRL's training set: random resized crop, colour jitter, grayscale,
Gaussian blur) draws its parameters once per video and applies them to every frame,
so that the augmented video is still one coherent scene for the losses to align.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from reward_models.cli_args import arg
from reward_models.data import DataError

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm")
# Video files this package does not read: refused by name rather than skipped.
OTHER_VIDEO_SUFFIXES = (".gif", ".flv", ".wmv", ".3gp", ".mpg", ".mpeg", ".ogv", ".ts", ".vob", ".rm")
SKIPPED_FOLDERS = ("failures",)


@dataclass
class FrameVideo:
    """One video's frames ``(T, S, S, 3)`` uint8 RGB at the encoder's size, and its name
    (the path relative to the folder it was found in)."""

    name: str
    frames: np.ndarray

    @property
    def num_frames(self) -> int:
        return len(self.frames)


def resize_frames(frames: np.ndarray, size: int) -> np.ndarray:
    """``(T, H, W, 3)`` uint8 -> ``(T, size, size, 3)``: area averaging when shrinking."""
    import cv2

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"frames must be uint8 RGB (T, H, W, 3), got {frames.dtype} {frames.shape}")
    if frames.shape[1:3] == (size, size):
        return frames
    shrink = frames.shape[1] * frames.shape[2] > size * size
    interpolation = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
    return np.stack([cv2.resize(f, (size, size), interpolation=interpolation) for f in frames])


def read_video(path: str | os.PathLike, size: int, stride: int = 1) -> np.ndarray:
    """Every ``stride``-th frame of a video file, resized to ``size``: ``(T, size, size, 3)`` uint8."""
    import av

    path = Path(path)
    where = str(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise DataError(f"{where}: unsupported video file type {path.suffix or '(no suffix)'!r}; "
                        f"this package reads {', '.join(VIDEO_SUFFIXES)}")
    if not path.is_file():
        raise DataError(f"{where}: no such video file")
    frames = []
    try:
        with av.open(where) as container:
            if not container.streams.video:
                raise DataError(f"{where}: the file has no video stream")
            for index, frame in enumerate(container.decode(video=0)):
                if index % stride == 0:
                    frames.append(resize_frames(frame.to_ndarray(format="rgb24")[None], size)[0])
    except DataError:
        raise
    except Exception as exc:  # av.error.* (InvalidDataError, ...), OSError
        raise DataError(f"{where}: cannot decode the video ({type(exc).__name__}: {exc})") from exc
    if len(frames) < 2:
        raise DataError(f"{where}: {len(frames)} decoded frames (after stride {stride}); a video needs at least 2")
    return np.stack(frames)


def find_videos(root: str | os.PathLike) -> list[Path]:
    """The video files of a folder, recursively and sorted, leaving out ``failures/``
    folders; or ``root`` itself when it is a file. Other video types are refused."""
    root = Path(root)
    if root.is_file():
        return [root]
    if not root.is_dir():
        raise DataError(f"{root}: no such folder of videos")
    found, refused = [], []
    for path in sorted(root.rglob("*")):
        if not path.is_file() or any(part in SKIPPED_FOLDERS for part in path.relative_to(root).parts[:-1]):
            continue
        suffix = path.suffix.lower()
        if suffix in VIDEO_SUFFIXES:
            found.append(path)
        elif suffix in OTHER_VIDEO_SUFFIXES:
            refused.append(str(path))
    if refused:
        raise DataError(f"unsupported video files {refused[:5]}" + (f" and {len(refused) - 5} more" if len(refused) > 5
                        else "") + f": convert them to one of {', '.join(VIDEO_SUFFIXES)}, or move them out of {root}")
    if not found:
        raise DataError(f"{root}: no videos ({', '.join(VIDEO_SUFFIXES)}) in this folder or below it")
    return found


def load_videos(root: str | os.PathLike, size: int, stride: int = 1) -> list[FrameVideo]:
    """Every video under ``root`` (see :func:`find_videos`), read at ``size``."""
    root = Path(root)
    base = root.parent if root.is_file() else root
    return [FrameVideo(path.relative_to(base).as_posix(), read_video(path, size, stride)) for path in find_videos(root)]


def to_tensor(frames: np.ndarray) -> torch.Tensor:
    """uint8 ``(..., H, W, 3)`` -> float ``(..., 3, H, W)`` in [0, 1]."""
    tensor = torch.from_numpy(np.ascontiguousarray(frames)).float().div_(255.0)
    return tensor.movedim(-1, -3)


@dataclass(frozen=True)
class ImageAugmentConfig:
    """Per-video image augmentation (XIRL's kinds; the strengths are SimCLR's usual ones)."""

    enabled: bool = arg(True, "augment the training videos (evaluation and the goal never are)")
    crop_scale_low: float = arg(0.7, "random resized crop: smallest fraction of the frame's area kept")
    jitter_prob: float = arg(0.8, "probability of colour jitter")
    brightness: float = arg(0.4, "colour jitter: brightness factor from U(1 - b, 1 + b)")
    contrast: float = arg(0.4, "colour jitter: contrast factor from U(1 - c, 1 + c)")
    saturation: float = arg(0.4, "colour jitter: saturation factor from U(1 - s, 1 + s)")
    hue: float = arg(0.1, "colour jitter: hue rotation from U(-h, h) turns")
    grayscale_prob: float = arg(0.2, "probability of turning the video grey")
    blur_prob: float = arg(0.5, "probability of a Gaussian blur")
    blur_sigma_high: float = arg(1.5, "Gaussian blur: sigma from U(0.1, this) pixels")

    def __post_init__(self):
        for name in ("jitter_prob", "grayscale_prob", "blur_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"augmentation {name} must be in [0, 1], got {getattr(self, name)}")
        if not 0.05 <= self.crop_scale_low <= 1.0:
            raise ValueError(f"augmentation crop_scale_low must be in [0.05, 1], got {self.crop_scale_low}")
        for name in ("brightness", "contrast", "saturation"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"augmentation {name} must be in [0, 1), got {getattr(self, name)}")
        if not 0.0 <= self.hue <= 0.5:
            raise ValueError(f"augmentation hue must be in [0, 0.5], got {self.hue}")
        if not (math.isfinite(self.blur_sigma_high) and self.blur_sigma_high >= 0.1):
            raise ValueError(f"augmentation blur_sigma_high must be >= 0.1, got {self.blur_sigma_high}")


_GREY = torch.tensor([0.299, 0.587, 0.114]).view(1, 3, 1, 1)


def _grey(images: torch.Tensor) -> torch.Tensor:
    return (images * _GREY).sum(1, keepdim=True)


def _rotate_hue(images: torch.Tensor, turns: float) -> torch.Tensor:
    """Rotate the chroma of RGB images about the grey axis (in YIQ space) by ``turns``."""
    to_yiq = torch.tensor([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])
    angle = 2.0 * math.pi * turns
    c, s = math.cos(angle), math.sin(angle)
    rotation = torch.tensor([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    matrix = torch.linalg.inv(to_yiq) @ rotation @ to_yiq
    return torch.einsum("ij,tjhw->tihw", matrix, images)


def _blur(images: torch.Tensor, sigma: float) -> torch.Tensor:
    radius = max(1, int(math.ceil(2.5 * sigma)))
    x = torch.arange(-radius, radius + 1, dtype=images.dtype)
    kernel = torch.exp(-0.5 * (x / sigma) ** 2)
    kernel = kernel / kernel.sum()
    channels = images.shape[1]
    padded = torch.nn.functional.pad(images, (radius, radius, radius, radius), mode="reflect")
    horizontal = kernel.view(1, 1, 1, -1).repeat(channels, 1, 1, 1)
    vertical = kernel.view(1, 1, -1, 1).repeat(channels, 1, 1, 1)
    out = torch.nn.functional.conv2d(padded, horizontal, groups=channels)
    return torch.nn.functional.conv2d(out, vertical, groups=channels)


def augment_frames(images: torch.Tensor, rng: np.random.Generator, config: ImageAugmentConfig) -> torch.Tensor:
    """One video's frames ``(T, 3, S, S)`` in [0, 1], augmented with one draw of every
    parameter from ``rng``; same shape, values in [0, 1]."""
    if not config.enabled:
        return images
    _, _, height, width = images.shape
    # Random resized crop: area fraction and aspect ratio (3/4 to 4/3, log-uniform), then back to S x S.
    area = rng.uniform(config.crop_scale_low, 1.0) * height * width
    ratio = math.exp(rng.uniform(math.log(3 / 4), math.log(4 / 3)))
    crop_w = min(width, max(8, int(round(math.sqrt(area * ratio)))))
    crop_h = min(height, max(8, int(round(math.sqrt(area / ratio)))))
    top = int(rng.integers(0, height - crop_h + 1))
    left = int(rng.integers(0, width - crop_w + 1))
    out = images[:, :, top:top + crop_h, left:left + crop_w]
    if (crop_h, crop_w) != (height, width):
        out = torch.nn.functional.interpolate(out, size=(height, width), mode="bilinear", align_corners=False)
    if rng.random() < config.jitter_prob:
        # torchvision's order is random; one fixed draw of the order per video here too.
        for op in rng.permutation(4):
            if op == 0 and config.brightness:
                out = out * rng.uniform(1 - config.brightness, 1 + config.brightness)
            elif op == 1 and config.contrast:
                mean = _grey(out).mean(dim=(1, 2, 3), keepdim=True)
                out = (out - mean) * rng.uniform(1 - config.contrast, 1 + config.contrast) + mean
            elif op == 2 and config.saturation:
                grey = _grey(out)
                out = (out - grey) * rng.uniform(1 - config.saturation, 1 + config.saturation) + grey
            elif op == 3 and config.hue:
                out = _rotate_hue(out, rng.uniform(-config.hue, config.hue))
            out = out.clamp(0.0, 1.0)
    if rng.random() < config.grayscale_prob:
        out = _grey(out).expand(-1, 3, -1, -1)
    if rng.random() < config.blur_prob:
        out = _blur(out, rng.uniform(0.1, config.blur_sigma_high))
    return out.clamp(0.0, 1.0).contiguous()
