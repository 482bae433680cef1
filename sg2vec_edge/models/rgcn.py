"""Relational graph convolution over a dense, padded adjacency."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


class DenseRGCNConv(nn.Module):
    r"""R-GCN layer with per-relation mean aggregation (Schlichtkrull et al. 2018):

    .. math::
        h_v = x_v \Theta_{root} + b + \sum_{r=1}^{R} \frac{1}{|N_r(v)|}
              \sum_{u \in N_r(v)} x_u \Theta_r

    computed as ``sum_r (A_r / deg_r) @ (X @ Theta_r)``, where ``deg_r`` counts a
    node's in-edges of relation r (a node with none gets no message, as in PyG).
    Dense matmuls export to every ONNX opset and TensorRT version, unlike scatter.

    Shapes: ``x`` [B, N, F_in], ``adjacency`` [B, R, N, N] with
    ``adjacency[b, r, dst, src]`` = number of edges src -> dst; returns
    [B, N, F_out]. Parameters are laid out as PyG's ``RGCNConv`` /
    ``FastRGCNConv`` (no basis decomposition): ``weight`` [R, F_in, F_out],
    ``root`` [F_in, F_out], ``bias`` [F_out].
    """

    def __init__(self, in_channels: int, out_channels: int, num_relations: int):
        super().__init__()
        self.in_channels = in_channels
        self.out_channels = out_channels
        self.num_relations = num_relations
        self.weight = nn.Parameter(torch.empty(num_relations, in_channels, out_channels))
        self.root = nn.Parameter(torch.empty(in_channels, out_channels))
        self.bias = nn.Parameter(torch.empty(out_channels))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        # PyG's glorot for weight and root, zeros for bias.
        for param in (self.weight, self.root):
            bound = math.sqrt(6.0 / (param.size(-2) + param.size(-1)))
            nn.init.uniform_(param, -bound, bound)
        nn.init.zeros_(self.bias)

    def forward(self, x: Tensor, adjacency: Tensor) -> Tensor:
        degree = adjacency.sum(-1, keepdim=True).clamp(min=1.0)
        messages = torch.matmul(x.unsqueeze(1), self.weight)  # [B, R, N, F_out]
        aggregated = torch.matmul(adjacency / degree, messages).sum(1)
        return aggregated + torch.matmul(x, self.root) + self.bias

    def extra_repr(self) -> str:
        return f"{self.in_channels}, {self.out_channels}, num_relations={self.num_relations}"
