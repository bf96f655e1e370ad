"""Frame encoders: a graph of N nodes with ``4 + N`` features each -> one embedding.

``SpatialInteractionEncoder`` is the paper's Eq. 1-2 (an interaction network over the
fully connected graph)::

    f_s(o_i)  = phi_s(o_i)
    f_in(o_i) = sum over visible j != i of phi_in((o_i, o_j))
    f_o(o_i)  = phi_agg(f_s(o_i) + f_in(o_i))
    psi(I)    = mean over visible i of f_o(o_i)

Every phi is a two-layer MLP (Linear, ReLU, Linear): the paper's "2 layers followed by a
ReLU activation" read as a ReLU between the two layers, since one after phi_agg would
confine every embedding to the non-negative orthant. One module serves any number
of nodes, and a node mask removes undetected nodes from the sums and the mean. (The
original release hard-coded 3 or 4 nodes, fed one node's self MLP another node's
features and had no 2-node model.) Permuting the nodes of the input features
leaves the embedding unchanged.

``MLPEncoder`` is the paper's ablation: all node features concatenated into one
vector, three-layer MLP. It depends on node order by construction.

Both take ``features`` ``(B, N, 4 + N)`` float32 and ``mask`` ``(B, N)`` bool or
``None`` and return ``(B, embedding_size)``; ``frozen_forward()`` gives the same
function for inference with constants precomputed, and ``numpy_forward()`` the same
again on numpy arrays: at the batch sizes of an RL step, torch's per-operation
dispatch costs several times the arithmetic, numpy's a fraction of it. The
interaction encoder also has ``numpy_frame_forward()``, one frame's boxes to its
embedding in about half the numpy calls, for an RL step. :func:`build_encoder` makes
one by name.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np
import torch
from torch import nn

from reward_models.features import feature_size

NumpyForward = Callable[[np.ndarray, "np.ndarray | None"], np.ndarray]


def _numpy(tensor: torch.Tensor) -> np.ndarray:
    return tensor.detach().cpu().numpy().astype(np.float32).copy()


class FusedWeights(NamedTuple):
    """SpatialInteractionEncoder's weights regrouped for its forward pass (see ``fused_weights``)."""

    first_weight: torch.Tensor  # (3H, F): phi_s layer 1, phi_in layer 1 for o_i, for o_j
    first_bias: torch.Tensor
    second_weight: torch.Tensor  # (E, 2H): phi_s layer 2 | phi_in layer 2
    self_bias: torch.Tensor
    interaction_bias: torch.Tensor
    all_visible_bias: torch.Tensor  # self_bias + (N - 1) * interaction_bias
    aggregate_weights: tuple[torch.Tensor, ...]  # phi_agg: weight 1, bias 1, weight 2, bias 2


class NumpyWeights(NamedTuple):
    """SpatialInteractionEncoder's weights regrouped for numpy inference (see ``numpy_weights``)."""

    first: np.ndarray  # (F + 1, 3H): as FusedWeights.first_weight, transposed; its bias as the last row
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


def two_layer_mlp(in_size: int, hidden_size: int, out_size: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(in_size, hidden_size), nn.ReLU(), nn.Linear(hidden_size, out_size))


class SpatialInteractionEncoder(nn.Module):
    """Interaction-network encoder of the paper's Eq. 1-2 for graphs of ``num_nodes`` nodes."""

    def __init__(self, num_nodes: int, hidden_size: int = 128, embedding_size: int = 128):
        super().__init__()
        if num_nodes < 1:
            raise ValueError(f"num_nodes must be >= 1, got {num_nodes}")
        self.num_nodes = num_nodes
        self.feature_size = feature_size(num_nodes)
        self.hidden_size = hidden_size
        self.embedding_size = embedding_size
        self.phi_self = two_layer_mlp(self.feature_size, hidden_size, embedding_size)
        self.phi_interaction = two_layer_mlp(2 * self.feature_size, hidden_size, embedding_size)
        self.phi_aggregate = two_layer_mlp(embedding_size, hidden_size, embedding_size)
        self.register_buffer("off_diagonal", 1.0 - torch.eye(num_nodes), persistent=False)

    def fused_weights(self) -> FusedWeights:
        """The layers regrouped so a forward pass needs few, larger matrix products.

        phi_in's first layer on the concatenation (o_i, o_j) is W_i o_i + W_j o_j + b,
        so it is applied per node and broadcast over pairs instead of building the
        N^2 concatenated inputs; it shares one product with phi_s's first layer. The
        second layers are linear, so the sum over partners j is taken before them
        (phi_in's bias then counts once per partner) and phi_s's and phi_in's second
        layers become one product. Training recomputes this every step;
        :meth:`frozen_forward` computes it once.
        """
        size = self.feature_size
        s1, s2 = self.phi_self[0], self.phi_self[2]
        i1, i2 = self.phi_interaction[0], self.phi_interaction[2]
        a1, a2 = self.phi_aggregate[0], self.phi_aggregate[2]
        return FusedWeights(
            first_weight=torch.cat([s1.weight, i1.weight[:, :size], i1.weight[:, size:]]),
            first_bias=torch.cat([s1.bias, i1.bias, torch.zeros_like(i1.bias)]),
            second_weight=torch.cat([s2.weight, i2.weight], dim=1),
            self_bias=s2.bias,
            interaction_bias=i2.bias,
            all_visible_bias=s2.bias + (self.num_nodes - 1) * i2.bias,
            aggregate_weights=(a1.weight, a1.bias, a2.weight, a2.bias),
        )

    def forward(self, features: torch.Tensor, mask: torch.Tensor | None = None, fused: FusedWeights | None = None):
        w = self.fused_weights() if fused is None else fused
        linear, h = nn.functional.linear, self.hidden_size
        first = linear(features, w.first_weight, w.first_bias)
        from_i, from_j = first[..., h : 2 * h], first[..., 2 * h :]
        hidden_pairs = torch.relu(from_i.unsqueeze(2) + from_j.unsqueeze(1))  # (B, N, N, H): pair (i, j)
        if mask is None:
            summed_pairs = (self.off_diagonal.unsqueeze(-2) @ hidden_pairs).squeeze(-2)  # sum over j != i
            hidden = torch.cat([torch.relu(first[..., :h]), summed_pairs], dim=-1)
            f_sum = linear(hidden, w.second_weight, w.all_visible_bias)  # f_s + f_in
        else:
            visible = mask.to(features.dtype)
            partner_weight = self.off_diagonal * visible.unsqueeze(1)  # (B, N, N): j != i and j visible
            summed_pairs = (partner_weight.unsqueeze(-2) @ hidden_pairs).squeeze(-2)
            hidden = torch.cat([torch.relu(first[..., :h]), summed_pairs], dim=-1)
            partners = partner_weight.sum(-1, keepdim=True)
            f_sum = linear(hidden, w.second_weight, w.self_bias) + partners * w.interaction_bias
        agg1_w, agg1_b, agg2_w, agg2_b = w.aggregate_weights
        f_object = linear(torch.relu(linear(f_sum, agg1_w, agg1_b)), agg2_w, agg2_b)  # phi_agg
        if mask is None:
            return f_object.mean(1)
        count = visible.sum(1, keepdim=True).clamp(min=1.0)
        return (f_object * visible.unsqueeze(2)).sum(1) / count

    def frozen_forward(self) -> Callable[[torch.Tensor, torch.Tensor | None], torch.Tensor]:
        """A forward for inference with the current (frozen) weights, without per-call regrouping."""
        with torch.no_grad():
            fused = self.fused_weights()
        return lambda features, mask=None: self.forward(features, mask, fused)

    def numpy_weights(self) -> "NumpyWeights":
        """The weights regrouped for :meth:`numpy_forward` and :meth:`numpy_frame_forward`.

        Three more exact regroupings than :meth:`fused_weights`, because at RL batch sizes
        every numpy call costs more than its arithmetic: phi_agg's first layer directly
        follows the (linear) second layers, so the two are one product; its second layer
        is linear, so the mean over nodes is taken before it (as a sum, its 1/N folded
        into the weights); and the biases are extra weight rows, met by input columns of
        ones (and of partner counts, for phi_in's bias, once per partner). The regrouped
        products are formed in float64 and rounded once; the biases are then summed in
        float32 inside the products.
        """
        with torch.no_grad():
            w = self.fused_weights()
        # The regrouping products are numpy's: a torch product here would start torch's
        # OpenMP threads, and a process forked after that (an async vector env's
        # workers) deadlocks in its first torch product.
        agg1_w, agg1_b, agg2_w, agg2_b = (_numpy(t).astype(np.float64) for t in w.aggregate_weights)
        second_w, self_b, pair_b = (_numpy(t).astype(np.float64) for t in (w.second_weight, w.self_bias,
                                                                            w.interaction_bias))
        second_then_agg = np.concatenate([second_w.T @ agg1_w.T, [self_b @ agg1_w.T + agg1_b], [pair_b @ agg1_w.T]])
        out_w = agg2_w.T
        return NumpyWeights(
            first=np.concatenate([_numpy(w.first_weight).T, [_numpy(w.first_bias)]]),
            second_then_agg=second_then_agg.astype(np.float32),
            out=out_w.astype(np.float32),
            mean_out=(out_w / self.num_nodes).astype(np.float32),  # ndarray.mean costs more than the last layer
            out_bias=agg2_b.astype(np.float32),
            off_diagonal=_numpy(self.off_diagonal),
        )

    def numpy_forward(self) -> NumpyForward:
        """:meth:`forward` with the current weights, on numpy float32 arrays (CPU
        inference), with the regroupings of :meth:`numpy_weights`."""
        w, h = self.numpy_weights(), self.hidden_size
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
            return pooled @ w.out + (count > 0) * w.out_bias  # no visible node: a zero embedding, as forward

        return forward

    def numpy_frame_forward(self) -> Callable[[np.ndarray], np.ndarray]:
        """The embedding ``(E,)`` of one frame's boxes ``(N, 4)`` float32 with every node
        visible: the features of :mod:`reward_models.features` and :meth:`numpy_forward`
        in about half the numpy calls, for an RL step, where each call costs several
        times its arithmetic.

        Its first layer's bias is a weight row too, met by a column of ones, and the
        centre distances are taken between doubled centres (box corner sums) with their
        weights halved: the same float32 products, as scaling by 2 is exact (barring
        subnormal numbers).
        """
        w, nodes, h = self.numpy_weights(), self.num_nodes, self.hidden_size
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

    def config(self) -> dict:
        return {
            "name": "interaction",
            "num_nodes": self.num_nodes,
            "hidden_size": self.hidden_size,
            "embedding_size": self.embedding_size,
        }


class MLPEncoder(nn.Module):
    """The paper's ablation: concatenated node features through a three-layer MLP."""

    def __init__(self, num_nodes: int, hidden_size: int = 128, embedding_size: int = 128):
        super().__init__()
        if num_nodes < 1:
            raise ValueError(f"num_nodes must be >= 1, got {num_nodes}")
        self.num_nodes = num_nodes
        self.feature_size = feature_size(num_nodes)
        self.hidden_size = hidden_size
        self.embedding_size = embedding_size
        self.net = nn.Sequential(
            nn.Linear(num_nodes * self.feature_size, hidden_size),
            nn.ReLU(),
            nn.Linear(hidden_size, hidden_size),
            nn.ReLU(),
            nn.Linear(hidden_size, embedding_size),
        )

    def forward(self, features: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        # Masked nodes already have all-zero features (see reward_models.features).
        return self.net(features.flatten(1))

    def frozen_forward(self) -> Callable[[torch.Tensor, torch.Tensor | None], torch.Tensor]:
        return self.forward

    def numpy_forward(self) -> NumpyForward:
        """:meth:`forward` with the current weights, on numpy float32 arrays (CPU inference)."""
        layers = [(_numpy(m.weight).T.copy(), _numpy(m.bias)) for m in self.net if isinstance(m, nn.Linear)]
        zeros = _Zeros()

        def forward(features: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
            x = features.reshape(len(features), -1)
            for i, (weight, bias) in enumerate(layers):
                x = x @ weight + bias
                if i < len(layers) - 1:
                    x = np.maximum(x, zeros.like(x), out=x)
            return x

        return forward

    def config(self) -> dict:
        return {
            "name": "mlp",
            "num_nodes": self.num_nodes,
            "hidden_size": self.hidden_size,
            "embedding_size": self.embedding_size,
        }


ENCODERS: dict[str, type[nn.Module]] = {
    "interaction": SpatialInteractionEncoder,
    "mlp": MLPEncoder,
}


def build_encoder(name: str, num_nodes: int, hidden_size: int = 128, embedding_size: int = 128) -> nn.Module:
    """Make the encoder called ``name`` (one of :data:`ENCODERS`)."""
    if name not in ENCODERS:
        raise ValueError(f"unknown encoder {name!r}; choose one of {sorted(ENCODERS)}")
    return ENCODERS[name](num_nodes=num_nodes, hidden_size=hidden_size, embedding_size=embedding_size)
