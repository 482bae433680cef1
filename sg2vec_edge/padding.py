"""Kept for one release, as the README of 0.1 documented it: use
``sg2vec_edge.scenegraph.padding``."""

from .scenegraph.padding import (
    DEFAULT_MAX_NODES,
    PaddedGraph,
    SceneGraph,
    covering_nodes,
    fitting_max_nodes,
    pad_graph,
    scene_graph,
    suggested_max_nodes,
)

__all__ = [
    "DEFAULT_MAX_NODES",
    "PaddedGraph",
    "SceneGraph",
    "covering_nodes",
    "fitting_max_nodes",
    "pad_graph",
    "scene_graph",
    "suggested_max_nodes",
]
