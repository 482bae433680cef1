"""Fixed-max-node padding: a scene graph becomes the static inputs of the export.

A frame's graph with n nodes is written into slots ``0 .. n-1`` of tensors sized
for ``N_max`` nodes::

    node_features [1, N_max, F]         rows >= n are zero
    node_mask     [1, N_max]            1 for real nodes, 0 for padding
    adjacency     [1, R, N_max, N_max]  adjacency[0, r, dst, src] = number of
                                        edges src -> dst of relation r

The models mask features and both sides of the adjacency themselves, so what a
padded slot holds (zeros here, anything finite from a C++ caller) never changes an
output.

Default ``N_max = 32``, chosen from the simulated dataset (``suggested_max_nodes``):
every graph has the 5-node skeleton (road, three relative lanes, ego) and the road
users the public code's CARLA recorder keeps (within 100 m of the ego) and its view
cone shows, so that 99.9% of the frames of ``simulate`` have at most 13 nodes (15 with
``--view around``; ``simulate`` prints the counts); 32 is the multiple of 8 that holds
twice that. Dense aggregation costs O(R * N_max^2) per frame, so a larger N_max is a
speed trade-off: choose it with ``--max-nodes`` at export.

A graph with more than ``N_max`` nodes is refused (there is no silent dropping).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import GraphError

DEFAULT_MAX_NODES = 32
# How N_max is chosen from node counts: room for HEADROOM times the node count that
# holds COVERAGE of the frames, in multiples of 8.
COVERAGE = 0.999
HEADROOM = 2
SLOT_MULTIPLE = 8


def covering_nodes(node_counts, share: float = COVERAGE) -> int:
    """The fewest node slots that hold ``share`` of the frames with these node counts."""
    return int(np.quantile(np.asarray(node_counts), share, method="inverted_cdf"))


def _slots(nodes: int) -> int:
    return SLOT_MULTIPLE * math.ceil(nodes / SLOT_MULTIPLE)


def suggested_max_nodes(node_counts) -> int:
    """N_max for frames like these: the multiple of 8 that holds twice the node count
    covering 99.9% of them (the default is this for the simulated dataset)."""
    return _slots(HEADROOM * covering_nodes(node_counts))


def fitting_max_nodes(node_counts) -> int:
    """N_max for these very frames: the suggested one, or more where a frame beyond
    the 99.9% would not fit (every frame must fit to be evaluated or profiled)."""
    return max(suggested_max_nodes(node_counts), _slots(max(node_counts)))


@dataclass(frozen=True)
class SceneGraph:
    """One frame: node features [n, F], edges ``edge_index[0] -> edge_index[1]``
    with relation ids ``edge_type`` [E] (PyG convention: row 0 = source)."""

    node_features: np.ndarray
    edge_index: np.ndarray
    edge_type: np.ndarray

    @property
    def num_nodes(self) -> int:
        return int(self.node_features.shape[0])


@dataclass(frozen=True)
class PaddedGraph:
    node_features: np.ndarray
    node_mask: np.ndarray
    adjacency: np.ndarray
    num_nodes: int

    def inputs(self) -> dict[str, np.ndarray]:
        return {
            "node_features": self.node_features,
            "node_mask": self.node_mask,
            "adjacency": self.adjacency,
        }


def _numbers(value, name: str, kinds: str, wanted: str) -> np.ndarray:
    """``value`` as an array of one of NumPy's dtype ``kinds``, else ``name`` must hold ``wanted``."""
    try:
        array = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise GraphError(f"a scene graph's arrays must be numeric and rectangular ({exc})") from None
    if array.dtype.kind not in kinds:
        raise GraphError(f"{name} must hold {wanted}, not {array.dtype} values")
    return array


def _ids(value, name: str) -> np.ndarray:
    """``value`` as int64 ids, refused unless each is exactly a whole number int64
    holds: an id is never truncated (1.5 is no node) nor wrapped (a uint64 past 2**63)."""
    given = _numbers(value, name, "iuf", "whole-number ids")
    with np.errstate(invalid="ignore"):  # NaN and values past int64 cast to anything; the comparison refuses them
        ids = given.astype(np.int64)
    inexact = given[ids != given]
    if inexact.size:
        raise GraphError(f"{name} must hold whole-number ids, not {inexact.flat[0]}")
    return ids


def scene_graph(node_features, edge_index, edge_type) -> SceneGraph:
    """Build a SceneGraph from array-likes (NumPy or torch), checking dtypes, shapes
    and ids: nothing is converted that would change a value (a complex feature, a
    fractional id)."""
    with np.errstate(over="ignore"):  # a float64 past float32's range becomes inf, refused below
        x = _numbers(node_features, "node_features", "biuf", "real numbers").astype(np.float32)
    edges = _ids(edge_index, "edge_index")
    types = _ids(edge_type, "edge_type").reshape(-1)
    if edges.size == 0:
        edges = edges.reshape(2, 0)
    if not np.isfinite(x).all():
        raise GraphError("node_features hold NaN or infinite values")
    if x.ndim != 2 or x.shape[0] == 0:
        raise GraphError(f"node_features must be [n, F] with n >= 1, got shape {list(x.shape)}")
    if edges.ndim != 2 or edges.shape[0] != 2:
        raise GraphError(f"edge_index must be [2, E] (row 0 = source), got shape {list(edges.shape)}")
    if types.shape[0] != edges.shape[1]:
        raise GraphError(
            f"edge_type has {types.shape[0]} entries but edge_index has {edges.shape[1]} edges: "
            "give one relation id per edge"
        )
    bad = edges[(edges < 0) | (edges >= x.shape[0])]
    if bad.size:
        raise GraphError(f"edge_index refers to node {int(bad[0])} but the graph has nodes 0..{x.shape[0] - 1}")
    return SceneGraph(x, edges, types)


def relation_outside(graph: SceneGraph, num_relations: int) -> int | None:
    """The first relation id of ``graph`` outside 0..num_relations-1, if it has one."""
    outside = graph.edge_type[(graph.edge_type < 0) | (graph.edge_type >= num_relations)]
    return int(outside[0]) if outside.size else None


def pad_graph(graph: SceneGraph, max_nodes: int, num_relations: int, num_features: int | None = None) -> PaddedGraph:
    """Pad ``graph`` to ``max_nodes`` slots and ``num_relations`` adjacency planes."""
    n, f = graph.node_features.shape
    if num_features is not None and f != num_features:
        raise GraphError(f"scene graph has F={f} node features but the model takes F={num_features}")
    if n > max_nodes:
        raise GraphError(
            f"scene graph has {n} nodes but the model was exported for N_max={max_nodes}: "
            f"re-export with --max-nodes {n} or more"
        )
    outside = relation_outside(graph, num_relations)
    if outside is not None:
        raise GraphError(
            f"relation id {outside} is outside 0..{num_relations - 1}: "
            "use the vocabulary the model was trained on (see manifest.json)"
        )
    features = np.zeros((1, max_nodes, f), np.float32)
    features[0, :n] = graph.node_features
    mask = np.zeros((1, max_nodes), np.float32)
    mask[0, :n] = 1.0
    adjacency = np.zeros((1, num_relations, max_nodes, max_nodes), np.float32)
    src, dst = graph.edge_index
    # add.at counts repeated edges, as PyG's per-relation mean does.
    np.add.at(adjacency, (0, graph.edge_type, dst, src), 1.0)
    return PaddedGraph(features, mask, adjacency, n)
