"""The learned reward: boxes of one or many frames in, one reward per frame out.

    reward = LearnedReward.load("push.safetensors")          # CPU, eval mode
    reward.node_names        # ("gripper", "cube", "goal"): order of the box axis
    r = reward.predict(boxes, mask)   # boxes (B, N, 4) in [0, 1], mask (B, N) bool or None
    # -> np.ndarray (B,) float32, -d(psi(frame), g) / c, about -1 at a typical start, 0 at the goal

Distance forms (the paper's Eq. 4 and the authors' code)::

    "squared":  r = -||psi - g||^2 / c_sq    c_sq = mean over training videos of ||psi(first) - g||^2
    "l2":       r = -||psi - g||   / c       c    = mean over training videos of ||psi(first) - g||

g is the mean of the training videos' last-frame embeddings, computed on clean
(un-augmented) boxes. Both scales are stored, so either form can be chosen at load
time. The paper's Eq. 4 divides the squared distance by c, a plain distance, and
measures c from each video's first frame to its own last; ``c_sq`` keeps the squared
form's start at about -1 too, whatever the embedding's scale (c is 0.15 to 3.7
across the shipped rewards), and both scales are measured to g, the point the reward
is measured to. The default is the checkpoint's ``default_distance``, which training sets to
``"l2"`` because its reward is closer to linear in task progress. Measured with a
checkpoint trained on the paper's hyperparameters (60 synthetic push videos) on 40
unseen ones: Pearson r between reward and normalised time 0.971 for ``"l2"`` against
0.911 for ``"squared"``, higher on 36 of the 40 videos (``graphirl-eval-reward``
reports both; a slow test checks the ordering). The squared form flattens near the
goal, where the reward should be most informative. Rank statistics such as Kendall's
tau of reward against time are identical for the two forms (0.952 here), since one
is a monotone function of the other.

For a gym wrapper: check ``node_names`` and ``feature_spec`` against the env's
graph once at construction, then call :meth:`predict` every step (batch 1) or per
vector-env batch. ``predict`` is deterministic and rejects NaN, wrongly shaped or
unnormalised input with a ``ValueError``.

Inference runs in numpy (:mod:`reward_models.inference`) at every batch size and
needs no torch; only ``device="cuda"`` (or another torch device) runs the encoder in
torch, which needs the ``train`` extra.
"""

from __future__ import annotations

import math
import os
import threading

import numpy as np
from threadpoolctl import ThreadpoolController

from reward_models.checkpoint import DISTANCES, RewardCheckpoint, load_checkpoint
from reward_models.data import BoxVideo
from reward_models.extras import needs_extra
from reward_models.features import feature_spec, graph_features
from reward_models.inference import as_numpy, numpy_encoder

# Boxes are normalised image coordinates in [0, 1]; training's shift augmentation moves
# them by up to 0.4 beyond that. Anything far outside is another unit (pixels, say),
# which would give a finite but meaningless reward, or overflow to NaN.
BOX_RANGE = (-1.0, 2.0)
# The BLAS thread count is process-wide: one lock, so that two threads predicting at
# once cannot restore each other's temporary count of one.
_BLAS_LOCK = threading.Lock()


class NonFiniteError(ValueError):
    """Finite input gave a NaN or infinite embedding or reward: the weights overflow float32."""


def _frame_is_valid(rows: list[list[float]], visible: list[bool] | None) -> bool:
    """One frame's boxes lie in BOX_RANGE (NaN fails every comparison) and the visible
    ones have their corners in order: what :meth:`LearnedReward._check_boxes` checks."""
    low, high = BOX_RANGE
    for node, (x1, y1, x2, y2) in enumerate(rows):
        if not (low <= x1 <= high and low <= y1 <= high and low <= x2 <= high and low <= y2 <= high):
            return False
        if (x2 < x1 or y2 < y1) and (visible is None or visible[node]):
            return False
    return True


def _finite(rewards: np.ndarray, inputs: str) -> np.ndarray:
    """Valid inputs and finite weights can still overflow float32 (weights of 1e30, say):
    refuse that rather than hand an agent -inf."""
    # The sum is finite only if every term is; in float64, which float32 terms cannot overflow.
    if not math.isfinite(rewards.item() if rewards.size == 1 else rewards.sum(dtype=np.float64)):
        raise NonFiniteError(
            f"the reward is not finite ({rewards[~np.isfinite(rewards)][0]}) for finite {inputs}: the squared "
            f"distance of an embedding to the goal overflows float32 (trained embeddings lie within a few units "
            f"of the goal; check the checkpoint's weights and goal embedding)"
        )
    return rewards


class LearnedReward:
    """A trained encoder plus goal embedding and scale, as a batched numpy reward.

    ``checkpoint``'s encoder may be a loaded :class:`~reward_models.inference.NumpyEncoder`
    or a torch encoder (its current weights are copied). ``device`` other than ``"cpu"``
    runs the encoder in torch on that device (the ``train`` extra).
    """

    def __init__(self, checkpoint: RewardCheckpoint, distance: str | None = None, device="cpu"):
        distance = distance or checkpoint.default_distance
        if distance not in DISTANCES:
            raise ValueError(f"distance must be one of {DISTANCES}, got {distance!r}")
        self.checkpoint = checkpoint
        self.encoder = numpy_encoder(checkpoint.encoder)
        self.node_names: tuple[str, ...] = tuple(checkpoint.node_names)
        self.num_nodes = len(self.node_names)
        self.feature_spec: dict = feature_spec(self.node_names)
        self.distance: str = distance
        self.scale: float = checkpoint.scale[distance]
        self._goal_np = np.array(as_numpy(checkpoint.goal_embedding), dtype=np.float32)
        self.embedding_size: int = int(self._goal_np.shape[0])
        self._squared = distance == "squared"
        self._negative_inverse_scale = -1.0 / self.scale
        self._box_shape_tail = (self.num_nodes, 4)
        self.device = _device(device)
        self._prepare_forwards()

    # Closures and BLAS handles do not pickle: copies (copy.deepcopy, a vector env's
    # get_attr) carry the weights and rebuild them.
    _UNPICKLED = ("_numpy_forward", "_frame_forward", "_boxes_forward", "_torch_forward", "_blas")

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in self._UNPICKLED}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._prepare_forwards()

    def _prepare_forwards(self) -> None:
        # numpy at every CPU batch size: cheaper than torch's per-call cost at RL batch
        # sizes and no slower for whole videos (bench/bench_wrapper.py compares the two).
        self._numpy_forward = self.encoder.numpy_forward()
        # One frame with every node visible (an RL step) has a kernel of its own where the
        # encoder has one: features and encoder in half the numpy calls.
        self._frame_forward = self.encoder.frame_forward() if self.device == "cpu" else None
        # Likewise for batches with every node visible: features and encoder fused in reused buffers.
        self._boxes_forward = self.encoder.boxes_forward() if self.device == "cpu" else None
        # The BLAS libraries themselves, not threadpoolctl's limit(): its context costs
        # several times what setting a library's thread count does.
        self._blas = ThreadpoolController().select(user_api="blas").lib_controllers
        self._torch_forward = None if self.device == "cpu" else _torch_forward(self.encoder, self.device)

    @classmethod
    def load(cls, path: str | os.PathLike, device="cpu", distance: str | None = None) -> "LearnedReward":
        """Load a checkpoint written by training (see :mod:`reward_models.checkpoint`)."""
        device = _device(device)  # before reading the file: a wrong device is the first thing said
        return cls(load_checkpoint(path), distance=distance, device=device)

    @property
    def metadata(self) -> dict:
        return self.checkpoint.metadata()

    def _checked(self, boxes, mask) -> tuple[np.ndarray, np.ndarray | None]:
        """The boxes as C-ordered float32 and the mask, ``None`` where every node is
        visible, once both are checked."""
        boxes = np.asarray(boxes)
        if boxes.dtype.kind not in "fiu":  # bool, complex, None, text: nothing a cast would make right
            raise ValueError(f"boxes must be real numbers (normalised x1, y1, x2, y2), got dtype {boxes.dtype}")
        # C order: features keep their boxes' memory order, and a batch in another (a
        # video's nodes reordered, say) takes other BLAS kernels that round differently.
        boxes = np.ascontiguousarray(boxes, dtype=np.float32)
        if boxes.ndim != 3 or boxes.shape[1:] != self._box_shape_tail:
            raise ValueError(
                f"boxes must have shape (B, {self.num_nodes}, 4) for nodes {list(self.node_names)}, got {boxes.shape}"
            )
        if mask is not None:
            mask = np.asarray(mask)
            if mask.shape != boxes.shape[:2]:
                raise ValueError(f"mask must have shape {boxes.shape[:2]} (B, N), got {mask.shape}")
            if mask.dtype != np.bool_:
                raise ValueError(f"mask must be a boolean array, got dtype {mask.dtype}")
        # An RL step's one frame is checked on Python floats (numpy's per-call cost is
        # most of these few numbers' price); anything else, or a frame that fails, by numpy.
        if len(boxes) == 1:
            visible = None if mask is None else mask[0].tolist()
            if not _frame_is_valid(boxes[0].tolist(), visible):
                self._check_boxes(boxes, mask)
            return boxes, None if visible is None or all(visible) else mask
        self._check_boxes(boxes, mask)
        return boxes, None if mask is None or mask.all() else mask

    def _check_boxes(self, boxes: np.ndarray, mask: np.ndarray | None) -> None:
        """Raise a ValueError naming what is wrong with a batch of boxes, if anything is."""
        # min and max propagate NaN, so these two reductions also catch NaN and infinity.
        if boxes.size and not (BOX_RANGE[0] <= boxes.min() and boxes.max() <= BOX_RANGE[1]):
            if not np.isfinite(boxes).all():
                raise ValueError("boxes contain NaN or infinity (or numbers beyond float32's range)")
            raise ValueError(
                f"boxes must be normalised image coordinates in [0, 1] (x0, y0, x1, y1 divided by the image size; "
                f"{BOX_RANGE[0]:g} to {BOX_RANGE[1]:g} is accepted, for shifted or clipped boxes); "
                f"got values from {boxes.min():.4g} to {boxes.max():.4g}"
            )
        # One comparison for the whole batch; which box is wrong only once one is.
        if boxes.size and (boxes[..., 2:] < boxes[..., :2]).any():
            inverted = (boxes[..., 2:] < boxes[..., :2]).any(-1)
            if mask is not None:
                inverted &= mask
            if inverted.any():
                frame, node = np.argwhere(inverted)[0]
                raise ValueError(
                    f"box of visible node {self.node_names[node]!r} in frame {frame} has x2 < x1 or y2 < y1: "
                    f"{boxes[frame, node].tolist()} (boxes are corners (x1, y1, x2, y2), not (x, y, width, height))"
                )

    def embed(self, boxes: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Embeddings ``(B, embedding_size)`` float32 of a batch of frames."""
        embeddings = self._embed(boxes, mask)
        # Finite weights can still overflow (predict checks its rewards instead, which costs less).
        if not math.isfinite(embeddings.sum(dtype=np.float64)):
            raise NonFiniteError("the embedding is not finite for finite boxes: the encoder's activations overflow "
                                 "float32 (check the checkpoint's weights)")
        return embeddings

    def _embed(self, boxes: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
        boxes, mask = self._checked(boxes, mask)
        if len(boxes) == 1 and mask is None and self._frame_forward is not None:
            return self._frame_forward(boxes[0])[None]
        if len(boxes) == 0:
            return np.zeros((0, self.embedding_size), np.float32)
        if self._torch_forward is not None:
            return self._torch_forward(graph_features(boxes, mask), mask)
        if mask is None and self._boxes_forward is not None:
            forward, inputs = self._boxes_forward, (boxes,)
        else:
            forward, inputs = self._numpy_forward, (graph_features(boxes, mask), mask)
        if len(boxes) == 1:  # one frame's products are below BLAS's threading threshold
            return forward(*inputs)
        # numpy's BLAS is held to one thread: at RL batch sizes its worker threads, woken
        # between env steps, cost more than the products, and on a busy machine they lose
        # more than they win for whole videos too.
        with _BLAS_LOCK:
            threads = [blas.get_num_threads() for blas in self._blas]
            for blas in self._blas:
                blas.set_num_threads(1)
            try:
                return forward(*inputs)
            finally:
                for blas, count in zip(self._blas, threads):
                    blas.set_num_threads(count)

    def predict(self, boxes: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Rewards ``(B,)`` float32 for boxes ``(B, N, 4)`` and visibility ``mask`` ``(B, N)`` or None."""
        # The distance is numpy's at every batch size, so that rewards_from_embeddings(embed(...)) is predict(...).
        rewards = self._numpy_rewards(self._embed(boxes, mask), self._squared, self._negative_inverse_scale)
        return _finite(rewards, "boxes")

    def _numpy_rewards(self, embeddings: np.ndarray, squared: bool, negative_inverse_scale: float) -> np.ndarray:
        if len(embeddings) == 1:  # an RL step: numpy scalars after the sum, and a batch's rounding
            distance = np.square(embeddings[0] - self._goal_np).sum()
            # The scale as float32 first, as a float32 array's product takes it (numpy 1 would
            # multiply two scalars in float64).
            scale = np.float32(negative_inverse_scale)
            return np.array([(distance if squared else np.sqrt(distance)) * scale], np.float32)
        # In place after the first (fresh) difference: each step's temporary costs more than its arithmetic.
        offsets = np.subtract(embeddings, self._goal_np)
        distances = np.add.reduce(np.square(offsets, out=offsets), axis=1)
        if not squared:
            np.sqrt(distances, out=distances)
        return np.multiply(distances, np.float32(negative_inverse_scale), out=distances)

    def rewards_from_embeddings(self, embeddings: np.ndarray, distance: str | None = None) -> np.ndarray:
        """The reward of precomputed embeddings ``(B, E)``, in either distance form: for
        :meth:`embed`'s output, what :meth:`predict` gives, bit for bit."""
        distance = distance or self.distance
        if distance not in DISTANCES:
            raise ValueError(f"distance must be one of {DISTANCES}, got {distance!r}")
        embeddings = np.asarray(embeddings, dtype=np.float32)
        if embeddings.ndim != 2 or embeddings.shape[1] != self.embedding_size:
            raise ValueError(f"embeddings must have shape (B, {self.embedding_size}), got {embeddings.shape}")
        if not np.isfinite(embeddings).all():
            raise ValueError("embeddings contain NaN or infinity")
        return _finite(self._numpy_rewards(embeddings, distance == "squared", -1.0 / self.checkpoint.scale[distance]),
                       "embeddings")

    def predict_video(self, video: BoxVideo) -> np.ndarray:
        """Rewards ``(T,)`` along a video whose nodes match (reordered by name if needed)."""
        video = video.select_nodes(self.node_names)
        return self.predict(video.boxes, video.mask)

    def __repr__(self) -> str:
        model = self.encoder.name
        return f"LearnedReward(model={model!r}, node_names={self.node_names}, distance={self.distance!r})"


def _device(device) -> str | object:
    """``"cpu"`` (numpy inference, no torch), or the torch device ``device`` names, checked."""
    if str(device) == "cpu":  # "cpu" or torch.device("cpu")
        return "cpu"
    with needs_extra(f"a learned reward on device {str(device)!r} (torch inference)"):
        from reward_models.models import checked_device
    device = checked_device(device)
    return "cpu" if device.type == "cpu" else device


def _torch_forward(encoder, device):
    """The encoder as a torch module on ``device``, as a function of numpy features and mask."""
    import torch

    from reward_models.models import build_encoder

    with torch.device(device):
        module = build_encoder(**encoder.config())
    module.load_state_dict({k: torch.from_numpy(v) for k, v in encoder.state_dict().items()})
    forward = module.eval().frozen_forward()

    def run(features: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
        mask_t = None if mask is None else torch.from_numpy(mask).to(device)
        with torch.inference_mode():
            return forward(torch.from_numpy(features).to(device), mask_t).cpu().numpy()

    return run
