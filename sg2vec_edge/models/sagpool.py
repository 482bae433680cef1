"""Self-attention graph pooling (Lee et al. 2019) with a relational scorer, dense."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from .rgcn import DenseRGCNConv


def positive(d: Tensor) -> Tensor:
    """1.0 where ``d > 0``, else 0.0, as ``Ceil(Clip(d, 0, 1))``.

    Clip and Ceil are in every ONNX opset and the TensorRT 4 importer, which has no
    comparison or Where op.
    """
    return torch.ceil(torch.clamp(d, 0.0, 1.0))


def top_k_mask(score: Tensor, mask: Tensor, ratio: float) -> Tensor:
    r"""Mask [B, N] of the ``k = ceil(ratio * n)`` valid nodes with the highest score
    (any order-preserving score: SAGPool passes the pre-activation).

    Node v is kept when fewer than k valid nodes rank above it; u ranks above v
    when ``s_u > s_v``, or ``s_u == s_v`` and ``u < v`` (ties go to the lower
    index, deterministically). A rank mask replaces top-k, whose data-dependent k
    does not export. ``k`` is computed in the score's dtype, exactly as PyG's
    ``topk`` does.
    """
    num_nodes = score.size(-1)
    index = torch.arange(num_nodes, dtype=score.dtype, device=score.device)
    later = positive(index.unsqueeze(1) - index.unsqueeze(0))  # [u, v] = 1 if u > v
    # [u, v] = 1 if u > v and s_u > s_v. Then u ranks above v when higher[u, v] = 1,
    # or when u < v and not higher[v, u] (s_u >= s_v): one comparison serves both.
    higher = positive(score.unsqueeze(-1) - score.unsqueeze(-2)) * later
    ahead = higher - higher.transpose(-1, -2) + later.t()
    rank = torch.matmul(mask.unsqueeze(-2), ahead).squeeze(-2)  # valid nodes ranked above each v
    k = torch.ceil(mask.sum(-1, keepdim=True) * ratio)
    return positive(k - rank) * mask


class DenseSAGPool(nn.Module):
    r"""SAGPooling with an R-GCN scorer, as the public sg2vec code's ``RGCNSAGPooling``:

    .. math::
        z = \mathrm{RGCN}_{F \to 1}(X, A), \quad
        X' = (X \odot \tanh(z))_{\mathrm{top}\text{-}k(z)}

    The rank is taken on z, not on tanh(z): tanh is monotone, so the kept set is
    PyG's wherever PyG's is defined, but tanh(z) is exactly 1.0 in float32 for
    z > 9, and a rank among such ties would follow the last bit of each runtime's
    tanh (ONNX Runtime and PyTorch round differently there).

    Instead of gathering the kept rows, returns each row's factor, zero for a row
    not kept (and every padded row), so that a sum readout equals PyG's.
    """

    def __init__(self, in_channels: int, num_relations: int, ratio: float):
        super().__init__()
        if not 0.0 < ratio <= 1.0:
            raise ValueError(f"pooling ratio must be in (0, 1], got {ratio}")
        self.ratio = ratio
        self.gnn = DenseRGCNConv(in_channels, 1, num_relations)

    def scores(self, x: Tensor, adjacency: Tensor) -> Tensor:
        """The scorer's pre-activation z [B, N]."""
        return self.gnn(x, adjacency).reshape(x.shape[0], x.shape[1])

    def forward(self, x: Tensor, adjacency: Tensor, mask: Tensor) -> Tensor:
        """Each row's factor [B, N]: tanh(z) where kept, zero elsewhere (padded rows
        included); the pooled rows are ``x * factor``, their sum ``factor @ x``."""
        z = self.scores(x, adjacency)
        return torch.tanh(z) * top_k_mask(z, mask, self.ratio)

    def extra_repr(self) -> str:
        return f"ratio={self.ratio}"
