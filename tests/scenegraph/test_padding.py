"""Padding: what a padded slot holds never changes an output; bad graphs are refused."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from sg2vec_edge.errors import GraphError
from sg2vec_edge.models.sg2vec import Sg2vec
from sg2vec_edge.scenegraph.padding import (
    covering_nodes,
    fitting_max_nodes,
    pad_graph,
    scene_graph,
    suggested_max_nodes,
)
from sg2vec_edge.scenegraph.synthetic import random_frame

torch.manual_seed(3)
MODEL = Sg2vec().eval()


def run(padded, h, c):
    with torch.no_grad():
        return [
            t.numpy()
            for t in MODEL(
                *(torch.from_numpy(a) for a in (padded.node_features, padded.node_mask, padded.adjacency)), h, c
            )
        ]


@settings(max_examples=60, deadline=None)
@given(
    users=st.integers(0, 20),
    extra_slots=st.integers(0, 24),
    seed=st.integers(0, 2**32 - 1),
    garbage=st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False),
)
def test_padded_slots_never_change_an_output(users, extra_slots, seed, garbage):
    rng = np.random.default_rng(seed)
    graph = random_frame(rng, users)
    n = graph.num_nodes
    h, c = (torch.from_numpy(rng.uniform(-1, 1, (1, 1, 20)).astype(np.float32)) for _ in range(2))
    tight = pad_graph(graph, n, 12)
    loose = pad_graph(graph, n + extra_slots, 12)
    # Fill every padded slot with garbage: features, adjacency rows, columns, planes.
    loose.node_features[0, n:] = garbage * rng.standard_normal(loose.node_features[0, n:].shape)
    pad = np.ones(loose.adjacency.shape, dtype=bool)
    pad[0, :, :n, :n] = False
    loose.adjacency[pad] = garbage * rng.standard_normal(int(pad.sum()))  # any finite value, negative ones too
    for want, got in zip(run(tight, h, c), run(loose, h, c)):
        np.testing.assert_allclose(got, want, atol=2e-6, rtol=0)


def test_adjacency_counts_edges_per_relation_dst_src():
    graph = scene_graph(np.eye(3, 8, dtype=np.float32), [[0, 0, 2], [1, 1, 0]], [4, 4, 0])
    padded = pad_graph(graph, 5, 12)
    assert padded.adjacency[0, 4, 1, 0] == 2.0  # two edges 0 -> 1 of relation 4
    assert padded.adjacency[0, 0, 0, 2] == 1.0
    assert padded.adjacency.sum() == 3.0
    assert padded.node_mask.tolist() == [[1, 1, 1, 0, 0]]


@pytest.mark.parametrize(
    "features,edges,types,message",
    [
        (np.zeros((0, 8)), [[], []], [], "n >= 1"),
        (np.zeros((3, 8)), [[0], [3]], [0], "refers to node 3"),
        (np.zeros((3, 8)), [[0], [1]], [12], "relation id 12 is outside 0..11"),
        (np.zeros((3, 8)), [[0], [1]], [0, 1], "one relation id per edge"),
        (np.zeros((3, 8)), [[0, 1, 2]], [0, 1, 2], "must be [2, E]"),
    ],
)
def test_bad_graphs_are_refused_with_the_reason(features, edges, types, message):
    with pytest.raises(GraphError, match=message.replace("[", r"\[").replace("]", r"\]")):
        pad_graph(scene_graph(features, edges, types), 32, 12)


def test_a_graph_larger_than_n_max_names_both_numbers():
    graph = random_frame(np.random.default_rng(0), 40)
    with pytest.raises(GraphError, match=r"45 nodes .* N_max=32.*--max-nodes 45"):
        pad_graph(graph, 32, 12)


def test_n_max_is_suggested_from_the_node_count_that_covers_99_9_percent():
    # 1,000 frames: 999 of at most 7 nodes (99.9%) and one outlier, which is left out.
    counts = [5] * 600 + [6] * 300 + [7] * 99 + [30]
    assert covering_nodes(counts) == 7
    assert suggested_max_nodes(counts) == 16  # 2 x 7 = 14, to a multiple of 8
    assert fitting_max_nodes(counts) == 32  # the outlier of 30 must fit too
    # With one more outlier, 7 nodes hold 99.8%: the count that covers 99.9% is 12.
    counts = [5] * 600 + [6] * 300 + [7] * 98 + [12, 30]
    assert covering_nodes(counts) == 12
    assert suggested_max_nodes(counts) == 24


def test_the_01_import_paths_still_work_for_this_release():
    """The README of 0.1 documented ``sg2vec_edge.padding`` and ``sg2vec_edge.runner``."""
    from sg2vec_edge import padding as old_padding
    from sg2vec_edge import runner as old_runner
    from sg2vec_edge.runtimes.clip_runner import ClipRunner
    from sg2vec_edge.scenegraph import padding as new_padding

    assert old_padding.scene_graph is new_padding.scene_graph and old_padding.pad_graph is new_padding.pad_graph
    assert old_runner.ClipRunner is ClipRunner
