"""The three self-supervised losses of the pixel baselines, on embeddings ``(B, T, D)``
of ``T`` frames sampled in time order from each of ``B`` videos.

- XIRL: temporal cycle consistency, :func:`reward_models.tcc.tcc_loss` (XIRL's
  ``regression_mse`` is its ``regression`` variant on normalised indices);
- TCN (Sermanet et al. 2018), single-view time-contrastive, :func:`tcn_loss`;
- LIFS (Gupta et al. 2017), dynamic-time-warping alignment then a contrastive pull of
  the aligned frames, :func:`lifs_loss`.
"""

from __future__ import annotations

import numpy as np
import torch

from reward_models.tcc import squared_distances, tcc_loss

METHODS = ("xirl", "tcn", "lifs")
# XIRL's configs: TCN's softmax temperature 0.1, LIFS's 1.0; TCC's 0.1.
DEFAULT_TEMPERATURE = {"xirl": 0.1, "tcn": 0.1, "lifs": 1.0}


def _check(embeddings: torch.Tensor, temperature: float) -> None:
    if embeddings.ndim != 3:
        raise ValueError(f"embeddings must have shape (B, T, D), got {tuple(embeddings.shape)}")
    if not temperature > 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")


def tcn_loss(embeddings: torch.Tensor, *, positive_radius: int = 1, negative_radius: int = 4,
             temperature: float = 0.1) -> torch.Tensor:
    """Time-contrastive n-pairs loss within each video.

    For every anchor frame i and every positive j (``0 < |i - j| <= positive_radius``),
    the cross-entropy of picking j among j and the negatives k (``|i - k| >
    negative_radius``), on logits ``-||e_i - e_x||^2 / temperature``; averaged over the
    (anchor, positive) pairs that have negatives. Frame indices are the sampled
    sequence's (XIRL's), so the radii are in sampled frames.
    """
    _check(embeddings, temperature)
    if not 1 <= positive_radius <= negative_radius:
        raise ValueError(f"need 1 <= positive_radius <= negative_radius, got {positive_radius}, {negative_radius}")
    frames = embeddings.shape[1]
    index = torch.arange(frames)
    gap = (index[:, None] - index[None, :]).abs()
    positive = (gap > 0) & (gap <= positive_radius)
    negative = gap > negative_radius
    if not bool(negative.any()):
        raise ValueError(f"TCN needs frames more than negative_radius {negative_radius} apart: "
                         f"{frames} frames per video give none")
    logits = -squared_distances(embeddings, embeddings) / temperature  # (B, T, T)
    # log sum over the negatives of each anchor; -inf where an anchor has none.
    negative_lse = torch.logsumexp(logits.masked_fill(~negative, float("-inf")), dim=-1, keepdim=True)
    anchors, positives = torch.nonzero(positive & negative.any(-1, keepdim=True), as_tuple=True)
    pos_logits = logits[:, anchors, positives]  # (B, P)
    denominator = torch.logaddexp(pos_logits, negative_lse[:, anchors, 0])
    return (denominator - pos_logits).mean()


def dtw_path(cost: np.ndarray) -> np.ndarray:
    """The dynamic-time-warping path ``(L, 2)`` of index pairs through a cost matrix
    ``(T, S)``: from (0, 0) to (T-1, S-1), steps (1, 0), (0, 1) or (1, 1), least total cost."""
    cost = np.asarray(cost, dtype=np.float64)
    rows, cols = cost.shape
    total = np.full((rows + 1, cols + 1), np.inf)
    total[0, 0] = 0.0
    for i in range(1, rows + 1):
        for j in range(1, cols + 1):
            total[i, j] = cost[i - 1, j - 1] + min(total[i - 1, j - 1], total[i - 1, j], total[i, j - 1])
    path = []
    i, j = rows, cols
    while i > 0 and j > 0:
        path.append((i - 1, j - 1))
        step = int(np.argmin((total[i - 1, j - 1], total[i - 1, j], total[i, j - 1])))
        i, j = (i - 1, j - 1) if step == 0 else (i - 1, j) if step == 1 else (i, j - 1)
    return np.array(path[::-1], dtype=np.int64)


def lifs_loss(embeddings: torch.Tensor, *, temperature: float = 1.0) -> torch.Tensor:
    """For every ordered pair (U, V) of videos: align them by DTW on the (detached)
    squared distances of their embeddings, then for each aligned pair (u_i, v_j) the
    cross-entropy of picking v_j among all frames of V, on logits
    ``-||u_i - v_k||^2 / temperature``. The mean over pairs of videos and aligned frames."""
    _check(embeddings, temperature)
    videos = embeddings.shape[0]
    if videos < 2:
        raise ValueError(f"LIFS aligns pairs of videos: needs at least 2 per batch, got {videos}")
    distances = squared_distances(embeddings.repeat_interleave(videos, 0), embeddings.repeat(videos, 1, 1))
    costs = distances.detach().cpu().numpy()
    losses = []
    for u in range(videos):
        for v in range(videos):
            if u == v:
                continue
            pair = u * videos + v
            path = torch.from_numpy(dtw_path(costs[pair]))
            logits = -distances[pair] / temperature  # (T, S)
            losses.append(torch.nn.functional.cross_entropy(logits[path[:, 0]], path[:, 1], reduction="mean"))
    return torch.stack(losses).mean()


def method_loss(method: str, embeddings: torch.Tensor, times: torch.Tensor, *, temperature: float,
                tcc_variant: str = "regression", variance_lambda: float = 0.001,
                tcc_divide_by_dim: bool = True) -> torch.Tensor:
    """The loss of ``method`` on one batch; ``times`` ``(B, T)`` in [0, 1] are TCC's labels."""
    if method == "xirl":
        return tcc_loss(embeddings, times, loss=tcc_variant, temperature=temperature,
                        variance_lambda=variance_lambda, divide_by_dim=tcc_divide_by_dim)
    if method == "tcn":
        return tcn_loss(embeddings, temperature=temperature)
    if method == "lifs":
        return lifs_loss(embeddings, temperature=temperature)
    raise ValueError(f"unknown method {method!r}; choose one of {METHODS}")
