"""The performance benchmark's multiply-accumulate counts (what its floors are made
of), against counts by hand, and its products-only graph against the export's products."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import math  # noqa: E402

import onnx  # noqa: E402
from performance import dpm_macs, products_graph, sg2vec_macs  # noqa: E402

from sg2vec_edge.exporters.onnx_passes import _static_shapes  # noqa: E402
from sg2vec_edge.models.config import Sg2vecConfig  # noqa: E402
from sg2vec_edge.scenegraph.padding import DEFAULT_MAX_NODES  # noqa: E402


def test_sg2vec_counts_each_layer_in_its_cheaper_order():
    parts = sg2vec_macs(Sg2vecConfig(), 32)
    # conv0, 8 -> 64, aggregates first: 12 relations x 32 x 32 x 8, then 32 x 13 x 8 x 64.
    assert parts["conv0"] == 12 * 32 * 32 * 8 + 32 * 13 * 8 * 64 == 311_296
    # conv1, 64 -> 64: either order, 12 x 32 x 32 x 64 + 32 x 13 x 64 x 64.
    assert parts["conv1"] == 786_432 + 1_703_936
    # The scorer, 128 -> 1, transforms first: 32 x 13 x 128, then 12 x 32 x 32.
    assert parts["scorer"] == 53_248 + 12_288
    assert (parts["degrees"], parts["readout"], parts["fc1"], parts["lstm"], parts["fc2"]) == (
        12 * 32 * 32,
        32 * 128,
        128 * 50,
        70 * 80,
        20 * 2,
    )
    assert sum(parts.values()) == 2_895_624  # the "about 2.9 M"
    assert sum(sg2vec_macs(Sg2vecConfig(), 16).values()) < sum(parts.values()) / 2


def test_dpm_counts_its_convolutions_as_written_and_without_the_zero_state():
    parts = dpm_macs()
    # 5 steps of a 1x1 convolution and a 5x5 one over [x', h] to 4 x 8 gate channels.
    assert parts["convlstm1"] == 5 * (1 * 1 * 64 * 64 + 25 * (1 + 8) * 32 * 64 * 64)
    assert parts["convlstm2"] == 5 * (8 * 8 * 32 * 32 + 25 * 16 * 32 * 32 * 32)
    assert parts["convlstm3"] == 5 * (8 * 8 * 16 * 16 + 25 * 16 * 32 * 16 * 16)
    assert parts["linear1"] == 10_240 * 64
    assert sum(parts.values()) == 230_461_568
    skipped = dpm_macs(zero_state_skipped=True)
    # h is zero at the first step: its 8 channels' share of that step's 5x5 convolution.
    assert parts["convlstm1"] - skipped["convlstm1"] == 25 * 8 * 32 * 64 * 64
    assert sum(skipped.values()) == 196_055_168


def products(model) -> list[tuple[int, int]]:
    """(output elements, inner dimension) of every MatMul and Gemm, shapes inferred."""
    graph = onnx.shape_inference.infer_shapes(model).graph
    dims = _static_shapes(graph)
    dims.update({t.name: list(t.dims) for t in graph.initializer})
    found = []
    for node in graph.node:
        if node.op_type in ("MatMul", "Gemm"):
            assert all(a.name != "transA" or a.i == 0 for a in node.attribute)
            found.append((math.prod(dims[node.output[0]]), dims[node.input[0]][-1]))
    return sorted(found)


def test_the_products_only_graph_has_the_exports_products(default_export):
    folder, _ = default_export
    exported = products(onnx.load(folder / "sg2vec.onnx"))
    bound = products(products_graph(Sg2vecConfig(), DEFAULT_MAX_NODES))
    assert bound == exported
    assert len(bound) == 13
    # Its work: the least-work count, plus the identity relation's share of the
    # degrees, both aggregations and the scorer's (1 + 8 + 64 + 1 N^2), the masks'
    # outer product (13 N^2) and the rank's comparisons (N^2).
    n, least = DEFAULT_MAX_NODES, sum(sg2vec_macs(Sg2vecConfig(), DEFAULT_MAX_NODES).values())
    assert sum(a * b for a, b in bound) == least + (1 + 8 + 64 + 1 + 13 + 1) * n * n
