"""Object detectors: frame in, ``(label, box, score)`` detections out.

A detector is any callable ``detector(frame) -> list[Detection]`` taking an RGB uint8
(H, W, 3) frame, with a ``name`` attribute (recorded with the data). Boxes are
normalised ``(x1, y1, x2, y2)`` like every box in the package. Labels are free text;
:mod:`graphirl_envs.demos.tracking` turns per-frame detections into the task's graph
nodes by label and overlap.

The default, :class:`ColourDetector`, needs no model weights: OpenCV colour
segmentation with background and contour cues, tuned to the generated demonstration
domains (desaturated scenes, skin-coloured hands, saturated objects). To use another
detector, wrap it, for example a torchvision model whose weights are on disk::

    class TorchvisionDetector:
        name = "fasterrcnn"
        def __init__(self, model, categories, threshold=0.5):
            self.model, self.categories, self.threshold = model.eval(), categories, threshold
        def __call__(self, frame):
            import torch
            with torch.no_grad():
                out = self.model([torch.from_numpy(frame).permute(2, 0, 1).float() / 255])[0]
            h, w = frame.shape[:2]
            scale = np.array([w, h, w, h], dtype=np.float32)
            return [Detection(self.categories[int(l)], b.numpy() / scale, float(s))
                    for b, l, s in zip(out["boxes"], out["labels"], out["scores"]) if s >= self.threshold]

and pass it to :func:`graphirl_envs.demos.ingest.ingest_video`, with a mapping from
its labels to the task's nodes.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass, field
from typing import Mapping, Protocol

import cv2
import numpy as np

from graphirl_envs.demos.appearance import OBJECT_COLOURS


@dataclass(frozen=True)
class Detection:
    label: str
    box: np.ndarray  # (4,) normalised x1, y1, x2, y2
    score: float


class Detector(Protocol):
    name: str

    def __call__(self, frame: np.ndarray) -> list[Detection]: ...


def _opencv_hue(rgb) -> float:
    return 180.0 * colorsys.rgb_to_hsv(*rgb)[0]  # OpenCV stores hue in [0, 180)


@dataclass
class ColourDetector:
    """Colour-segmentation detector for hands and saturated objects.

    - objects: pixels of high saturation whose hue is within ``hue_tolerance`` of one
      of ``colours``; each colour's components (after a morphological opening that
      drops antialiased fringes) give one ``"<colour> object"`` box, their union (an
      object split by an occluding hand is still one object);
    - hands: warm hue, moderate saturation (skin, not the saturated objects, not the
      desaturated table, floor or sleeve), away from the fringes of saturated objects:
      the union of the largest skin component and those at least
      ``hand_part_fraction`` of its size gives one ``"hand"`` box;
    - score: the fraction of the box the mask fills.
    """

    colours: Mapping[str, tuple] = field(default_factory=lambda: dict(OBJECT_COLOURS))
    hue_tolerance: float = 10.0  # OpenCV hue units (2 degrees each)
    min_saturation: int = 180  # objects: of 255 (skin stays below 160)
    min_value: int = 40
    skin_hue_max: float = 14.0
    skin_saturation: tuple[int, int] = (60, 165)
    skin_min_value: int = 45
    min_area: float = 2e-4  # fraction of the frame a component must cover
    hand_part_fraction: float = 0.15  # skin blobs this large relative to the largest are hand parts
    name: str = "opencv-colour"

    def __post_init__(self):
        self._hues = {name: _opencv_hue(rgb) for name, rgb in self.colours.items()}
        self._kernel = np.ones((3, 3), np.uint8)
        self._fringe_kernel = np.ones((7, 7), np.uint8)

    def __call__(self, frame: np.ndarray) -> list[Detection]:
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8 or frame.size == 0:
            raise ValueError(f"detector expects an RGB uint8 (H, W, 3) frame, got {frame.dtype} {frame.shape}")
        h, w = frame.shape[:2]
        hsv = cv2.cvtColor(frame, cv2.COLOR_RGB2HSV)
        hue, sat, val = hsv[..., 0].astype(np.float32), hsv[..., 1], hsv[..., 2]
        min_pixels = max(4, int(self.min_area * h * w))
        detections = []
        saturated = (sat >= self.min_saturation) & (val >= self.min_value)
        object_pixels = np.zeros((h, w), bool)
        for name, centre in self._hues.items():
            gap = np.abs(hue - centre)
            colour = saturated & (np.minimum(gap, 180.0 - gap) <= self.hue_tolerance)
            found = self._union_box(colour, min_pixels)
            if found is not None:
                detections.append(Detection(f"{name} object", *found))
                object_pixels |= colour
        # Where an object meets the background, antialiasing and video compression
        # blend their colours into skin-like fringes: no skin right next to objects.
        near_objects = cv2.dilate(object_pixels.astype(np.uint8), self._fringe_kernel) > 0
        skin = (
            ((hue <= self.skin_hue_max) | (hue >= 180.0 - 2.0))
            & (sat >= self.skin_saturation[0])
            & (sat <= self.skin_saturation[1])
            & (val >= self.skin_min_value)
            & ~near_objects
        )
        # Closing, not opening: thin fingers and a palm broken up by compression noise
        # must join into one hand, not be eroded away.
        found = self._union_box(skin, min_pixels, relative=self.hand_part_fraction, morphology=cv2.MORPH_CLOSE)
        if found is not None:
            detections.append(Detection("hand", *found))
        return detections

    def _union_box(
        self, mask: np.ndarray, min_pixels: int, relative: float = 0.0, morphology: int = cv2.MORPH_OPEN
    ) -> tuple[np.ndarray, float] | None:
        if np.count_nonzero(mask) < min_pixels:
            return None  # most palette colours are absent from a given frame
        mask = cv2.morphologyEx(mask.astype(np.uint8), morphology, self._kernel)
        count, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if count <= 1:
            return None
        largest = stats[1:, cv2.CC_STAT_AREA].max()
        floor = max(min_pixels, relative * largest)
        keep = [i for i in range(1, count) if stats[i, cv2.CC_STAT_AREA] >= floor]
        if not keep:
            return None
        x1 = min(stats[i, cv2.CC_STAT_LEFT] for i in keep)
        y1 = min(stats[i, cv2.CC_STAT_TOP] for i in keep)
        x2 = max(stats[i, cv2.CC_STAT_LEFT] + stats[i, cv2.CC_STAT_WIDTH] for i in keep)
        y2 = max(stats[i, cv2.CC_STAT_TOP] + stats[i, cv2.CC_STAT_HEIGHT] for i in keep)
        area = sum(int(stats[i, cv2.CC_STAT_AREA]) for i in keep)
        h, w = mask.shape
        box = np.array([x1 / w, y1 / h, x2 / w, y2 / h], dtype=np.float32)
        return box, float(area / max(1, (x2 - x1) * (y2 - y1)))
