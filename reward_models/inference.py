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
the numpy calls.
"""

from __future__ import annotations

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
            first=np.concatenate([first_w.T, [first_b]]).astype(np.float32),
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

    def frame_forward(self) -> Callable[[np.ndarray], np.ndarray] | None:
        """The embedding ``(E,)`` of one frame's boxes ``(N, 4)`` float32 with every node
        visible: the features of :mod:`reward_models.features` and :meth:`forward` in
        about half the numpy calls, for an RL step. ``None`` for the MLP encoder.

        Its first layer's bias is a weight row too, met by a column of ones, and the
        centre distances are taken between doubled centres (box corner sums) with their
        weights halved: the same float32 products, as scaling by 2 is exact (barring
        subnormal numbers).
        """
        if self.name != "interaction":
            return None
        w, nodes, h = self._regrouped(), self.num_nodes, self.hidden_size
        first_w = w.first.copy()
        first_w[4 : 4 + nodes] *= np.float32(0.5)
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

    def __repr__(self) -> str:
        return f"NumpyEncoder({self.config()})"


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
