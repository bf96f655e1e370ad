"""The frame encoders' architecture and their numpy inference (no torch).

:func:`layer_sizes` is the one description of each architecture: the torch modules of
:mod:`reward_models.models` build their layers from it, and checkpoint loading compares
a file's tensors with :func:`weight_shapes` before reading any of them.

:class:`NumpyEncoder` is an encoder's configuration plus its float32 weights as numpy
arrays, under the torch state dict's names. Its :meth:`~NumpyEncoder.forward` computes
what the torch module's forward does, on numpy arrays: at the batch sizes of an RL step
torch's per-operation dispatch costs several times the arithmetic, numpy's a fraction
of it, and a reward needs no torch installed. The interaction encoder also has
:meth:`~NumpyEncoder.frame_forward`, one frame's boxes to its embedding in about half
the numpy calls, and :meth:`~NumpyEncoder.boxes_forward`, a batch's boxes to their
embeddings with features and encoder fused in reused buffers.
"""

from __future__ import annotations

import threading
from typing import Callable, Mapping, NamedTuple

import numpy as np

from reward_models.features import feature_size

MODEL_NAMES = ("interaction", "mlp")
NumpyForward = Callable[[np.ndarray, "np.ndarray | None"], np.ndarray]


def layer_sizes(name: str, num_nodes: int, hidden_size: int, embedding_size: int) -> dict[str, tuple[int, ...]]:
    """Each MLP of the encoder ``name`` as its layer widths, input first.

    An MLP of widths ``(a, b, c)`` is ``Linear(a, b), ReLU, Linear(b, c)``, its weights
    named ``<mlp>.0.weight``, ``<mlp>.0.bias``, ``<mlp>.2.weight``, ... as in torch.
    """
    if name not in MODEL_NAMES:
        raise ValueError(f"unknown encoder {name!r}; choose one of {sorted(MODEL_NAMES)}")
    for key, value in (("num_nodes", num_nodes), ("hidden_size", hidden_size), ("embedding_size", embedding_size)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{key} must be a positive integer, got {value!r}")
    size, h, e = feature_size(num_nodes), hidden_size, embedding_size
    if name == "interaction":
        # phi_s, phi_in on the pair (o_i, o_j), phi_agg: the paper's Eq. 1-2.
        return {"phi_self": (size, h, e), "phi_interaction": (2 * size, h, e), "phi_aggregate": (e, h, e)}
    return {"net": (num_nodes * size, h, h, e)}


def weight_shapes(name: str, num_nodes: int, hidden_size: int, embedding_size: int) -> dict[str, tuple[int, ...]]:
    """The encoder's state dict as ``{name: shape}`` (all float32)."""
    shapes = {}
    for mlp, widths in layer_sizes(name, num_nodes, hidden_size, embedding_size).items():
        for layer, (width_in, width_out) in enumerate(zip(widths[:-1], widths[1:])):
            shapes[f"{mlp}.{2 * layer}.weight"] = (width_out, width_in)
            shapes[f"{mlp}.{2 * layer}.bias"] = (width_out,)
    return shapes


class _Weights(NamedTuple):
    """The interaction encoder's weights regrouped for numpy inference (see ``_regrouped``)."""

    first: np.ndarray  # (F + 1, 3H): phi_s layer 1, phi_in layer 1 for o_i, for o_j; the bias as the last row
    second_then_agg: np.ndarray  # (2H + 2, H): second layers, then phi_agg layer 1; rows for 1 and partner count
    out: np.ndarray  # (H, E): phi_agg layer 2
    mean_out: np.ndarray  # out / N: applied to the sum over nodes, it gives the mean
    out_bias: np.ndarray
    off_diagonal: np.ndarray  # (N, N): 1 for pairs i != j


def _aggregate_input(rows: int, hidden_size: int) -> np.ndarray:
    """Zeros for phi_agg's input rows, ``(relu(phi_s layer 1), summed relu(phi_in layer 1),
    1, partner count)``, padded to a multiple of 4 rows: OpenBLAS's sgemm takes a slow
    edge kernel for the remainder."""
    return np.zeros((rows + (-rows) % 4, 2 * hidden_size + 2), np.float32)


class _Zeros:
    """Read-only float32 zeros shaped like a given array, for a ReLU as ``np.maximum(x,
    zeros)``: numpy's maximum against a scalar takes a much slower loop than against an
    array, with the same results."""

    def __init__(self) -> None:
        self._flat = _read_only_zeros(0)

    def like(self, array: np.ndarray) -> np.ndarray:
        flat = self._flat  # once: another thread may replace it meanwhile
        if flat.size < array.size:
            # A new buffer, never one grown in place: a thread holding the old one still reads zeros.
            flat = self._flat = _read_only_zeros(array.size)
        return flat[: array.size].reshape(array.shape)


def _read_only_zeros(*shape: int) -> np.ndarray:
    zeros = np.zeros(shape, np.float32)
    zeros.flags.writeable = False
    return zeros


class NumpyEncoder:
    """An encoder's configuration and float32 weights, with numpy forward passes.

    ``config`` is ``{"name", "num_nodes", "hidden_size", "embedding_size"}`` (what a
    checkpoint's metadata and the torch module's ``config()`` hold); ``weights`` are
    checked against :func:`weight_shapes` (a ValueError names what differs).
    """

    def __init__(self, config: Mapping, weights: Mapping[str, np.ndarray]):
        self.name: str = config["name"]
        self.num_nodes: int = config["num_nodes"]
        self.hidden_size: int = config["hidden_size"]
        self.embedding_size: int = config["embedding_size"]
        expected = weight_shapes(self.name, self.num_nodes, self.hidden_size, self.embedding_size)
        self.feature_size = feature_size(self.num_nodes)
        problems = [f"missing {sorted(set(expected) - set(weights))}"] if set(expected) - set(weights) else []
        if set(weights) - set(expected):
            problems.append(f"unexpected {sorted(set(weights) - set(expected))}")
        problems += [f"{k}: shape {tuple(np.shape(weights[k]))} vs {expected[k]}" for k in sorted(expected)
                     if k in weights and tuple(np.shape(weights[k])) != expected[k]]
        if problems:
            raise ValueError(f"weights do not fit the {self.name!r} encoder {dict(config)}: " + "; ".join(problems))
        self.weights = {k: np.array(weights[k], dtype=np.float32, order="C") for k in expected}
        self._forward: NumpyForward | None = None

    def config(self) -> dict:
        return {"name": self.name, "num_nodes": self.num_nodes, "hidden_size": self.hidden_size,
                "embedding_size": self.embedding_size}

    def state_dict(self) -> dict[str, np.ndarray]:
        return dict(self.weights)

    # The forward closures do not pickle: copies carry the weights and rebuild them.
    def __getstate__(self) -> dict:
        return dict(self.__dict__, _forward=None)

    def forward(self, features: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Embeddings ``(B, E)`` float32 of features ``(B, N, 4 + N)`` float32 and ``mask`` ``(B, N)`` or None."""
        if self._forward is None:
            self._forward = self.numpy_forward()
        return self._forward(features, mask)

    def numpy_forward(self) -> NumpyForward:
        """:meth:`forward` as a closure over the regrouped weights."""
        if self.name == "mlp":
            return self._mlp_forward()
        return self._interaction_forward()

    def _mlp_forward(self) -> NumpyForward:
        w = self.weights
        layers = [(w[f"net.{i}.weight"].T.copy(), w[f"net.{i}.bias"]) for i in (0, 2, 4)]
        zeros = _Zeros()

        def forward(features: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
            # Masked nodes already have all-zero features (see reward_models.features).
            x = features.reshape(len(features), -1)
            for i, (weight, bias) in enumerate(layers):
                x = x @ weight + bias
                if i < len(layers) - 1:
                    x = np.maximum(x, zeros.like(x), out=x)
            return x

        return forward

    def _regrouped(self) -> _Weights:
        """The interaction encoder's layers regrouped so a forward pass needs few numpy calls.

        phi_in's first layer on the concatenation (o_i, o_j) is W_i o_i + W_j o_j + b, so
        it is applied per node and broadcast over pairs, sharing one product with phi_s's
        first layer. The second layers are linear, so the sum over partners j is taken
        before them (phi_in's bias then counts once per partner), and phi_agg's first
        layer directly follows them: the three are one product. phi_agg's second layer is
        linear, so the mean over nodes is taken before it (as a sum, its 1/N folded into
        the weights). Biases are extra weight rows, met by input columns of ones (and of
        partner counts). The regrouped products are formed in float64 and rounded once.
        """
        w, size = self.weights, self.feature_size
        s1w, s1b, s2w, s2b = (w[f"phi_self.{k}"] for k in ("0.weight", "0.bias", "2.weight", "2.bias"))
        i1w, i1b, i2w, i2b = (w[f"phi_interaction.{k}"] for k in ("0.weight", "0.bias", "2.weight", "2.bias"))
        a1w, a1b, a2w, a2b = (w[f"phi_aggregate.{k}"].astype(np.float64)
                              for k in ("0.weight", "0.bias", "2.weight", "2.bias"))
        first_w = np.concatenate([s1w, i1w[:, :size], i1w[:, size:]])
        first_b = np.concatenate([s1b, i1b, np.zeros_like(i1b)])
        second_w = np.concatenate([s2w, i2w], axis=1).astype(np.float64)
        self_b, pair_b = s2b.astype(np.float64), i2b.astype(np.float64)
        second_then_agg = np.concatenate([second_w.T @ a1w.T, [self_b @ a1w.T + a1b], [pair_b @ a1w.T]])
        out_w = a2w.T
        return _Weights(
            # C order: the concatenation of a transpose is column-major, a slower product.
            first=np.ascontiguousarray(np.concatenate([first_w.T, [first_b]]), np.float32),
            second_then_agg=second_then_agg.astype(np.float32),
            out=out_w.astype(np.float32),
            mean_out=(out_w / self.num_nodes).astype(np.float32),  # ndarray.mean costs more than the last layer
            out_bias=a2b.astype(np.float32),
            off_diagonal=(1.0 - np.eye(self.num_nodes)).astype(np.float32),
        )

    def _interaction_forward(self) -> NumpyForward:
        w, h = self._regrouped(), self.hidden_size
        first_w, first_b = w.first[:-1], w.first[-1]
        off_diagonal = w.off_diagonal[None, :, None, :]  # (1, i, 1, j)
        zeros = _Zeros()

        def forward(features: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
            batch, nodes, size = features.shape
            # Per-node layers as one 2-D product each (one BLAS call, not one per frame).
            first = features.reshape(-1, size) @ first_w
            first += first_b
            first = first.reshape(batch, nodes, -1)
            hidden_pairs = first[:, :, None, h : 2 * h] + first[:, None, :, 2 * h :]  # (B, i, j, H)
            np.maximum(hidden_pairs, zeros.like(hidden_pairs), out=hidden_pairs)
            hidden = _aggregate_input(batch * nodes, h)
            node_rows = hidden[: batch * nodes].reshape(batch, nodes, 1, -1)
            np.maximum(first[:, :, None, :h], zeros.like(node_rows[..., :h]), out=node_rows[..., :h])
            if mask is None:
                np.matmul(off_diagonal, hidden_pairs, out=node_rows[..., h : 2 * h])  # sum over partners j
                node_rows[..., 2 * h :] = (1.0, nodes - 1)
            else:
                visible = mask.astype(np.float32)
                partner_weight = off_diagonal * visible[:, None, None, :]  # (B, i, 1, j)
                np.matmul(partner_weight, hidden_pairs, out=node_rows[..., h : 2 * h])
                node_rows[..., 2 * h] = 1.0
                partner_weight.sum(-1, out=node_rows[..., 2 * h + 1])
            aggregate_hidden = (hidden @ w.second_then_agg)[: batch * nodes]
            np.maximum(aggregate_hidden, zeros.like(aggregate_hidden), out=aggregate_hidden)
            aggregate_hidden = aggregate_hidden.reshape(batch, nodes, -1)
            if mask is None:
                return aggregate_hidden.sum(1) @ w.mean_out + w.out_bias
            count = visible.sum(1, keepdims=True)
            pooled = (aggregate_hidden * visible[..., None]).sum(1) / np.maximum(count, 1.0)
            return pooled @ w.out + (count > 0) * w.out_bias  # no visible node: a zero embedding, as torch's

        return forward

    def _first_with_bias(self, w: _Weights) -> np.ndarray:
        """The first layer's weights for input rows ``(box, distances between doubled
        centres, 1)``: the bias as the last row, distance rows halved (exact, as scaling
        by 2 is, barring subnormal numbers)."""
        first_w = w.first.copy()
        first_w[4 : 4 + self.num_nodes] *= np.float32(0.5)
        return first_w

    def frame_forward(self) -> Callable[[np.ndarray], np.ndarray] | None:
        """The embedding ``(E,)`` of one frame's boxes ``(N, 4)`` float32 with every node
        visible: the features of :mod:`reward_models.features` and :meth:`forward` in
        about half the numpy calls, for an RL step. ``None`` for the MLP encoder.

        Its first layer's bias is a weight row too, met by a column of ones, and the
        centre distances are taken between doubled centres (box corner sums) with their
        weights halved.
        """
        if self.name != "interaction":
            return None
        w, nodes, h = self._regrouped(), self.num_nodes, self.hidden_size
        first_w = self._first_with_bias(w)
        ones = np.ones((nodes, 1), np.float32)
        off_diagonal = w.off_diagonal[:, None, :]  # (i, 1, j)
        input_template = _aggregate_input(nodes, h)
        input_template[:nodes, 2 * h :] = (1.0, nodes - 1)
        zero_pairs, zero_nodes = _read_only_zeros(nodes, nodes, h), _read_only_zeros(nodes, h)

        def frame_forward(boxes: np.ndarray) -> np.ndarray:
            corner_sums = boxes[:, :2] + boxes[:, 2:]
            offsets = corner_sums[:, None] - corner_sums[None]
            features = np.concatenate((boxes, np.hypot(offsets[..., 0], offsets[..., 1]), ones), axis=1)
            first = features @ first_w
            hidden_pairs = first[:, None, h : 2 * h] + first[None, :, 2 * h :]  # (i, j, H)
            np.maximum(hidden_pairs, zero_pairs, out=hidden_pairs)
            hidden = input_template.copy()
            np.maximum(first[:, :h], zero_nodes, out=hidden[:nodes, :h])
            np.matmul(off_diagonal, hidden_pairs, out=hidden[:nodes, None, h : 2 * h])  # sum over partners j
            aggregate_hidden = (hidden @ w.second_then_agg)[:nodes]
            np.maximum(aggregate_hidden, zero_nodes, out=aggregate_hidden)
            return aggregate_hidden.sum(0) @ w.mean_out + w.out_bias

        return frame_forward

    def boxes_forward(self) -> Callable[[np.ndarray], np.ndarray] | None:
        """The embeddings ``(B, E)`` of boxes ``(B, N, 4)`` float32 (C order) with every
        node visible: the features of :mod:`reward_models.features` and :meth:`forward`
        fused, for a vector env's step or a video. ``None`` for the MLP encoder.

        Features are written straight into the first product's input, biases are weight
        rows met by constant input columns (as in :meth:`frame_forward`), and every
        intermediate lives in buffers reused across calls: numpy's per-call cost, not
        the arithmetic, is most of a small batch's price. The buffers are per thread
        (a ``threading.local``), so concurrent calls never share one; batches above
        ``_CHUNK_FRAMES`` frames go through in chunks, which bounds them.
        """
        if self.name != "interaction":
            return None
        w, nodes, h = self._regrouped(), self.num_nodes, self.hidden_size
        first_w = self._first_with_bias(w)
        second_w = w.second_then_agg
        out_w = np.ascontiguousarray(np.concatenate([w.mean_out, w.out_bias[None]]))  # (H + 1, E): the bias last
        off_diagonal = w.off_diagonal[None, :, None, :]  # (1, i, 1, j)
        local = threading.local()
        embedding_size = self.embedding_size

        def views(frames: int) -> tuple:
            scratch = getattr(local, "scratch", None)
            if scratch is None or scratch.frames < frames:
                scratch = local.scratch = _Scratch(frames, nodes, h)
            found = scratch.views.get(frames)
            if found is None:
                found = scratch.views[frames] = scratch.views_for(frames)
            return found

        def encode(boxes: np.ndarray, embeddings: np.ndarray) -> None:
            (box_columns, box_lows, box_highs, corner_sums, centres_i, centres_j, offsets, offsets_x, offsets_y,
             distance_columns, inputs, first, first_self, first_i, first_j, pairs, zero_pairs, self_columns,
             zero_self, partner_columns, hidden, aggregate, aggregate_rows, zero_aggregate, aggregate_nodes,
             pooled_columns, pooled) = views(len(boxes))
            # Node features into the first product's input: boxes, then distances between doubled centres.
            np.copyto(box_columns, boxes)
            np.add(box_lows, box_highs, out=corner_sums)
            np.subtract(centres_i, centres_j, out=offsets)
            np.hypot(offsets_x, offsets_y, out=distance_columns)
            np.matmul(inputs, first_w, out=first)
            np.add(first_i, first_j, out=pairs)  # (B, i, j, H): phi_in's first layer on each pair
            np.maximum(pairs, zero_pairs, out=pairs)
            np.maximum(first_self, zero_self, out=self_columns)
            np.matmul(off_diagonal, pairs, out=partner_columns)  # sum over partners j
            np.matmul(hidden, second_w, out=aggregate)
            np.maximum(aggregate_rows, zero_aggregate, out=aggregate_rows)
            np.add.reduce(aggregate_nodes, axis=1, out=pooled_columns)  # sum over nodes
            np.matmul(pooled, out_w, out=embeddings)

        def boxes_forward(boxes: np.ndarray) -> np.ndarray:
            embeddings = np.empty((len(boxes), embedding_size), np.float32)
            if len(boxes) <= _CHUNK_FRAMES:
                encode(boxes, embeddings)
            else:
                for start in range(0, len(boxes), _CHUNK_FRAMES):
                    encode(boxes[start : start + _CHUNK_FRAMES], embeddings[start : start + _CHUNK_FRAMES])
            return embeddings

        return boxes_forward

    def product_shapes(self, frames: int) -> list[tuple[tuple[int, ...], tuple[int, ...]]]:
        """The operand shapes ``(left, right)`` of the matrix products the interaction
        encoder's kernels compute for ``frames`` frames with every node visible
        (:meth:`frame_forward` for one, :meth:`boxes_forward` for more, in chunks of at
        most ``_CHUNK_FRAMES``): the arithmetic a benchmark's floor is made of."""
        if self.name != "interaction":
            raise ValueError("product_shapes describes the interaction encoder's kernels")
        nodes, size, h, e = self.num_nodes, self.feature_size, self.hidden_size, self.embedding_size
        shapes = []
        for start in range(0, frames, _CHUNK_FRAMES):
            batch = min(_CHUNK_FRAMES, frames - start)
            rows = batch * nodes
            pooled = [((h,), (h, e))] if frames == 1 else [((batch, h + 1), (h + 1, e))]
            shapes += [((rows, size + 1), (size + 1, 3 * h)),  # first layers, the bias a weight row
                       ((1, nodes, 1, nodes), (batch, nodes, nodes, h)),  # sum over partners
                       ((rows + (-rows) % 4, 2 * h + 2), (2 * h + 2, h)),  # second layers and phi_agg's first
                       *pooled]  # phi_agg's second layer on the sum over nodes
        return shapes

    def __repr__(self) -> str:
        return f"NumpyEncoder({self.config()})"


# The boxes kernel's largest chunk: its buffers stay a few MB per thread for any batch.
_CHUNK_FRAMES = 128


class _Scratch:
    """One thread's buffers for :meth:`NumpyEncoder.boxes_forward`, for up to ``frames``
    frames (a power of two from 8, so that row counts are multiples of 4: see
    :func:`_aggregate_input`), and their views for each batch size met so far."""

    def __init__(self, frames: int, nodes: int, hidden: int):
        frames = min(_CHUNK_FRAMES, max(8, 1 << (frames - 1).bit_length()))
        rows, size = frames * nodes, 4 + nodes
        self.frames, self.nodes, self.hidden_size = frames, nodes, hidden
        self.inputs = np.empty((rows, size + 1), np.float32)
        self.inputs[:, size] = 1.0  # meets the first layer's bias row
        self.corner_sums = np.empty((frames, nodes, 2), np.float32)
        self.offsets = np.empty((frames, nodes, nodes, 2), np.float32)
        self.first = np.empty((rows, 3 * hidden), np.float32)
        self.pairs = np.empty((frames, nodes, nodes, hidden), np.float32)
        self.hidden = np.zeros((rows, 2 * hidden + 2), np.float32)
        self.hidden[:, 2 * hidden :] = (1.0, nodes - 1)  # meet the bias rows of the second layers and phi_agg's
        self.aggregate = np.empty((rows, hidden), np.float32)
        self.pooled = np.empty((frames, hidden + 1), np.float32)
        self.pooled[:, hidden] = 1.0  # meets the last layer's bias row
        self.zero_pairs = _read_only_zeros(frames, nodes, nodes, hidden)
        self.zero_nodes = _read_only_zeros(rows, hidden)
        self.views: dict[int, tuple] = {}

    def views_for(self, frames: int) -> tuple:
        """The buffers' views for a batch of ``frames`` frames, in the kernel's order."""
        nodes, h = self.nodes, self.hidden_size
        rows = frames * nodes
        padded = rows + (-rows) % 4
        node_inputs = self.inputs[:rows].reshape(frames, nodes, -1)
        corner_sums, offsets = self.corner_sums[:frames], self.offsets[:frames]
        first_nodes = self.first[:rows].reshape(frames, nodes, -1)
        node_hidden = self.hidden[:rows].reshape(frames, nodes, 1, -1)
        aggregate = self.aggregate[:padded]
        return (
            node_inputs[..., :4], node_inputs[..., :2], node_inputs[..., 2:4], corner_sums,
            corner_sums[:, :, None], corner_sums[:, None], offsets, offsets[..., 0], offsets[..., 1],
            node_inputs[..., 4 : 4 + nodes], self.inputs[:rows], self.first[:rows],
            first_nodes[:, :, None, :h], first_nodes[:, :, None, h : 2 * h], first_nodes[:, None, :, 2 * h :],
            self.pairs[:frames], self.zero_pairs[:frames], node_hidden[..., :h],
            self.zero_nodes[:rows].reshape(frames, nodes, 1, h), node_hidden[..., h : 2 * h], self.hidden[:padded],
            aggregate, aggregate[:rows], self.zero_nodes[:rows], aggregate[:rows].reshape(frames, nodes, h),
            self.pooled[:frames, :h], self.pooled[:frames],
        )


def as_numpy(value) -> np.ndarray:
    """A torch tensor (detached, on the CPU) or array-like as a numpy array, without importing torch."""
    if hasattr(value, "detach"):
        value = value.detach().cpu().numpy()
    return np.asarray(value)


def numpy_encoder(encoder) -> NumpyEncoder:
    """``encoder`` (a :class:`NumpyEncoder`, or a torch encoder of :mod:`reward_models.models`)
    as a :class:`NumpyEncoder` with a copy of its current weights."""
    if isinstance(encoder, NumpyEncoder):
        return encoder
    return NumpyEncoder(encoder.config(), {k: as_numpy(v) for k, v in encoder.state_dict().items()})
