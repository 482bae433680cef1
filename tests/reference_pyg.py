"""An independent sg2vec: the public PyG code's MRGCN (AICPS/roadscene2vec,
``sagpool`` pooling, ``add`` readout, ``lstm_seq`` temporal model), written with
torch_geometric's sparse FastRGCNConv, its top-k and global_add_pool, and a whole
clip batched through nn.LSTM, exactly the structure the checkpoints come from.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from torch_geometric.data import Batch, Data
from torch_geometric.nn import FastRGCNConv, global_add_pool
from torch_geometric.nn.pool.select.topk import topk


class RGCNSAGPooling(nn.Module):
    """The public code's pooling, with one deliberate change: top-k ranks the
    scorer's pre-activation z instead of tanh(z). tanh is monotone, so the kept set
    is the same wherever the public code's is defined; where tanh(z) saturates to
    exactly 1.0 for several nodes, the public code's choice among those ties is
    whatever torch.sort returns, and no export can reproduce it (docs/export.md, "Top-k")."""

    def __init__(self, in_channels, num_relations, ratio):
        super().__init__()
        self.ratio = ratio
        self.gnn = FastRGCNConv(in_channels, 1, num_relations)

    def forward(self, x, edge_index, edge_attr, batch):
        z = self.gnn(x, edge_index, edge_attr).view(-1)
        perm = topk(z, self.ratio, batch)
        return x[perm] * torch.tanh(z[perm]).view(-1, 1), batch[perm]


class Attention(nn.Module):
    """torchnlp's 'general' attention: built by the public code, never used for lstm_seq."""

    def __init__(self, dims):
        super().__init__()
        self.linear_in = nn.Linear(dims, dims, bias=False)
        self.linear_out = nn.Linear(dims * 2, dims, bias=False)


class PublicMRGCN(nn.Module):
    def __init__(self, num_features=8, num_relations=12, ratio=0.25):
        super().__init__()
        self.conv = nn.ModuleList([FastRGCNConv(num_features, 64, num_relations), FastRGCNConv(64, 64, num_relations)])
        self.pool1 = RGCNSAGPooling(128, num_relations, ratio)
        self.fc1 = nn.Linear(128, 50)
        self.lstm = nn.LSTM(50, 20, batch_first=True)
        self.attn = Attention(20)
        self.lstm_decoder = nn.LSTM(20, 20, batch_first=True)
        self.fc2 = nn.Linear(20, 2)

    def forward(self, clip, dtype=torch.float32) -> torch.Tensor:
        """log-probabilities [T, 2] for a clip (list of SceneGraph), state carried,
        computed in ``dtype`` (the module must have been cast to it)."""
        batch = Batch.from_data_list(
            [
                Data(
                    x=torch.from_numpy(g.node_features).to(dtype),
                    edge_index=torch.from_numpy(g.edge_index),
                    edge_attr=torch.from_numpy(g.edge_type),
                )
                for g in clip
            ]
        )
        x, _ = self.lstm(self.embed(batch.x, batch.edge_index, batch.edge_attr, batch.batch).unsqueeze(0))
        return F.log_softmax(self.fc2(x.squeeze(0)), dim=-1)

    def embed(self, x, edge_index, edge_attr, batch) -> torch.Tensor:
        """The LSTM's input [graphs, 50] for a batch of frames: convolutions, pooling,
        sum readout, fc1."""
        outputs = []
        for conv in self.conv:
            x = F.relu(conv(x, edge_index, edge_attr))
            outputs.append(x)
        x, pooled_batch = self.pool1(torch.cat(outputs, dim=-1), edge_index, edge_attr, batch)
        return F.relu(self.fc1(global_add_pool(x, pooled_batch)))
