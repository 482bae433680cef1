"""The dense models against the paper's counts and the public PyG implementation."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import FEATURES, SATURATED, assert_matches_pyg, public_reference

from sg2vec_edge.models.config import Sg2vecConfig
from sg2vec_edge.models.dpm import DPM
from sg2vec_edge.models.sg2vec import Sg2vec
from sg2vec_edge.scenegraph.padding import pad_graph
from sg2vec_edge.scenegraph.synthetic import random_clip


def count(module) -> int:
    return sum(p.numel() for p in module.parameters())


def test_parameter_counts_match_the_paper_configuration():
    assert count(Sg2vec(Sg2vecConfig(num_features=8))) == 73_949
    assert count(Sg2vec(Sg2vecConfig(num_features=12))) == 77_277
    assert count(DPM()) == 688_616
    # The public code's model has two unused modules on top: 78,509.
    assert count(public_reference(8)) == 78_509


def test_per_layer_counts():
    model = Sg2vec()
    assert count(model.conv[0]) == 6_720
    assert count(model.conv[1]) == 53_312
    assert count(model.pool1) == 1_665
    assert count(model.fc1) == 6_450
    assert count(model.lstm) == 5_760
    assert count(model.fc2) == 42


def stream(model: Sg2vec, clip, max_nodes: int) -> np.ndarray:
    h = c = torch.zeros(1, 1, model.config.lstm_dim)
    rows = []
    with torch.no_grad():
        for graph in clip:
            padded = pad_graph(graph, max_nodes, model.config.num_relations)
            tensors = [torch.from_numpy(a) for a in (padded.node_features, padded.node_mask, padded.adjacency)]
            log_probs, h, c = model(*tensors, h, c)
            rows.append(log_probs[0].numpy())
    return np.stack(rows)


@pytest.mark.parametrize("weights", [{}, SATURATED], ids=["initial", "saturated"])
@pytest.mark.parametrize("num_features", FEATURES)
@pytest.mark.parametrize("ratio", [0.25, 0.5])
def test_dense_sg2vec_equals_the_public_pyg_model_frame_by_frame(num_features, ratio, weights):
    """F = 9 clips carry one continuous column after the 8 one-hot types: the shapes
    are under test here, not the vocabulary."""
    reference = public_reference(num_features, ratio, **weights)
    state = {k: v for k, v in reference.state_dict().items() if not k.startswith(("attn.", "lstm_decoder."))}
    model = Sg2vec(Sg2vecConfig(num_features=num_features, pooling_ratio=ratio)).eval()
    model.load_state_dict(state)
    rng = np.random.default_rng(num_features)
    for _ in range(4):
        clip = random_clip(rng, frames=12, max_users=25, extra_columns=num_features - 8)
        assert_matches_pyg(stream(model, clip, max_nodes=32), reference, clip)


def test_pooling_keeps_ceil_ratio_n_nodes_and_breaks_ties_by_index():
    from sg2vec_edge.models.sagpool import top_k_mask

    score = torch.tensor([[0.5, 0.9, 0.5, 0.5, -1.0, 7.0]])
    mask = torch.tensor([[1.0, 1.0, 1.0, 1.0, 1.0, 0.0]])  # the 7.0 is padding
    keep = top_k_mask(score, mask, ratio=0.5)  # k = ceil(2.5) = 3
    assert keep.tolist() == [[1.0, 1.0, 1.0, 0.0, 0.0, 0.0]]


def test_pooling_ranks_by_the_pre_activation_where_tanh_saturates():
    from sg2vec_edge.models.rgcn import relational_adjacency
    from sg2vec_edge.models.sagpool import DenseSAGPool

    pool = DenseSAGPool(1, 1, ratio=0.25)
    with torch.no_grad():  # z = x: tanh(z) is exactly 1.0 in float32 for the first three
        pool.gnn.weight.zero_()
        pool.gnn.root.fill_(1.0)
        pool.gnn.bias.zero_()
    x = torch.tensor([[[20.0], [30.0], [10.0], [-5.0]]])
    assert torch.tanh(x[0, :3]).eq(1.0).all()
    mask = torch.ones(1, 4)
    factor = pool(x, relational_adjacency(torch.zeros(1, 1, 4, 4), mask), mask)
    # k = ceil(0.25 * 4) = 1: the highest z (node 1), not the lowest index among tanh ties.
    assert factor[0].tolist() == [0.0, 1.0, 0.0, 0.0]


def test_dpm_equals_the_public_dpm_structure(tmp_path):
    from reference_dpm import PublicDPM

    from sg2vec_edge.models.weights import load_checkpoint

    torch.manual_seed(5)
    reference = PublicDPM()
    with torch.no_grad():  # trained-like BatchNorm statistics, so they matter
        for bn in (reference.camera_models[0].bnorm3d_1, reference.camera_models[0].bnorm3d_2):
            bn.running_mean.uniform_(-0.1, 0.1)
            bn.running_var.uniform_(0.5, 2.0)
            bn.weight.uniform_(0.5, 2.0)
    reference.eval()
    path = tmp_path / "dpm_public.pt"
    torch.save(reference.state_dict(), path)
    weights = load_checkpoint(path, "dpm")
    assert weights.source["layout"].startswith("public DPM code")
    model = weights.build()
    frames = torch.randint(0, 256, (3, 5, 1, 64, 64)).float() / 64.0
    with torch.no_grad():
        np.testing.assert_allclose(model(frames).numpy(), reference(frames).numpy(), atol=1e-6, rtol=0)


@pytest.mark.parametrize(
    "f_in, f_out", [(4, 16), (16, 4), (16, 1)], ids=["aggregate first", "transform first", "scorer"]
)
def test_both_product_orders_are_the_mean_aggregation_of_rgcn(f_in, f_out):
    """Against the formula written relation by relation, on a graph with padded slots."""
    from sg2vec_edge.models.rgcn import DenseRGCNConv, relational_adjacency

    torch.manual_seed(f_in * f_out)
    conv = DenseRGCNConv(f_in, f_out, num_relations=3).double()
    with torch.no_grad():
        conv.bias.uniform_(-1, 1)
    nodes, real = 7, 5
    x = torch.randn(1, nodes, f_in, dtype=torch.float64)
    adjacency = torch.randint(0, 3, (1, 3, nodes, nodes)).double()
    mask = torch.zeros(1, nodes, dtype=torch.float64)
    mask[0, :real] = 1.0
    out = conv(x, relational_adjacency(adjacency, mask)).reshape(nodes, f_out)[:real]
    a = adjacency[0, :, :real, :real]
    expected = x[0, :real] @ conv.root + conv.bias
    for r in range(3):
        degree = a[r].sum(-1, keepdim=True).clamp(min=1.0)
        expected = expected + (a[r] / degree) @ x[0, :real] @ conv.weight[r]
    torch.testing.assert_close(out, expected)
