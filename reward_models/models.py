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
``None`` and return ``(B, embedding_size)``; their base :class:`GraphEncoder` holds
what they share. ``frozen_forward()`` gives the same function for inference with
constants precomputed. Their layers are built from
:func:`reward_models.inference.layer_sizes`, the one description of each architecture,
and inference runs in numpy (:mod:`reward_models.inference`, no torch):
``numpy_encoder(module)`` exports the current weights for it. :func:`build_encoder`
makes one by name. This module is for training and needs torch (the ``train`` extra).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np

from reward_models.extras import needs_extra
from reward_models.features import feature_size
from reward_models.inference import NumpyForward, layer_sizes, numpy_encoder

with needs_extra("reward_models.models (the torch encoders, for training)"):
    import torch
    from torch import nn


class FusedWeights(NamedTuple):
    """SpatialInteractionEncoder's weights regrouped for its forward pass (see ``fused_weights``)."""

    first_weight: torch.Tensor  # (3H, F): phi_s layer 1, phi_in layer 1 for o_i, for o_j
    first_bias: torch.Tensor
    second_weight: torch.Tensor  # (E, 2H): phi_s layer 2 | phi_in layer 2
    self_bias: torch.Tensor
    interaction_bias: torch.Tensor
    all_visible_bias: torch.Tensor  # self_bias + (N - 1) * interaction_bias
    aggregate_weights: tuple[torch.Tensor, ...]  # phi_agg: weight 1, bias 1, weight 2, bias 2


def mlp(widths: tuple[int, ...]) -> nn.Sequential:
    """Linear layers of these widths (input first) with a ReLU between each two."""
    layers: list[nn.Module] = []
    for width_in, width_out in zip(widths[:-1], widths[1:]):
        layers += [nn.Linear(width_in, width_out), nn.ReLU()]
    return nn.Sequential(*layers[:-1])


class GraphEncoder(nn.Module):
    """What both encoders share: the graph's sizes, the layer widths from
    :func:`reward_models.inference.layer_sizes` (subclasses build their layers from
    ``self.sizes``), the config a checkpoint stores and the numpy export."""

    name = ""  # the architecture's name in layer_sizes, ENCODERS and checkpoints

    def __init__(self, num_nodes: int, hidden_size: int = 128, embedding_size: int = 128):
        super().__init__()
        if num_nodes < 1:
            raise ValueError(f"num_nodes must be >= 1, got {num_nodes}")
        self.num_nodes = num_nodes
        self.feature_size = feature_size(num_nodes)
        self.hidden_size = hidden_size
        self.embedding_size = embedding_size
        self.sizes = layer_sizes(self.name, num_nodes, hidden_size, embedding_size)

    def frozen_forward(self) -> Callable[[torch.Tensor, torch.Tensor | None], torch.Tensor]:
        """A forward for inference with the current (frozen) weights."""
        return self.forward

    def numpy_forward(self) -> NumpyForward:
        """:meth:`forward` with the current weights, on numpy float32 arrays (see
        :class:`reward_models.inference.NumpyEncoder`)."""
        return numpy_encoder(self).numpy_forward()

    def config(self) -> dict:
        return {
            "name": self.name,
            "num_nodes": self.num_nodes,
            "hidden_size": self.hidden_size,
            "embedding_size": self.embedding_size,
        }


class SpatialInteractionEncoder(GraphEncoder):
    """Interaction-network encoder of the paper's Eq. 1-2 for graphs of ``num_nodes`` nodes."""

    name = "interaction"

    def __init__(self, num_nodes: int, hidden_size: int = 128, embedding_size: int = 128):
        super().__init__(num_nodes, hidden_size, embedding_size)
        self.phi_self = mlp(self.sizes["phi_self"])
        self.phi_interaction = mlp(self.sizes["phi_interaction"])
        self.phi_aggregate = mlp(self.sizes["phi_aggregate"])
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

    def numpy_frame_forward(self) -> Callable[[np.ndarray], np.ndarray]:
        """One frame's boxes ``(N, 4)``, every node visible, to its embedding ``(E,)`` in numpy."""
        return numpy_encoder(self).frame_forward()


class MLPEncoder(GraphEncoder):
    """The paper's ablation: concatenated node features through a three-layer MLP."""

    name = "mlp"

    def __init__(self, num_nodes: int, hidden_size: int = 128, embedding_size: int = 128):
        super().__init__(num_nodes, hidden_size, embedding_size)
        self.net = mlp(self.sizes["net"])

    def forward(self, features: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        # Masked nodes already have all-zero features (see reward_models.features).
        return self.net(features.flatten(1))


ENCODERS: dict[str, type[GraphEncoder]] = {cls.name: cls for cls in (SpatialInteractionEncoder, MLPEncoder)}


def build_encoder(name: str, num_nodes: int, hidden_size: int = 128, embedding_size: int = 128) -> GraphEncoder:
    """Make the encoder called ``name`` (one of :data:`ENCODERS`)."""
    if name not in ENCODERS:
        raise ValueError(f"unknown encoder {name!r}; choose one of {sorted(ENCODERS)}")
    return ENCODERS[name](num_nodes=num_nodes, hidden_size=hidden_size, embedding_size=embedding_size)


def checked_device(device: "str | torch.device") -> "torch.device":
    """``device`` as a torch device whose backend this torch has available (``cuda:1`` on
    a one-GPU machine passes, and fails in torch), or a ValueError that names it."""
    try:
        device = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"device {device!r} is not a torch device ('cpu', 'cuda', 'cuda:1', ...): {exc}") from None
    backend = getattr(torch, device.type, None)  # torch.cuda, torch.mps, ...
    if device.type != "cpu" and not (hasattr(backend, "is_available") and backend.is_available()):
        raise ValueError(f"device {str(device)!r}: this torch build has no usable {device.type} device; use 'cpu'")
    return device
