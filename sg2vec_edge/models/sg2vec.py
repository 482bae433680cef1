"""sg2vec: scene-graph embedding (MR-GCN + SAGPool) and an LSTM, one frame per step."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from .config import Sg2vecConfig
from .rgcn import DenseRGCNConv, relational_adjacency
from .sagpool import DenseSAGPool


def lstm_step(lstm: nn.LSTM, x: Tensor, h: Tensor, c: Tensor) -> tuple[Tensor, Tensor]:
    """One time step of a one-layer ``nn.LSTM`` (gate order i, f, g, o).

    Written out with one matmul of ``[x, h]`` so that every exporter, the opset-7
    one included, emits the same plain ops instead of an LSTM node (the stacked
    weight and summed biases fold into constants on export).
    """
    weight = torch.cat([lstm.weight_ih_l0, lstm.weight_hh_l0], dim=1).t()
    gates = torch.matmul(torch.cat([x, h], dim=-1), weight) + (lstm.bias_ih_l0 + lstm.bias_hh_l0)
    i, f, g, o = gates.chunk(4, dim=-1)
    c_next = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
    h_next = torch.sigmoid(o) * torch.tanh(c_next)
    return h_next, c_next


class Sg2vec(nn.Module):
    r"""One streaming step of sg2vec on a padded scene graph (batch size 1 on export).

    conv0, conv1: R-GCN (F -> 64 -> 64, ReLU); their outputs concatenated (128);
    SAGPool with an R-GCN scorer, ratio ``pooling_ratio``; sum readout; fc1
    (128 -> 50, ReLU); one LSTM step (50 -> 20) from ``(h0, c0)``; fc2 (20 -> 2);
    log_softmax. Dropout is a training-only op and absent.

    Inputs: ``node_features`` [B, N, F], ``node_mask`` [B, N] (1 = real node),
    ``adjacency`` [B, R, N, N] (``[b, r, dst, src]`` = edge count), ``h0``, ``c0``
    [1, B, 20]. Outputs: ``log_probs`` [B, 2] (class 1 = collision), ``h1``,
    ``c1`` [1, B, 20]. Padded rows, columns and slots never change an output
    (whatever finite values they hold): the node mask zeroes every padded source's
    column of the adjacency before any use, and the pool ranks and keeps real nodes
    only.

    Module and parameter names follow the public PyG code (``conv.0``, ``conv.1``,
    ``pool1.gnn``, ``fc1``, ``lstm``, ``fc2``), so its checkpoints map one to one.
    """

    def __init__(self, config: Sg2vecConfig = Sg2vecConfig()):
        super().__init__()
        self.config = config
        dims = [config.num_features] + [config.hidden_dim] * config.num_layers
        self.conv = nn.ModuleList(
            DenseRGCNConv(dims[i], dims[i + 1], config.num_relations) for i in range(config.num_layers)
        )
        total_dim = config.hidden_dim * config.num_layers
        self.pool1 = DenseSAGPool(total_dim, config.num_relations, config.pooling_ratio)
        self.fc1 = nn.Linear(total_dim, config.fc_dim)
        self.lstm = nn.LSTM(config.fc_dim, config.lstm_dim, batch_first=True)
        self.fc2 = nn.Linear(config.lstm_dim, config.num_classes)

    def encode(self, node_features: Tensor, node_mask: Tensor, adjacency: Tensor) -> tuple[Tensor, Tensor]:
        """The concatenated conv outputs [B, N, 128] and the adjacency as
        ``relational_adjacency`` gives it, as the pool sees them. Padded rows of the
        outputs are not zero, but every padded source's column of the adjacency is,
        so no product lets a padded node reach a real one; the pool drops them."""
        batch, nodes, _ = node_features.shape
        adjacency = relational_adjacency(adjacency, node_mask)
        x, layer_outputs = node_features, []
        for conv in self.conv:
            x = torch.relu(conv(x, adjacency)).reshape(batch, nodes, conv.out_channels)
            layer_outputs.append(x)
        return torch.cat(layer_outputs, dim=-1), adjacency

    def pool_view(self, node_features: Tensor, node_mask: Tensor, adjacency: Tensor) -> tuple[Tensor, Tensor]:
        """SAGPool's decision as export parity judges it: the scorer's pre-activation z
        [B, N], which the pool ranks, and every row pooled as if kept, x * tanh(z)
        [B, N, 128]. Not part of ``forward``, so not in the exported files."""
        x, adjacency = self.encode(node_features, node_mask, adjacency)
        z = self.pool1.scores(x, adjacency)
        return z, x * torch.tanh(z).unsqueeze(-1)

    def embed(self, node_features: Tensor, node_mask: Tensor, adjacency: Tensor) -> Tensor:
        """Each frame's input to the LSTM, fc1's output [B, 50]: frames are
        independent until the LSTM, so training embeds a whole clip at once."""
        x, adjacency = self.encode(node_features, node_mask, adjacency)
        factor = self.pool1(x, adjacency, node_mask)
        embedding = torch.matmul(factor.unsqueeze(1), x).squeeze(1)  # the sum readout of the pooled rows
        return torch.relu(self.fc1(embedding))

    def step(self, x: Tensor, h: Tensor, c: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """One LSTM step from an embedding [B, 50] and the state [B, 20]: log_probs, h, c."""
        h, c = lstm_step(self.lstm, x, h, c)
        return torch.log_softmax(self.fc2(h), dim=-1), h, c

    def forward(
        self, node_features: Tensor, node_mask: Tensor, adjacency: Tensor, h0: Tensor, c0: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        log_probs, h1, c1 = self.step(self.embed(node_features, node_mask, adjacency), h0[0], c0[0])
        return log_probs, h1.unsqueeze(0), c1.unsqueeze(0)
