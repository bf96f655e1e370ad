"""Graph node features from boxes: the one function used by training and by the reward.

Each node of a frame becomes ``4 + N`` numbers (the paper's Section 3.1): its box
``(x1, y1, x2, y2)`` followed by the Euclidean distances from its box centre to the
centre of every node, in node order and self included (0). Coordinates are the
normalised image coordinates of :mod:`reward_models.data`.

Masked (invisible) nodes get all-zero features, and every visible node's distance to
a masked node is 0, so an undetected object never leaks a stale position into the
graph; the encoders also drop masked nodes from their sums and means.

The layout is recorded in checkpoints as :func:`feature_spec`; a checkpoint whose
spec differs from the one this module computes is refused on load.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

FEATURE_NAME = "box_xyxy+centroid_distances"
FEATURE_VERSION = 1


def feature_size(num_nodes: int) -> int:
    return 4 + num_nodes


def feature_spec(node_names: Sequence[str]) -> dict:
    """JSON description of the per-node feature vector for these nodes."""
    names = list(node_names)
    return {
        "name": FEATURE_NAME,
        "version": FEATURE_VERSION,
        "num_nodes": len(names),
        "per_node": ["x1", "y1", "x2", "y2"] + [f"centroid_distance_to:{name}" for name in names],
        "coordinates": "normalised image coordinates, (0, 0) top-left, (1, 1) bottom-right",
        "masked_nodes": "all-zero features; distances to them are 0",
    }


def graph_features(boxes: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Node features ``(..., N, 4 + N)`` float32 from boxes ``(..., N, 4)`` and mask ``(..., N)``.

    ``mask=None`` means every node is visible. Works for any leading shape (a frame,
    a video ``(T, N, 4)``, a batch of videos).
    """
    boxes = np.asarray(boxes, dtype=np.float32)
    if boxes.ndim < 2 or boxes.shape[-1] != 4:
        raise ValueError(f"boxes must have shape (..., N, 4), got {boxes.shape}")
    centres = 0.5 * (boxes[..., :2] + boxes[..., 2:])
    offsets = centres[..., :, None, :] - centres[..., None, :, :]
    distances = np.hypot(offsets[..., 0], offsets[..., 1])
    features = np.concatenate([boxes, distances], axis=-1)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != boxes.shape[:-1]:
            raise ValueError(f"mask must have shape {boxes.shape[:-1]} to match boxes {boxes.shape}, got {mask.shape}")
        if not mask.all():
            visible = mask.astype(np.float32)
            features[..., :4] *= visible[..., :, None]
            features[..., 4:] *= visible[..., :, None] * visible[..., None, :]
    return features


def swapped_order(num_nodes: int, first: int, second: int) -> list[int]:
    """Node order ``0..N-1`` with ``first`` and ``second`` exchanged."""
    order = list(range(num_nodes))
    order[first], order[second] = second, first
    return order


def swap_nodes(features: np.ndarray, first: int, second: int) -> np.ndarray:
    """The features ``(..., N, 4 + N)`` of the same frames with nodes ``first`` and
    ``second`` exchanged, as if their boxes had been swapped (rows and distance columns
    both permute). Works on numpy arrays and torch tensors."""
    order = swapped_order(features.shape[-2], first, second)
    return features[..., order, :][..., [0, 1, 2, 3] + [4 + k for k in order]]
