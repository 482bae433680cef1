"""Relational graph convolution over a dense, padded adjacency."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


def swapped(x: Tensor, dim0: int, dim1: int) -> Tensor:
    """``x.transpose(dim0, dim1)``, as a reshape when either size is 1 (the same
    memory layout), so that the exported graph holds no Transpose that moves nothing."""
    if x.shape[dim0] > 1 and x.shape[dim1] > 1:
        return x.transpose(dim0, dim1)
    shape = list(x.shape)
    shape[dim0], shape[dim1] = shape[dim1], shape[dim0]
    return x.reshape(shape)


def relational_adjacency(adjacency: Tensor, node_mask: Tensor) -> Tensor:
    """The adjacency as every relational layer multiplies by it: [B, N * (R + 1), N],
    ``[b, (dst, r), src]``, with the identity as relation R (the root transform),
    each row divided by the destination's in-degree in its relation (counting valid
    sources only; a row without any stays zero, as in PyG's mean aggregation), and
    every column of a padded source zeroed. Computed once per frame, shared by
    every layer.

    Destination-major, so that ``[(dst, r), src]`` (aggregate first) and
    ``[dst, (r, src)]`` (transform first) are both plain views. The row scale and
    the column mask are one outer product (a matmul with an inner size of 1), so
    that the scaling is one elementwise product of equal shapes. With every padded
    column zero, nothing a padded slot holds (if finite) reaches a real node.
    """
    batch, relations, nodes, _ = adjacency.shape
    identity = torch.eye(nodes, dtype=adjacency.dtype, device=adjacency.device).expand(batch, 1, nodes, nodes)
    stacked = torch.cat([adjacency, identity], dim=1).transpose(1, 2)  # [B, dst, R + 1, src]
    stacked = stacked.reshape(batch, nodes * (relations + 1), nodes)
    columns = node_mask.unsqueeze(1)  # [B, 1, N]
    degree = torch.matmul(stacked, columns.transpose(1, 2))  # [B, (dst, r), 1]
    return stacked * torch.matmul(torch.reciprocal(degree.clamp(min=1.0)), columns)


class DenseRGCNConv(nn.Module):
    r"""R-GCN layer with per-relation mean aggregation (Schlichtkrull et al. 2018):

    .. math::
        h_v = x_v \Theta_{root} + b + \sum_{r=1}^{R} \frac{1}{|N_r(v)|}
              \sum_{u \in N_r(v)} x_u \Theta_r

    on ``relational_adjacency``'s stacked, normalized adjacency (the root transform
    is relation R, on the identity), in whichever order of the two products does
    fewer multiply-accumulates: aggregate first, ``[A_0 X, ..., A_R X] @ [Theta_0;
    ...; Theta_R]`` (R N^2 F_in for the aggregation), when F_in <= F_out; transform
    first, ``sum_r A_r (X Theta_r)`` (R N^2 F_out), when F_out < F_in. Either way
    every relation's transform is one wide matmul. Dense matmuls export to every
    ONNX opset and TensorRT version, unlike scatter.

    Shapes: ``x`` [B, N, F_in], ``adjacency`` [B, N * (R + 1), N] as
    ``relational_adjacency`` gives it; returns [B * N, F_out], the layout the next
    matmul takes. Parameters are laid out as PyG's ``RGCNConv`` / ``FastRGCNConv``
    (no basis decomposition): ``weight`` [R, F_in, F_out], ``root`` [F_in, F_out],
    ``bias`` [F_out].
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
        batch, nodes, _ = x.shape
        relations = self.num_relations + 1  # the root last
        weight = torch.cat([self.weight, self.root.unsqueeze(0)])  # [R + 1, F_in, F_out]
        if self.in_channels <= self.out_channels:
            aggregated = torch.matmul(adjacency, x)  # [B, (dst, r), F_in]
            stacked = aggregated.reshape(batch * nodes, relations * self.in_channels)
            return torch.matmul(stacked, weight.reshape(relations * self.in_channels, self.out_channels)) + self.bias
        # Transform first: every relation's transform as one product, [B, (r, F_out), src],
        # then [B, F_out, (r, src)] to aggregate over relations and sources at once.
        messages = torch.matmul(
            weight.permute(0, 2, 1).reshape(relations * self.out_channels, self.in_channels), x.transpose(1, 2)
        )
        messages = swapped(messages.reshape(batch, relations, self.out_channels, nodes), 1, 2)
        messages = messages.reshape(batch, self.out_channels, relations * nodes)
        out = torch.matmul(messages, adjacency.reshape(batch, nodes, relations * nodes).transpose(1, 2))
        return swapped(out, 1, 2).reshape(batch * nodes, self.out_channels) + self.bias

    def extra_repr(self) -> str:
        return f"{self.in_channels}, {self.out_channels}, num_relations={self.num_relations}"
