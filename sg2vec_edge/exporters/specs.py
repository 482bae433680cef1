"""What each model exports as: tensor names, static shapes, and the inputs that
exercise it (optimum's per-model export config, flat and frozen)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..padding import pad_graph, scene_graph

Shapes = tuple[tuple[str, tuple[int, ...]], ...]


@dataclass(frozen=True)
class ModelSpec:
    name: str
    inputs: Shapes
    outputs: Shapes
    # rng -> list of input dicts that together cover what a constant baked in at
    # export would break (different valid node counts, garbage in padded slots).
    parity_inputs: Callable[[np.random.Generator], list[dict[str, np.ndarray]]]

    @property
    def input_names(self) -> list[str]:
        return [name for name, _ in self.inputs]

    @property
    def output_names(self) -> list[str]:
        return [name for name, _ in self.outputs]

    def signature(self) -> dict:
        def describe(tensors: Shapes) -> list[dict]:
            return [{"name": n, "dtype": "float32", "shape": list(s)} for n, s in tensors]

        return {"inputs": describe(self.inputs), "outputs": describe(self.outputs)}


def random_scene_graph(rng: np.random.Generator, num_nodes: int, num_features: int, num_relations: int, num_types: int):
    """A scene graph shaped like the extracted ones: one-hot node types (plus any
    continuous columns), a few relation-typed edges per node, some repeated."""
    features = np.zeros((num_nodes, num_features), np.float32)
    features[np.arange(num_nodes), rng.integers(0, num_types, num_nodes)] = 1.0
    features[:, num_types:] = rng.normal(0.0, 5.0, (num_nodes, num_features - num_types))
    num_edges = int(rng.integers(0, 3 * num_nodes + 1))
    edges = rng.integers(0, num_nodes, (2, num_edges))
    types = rng.integers(0, num_relations, num_edges)
    return scene_graph(features, edges, types)


def sg2vec_spec(max_nodes: int, num_features: int, num_relations: int, num_types: int, lstm_dim: int = 20) -> ModelSpec:
    def parity_inputs(rng: np.random.Generator) -> list[dict[str, np.ndarray]]:
        counts = sorted({1, 2, 3, 5, max(1, max_nodes // 4), max(1, max_nodes // 2), max(1, max_nodes - 1), max_nodes})
        cases = []
        for n in counts:
            graph = random_scene_graph(rng, n, num_features, num_relations, num_types)
            padded = pad_graph(graph, max_nodes, num_relations).inputs()
            # Garbage in every padded slot: the model must ignore it.
            padded["node_features"][0, n:] = rng.uniform(-50, 50, padded["node_features"][0, n:].shape)
            pad = np.ones_like(padded["adjacency"], dtype=bool)
            pad[0, :, :n, :n] = False
            padded["adjacency"][pad] = rng.integers(0, 4, int(pad.sum()))
            state = rng.uniform(-1, 1, (2, 1, 1, lstm_dim)).astype(np.float32)
            cases.append({**padded, "h0": state[0], "c0": state[1]})
        return cases

    return ModelSpec(
        name="sg2vec",
        inputs=(
            ("node_features", (1, max_nodes, num_features)),
            ("node_mask", (1, max_nodes)),
            ("adjacency", (1, num_relations, max_nodes, max_nodes)),
            ("h0", (1, 1, lstm_dim)),
            ("c0", (1, 1, lstm_dim)),
        ),
        outputs=(("log_probs", (1, 2)), ("h1", (1, 1, lstm_dim)), ("c1", (1, 1, lstm_dim))),
        parity_inputs=parity_inputs,
    )


def dpm_spec() -> ModelSpec:
    def parity_inputs(rng: np.random.Generator) -> list[dict[str, np.ndarray]]:
        windows = [rng.integers(0, 256, (1, 5, 1, 64, 64)).astype(np.float32) for _ in range(3)]
        windows.append(np.zeros((1, 5, 1, 64, 64), np.float32))
        return [{"frames": w} for w in windows]

    return ModelSpec(
        name="dpm",
        inputs=(("frames", (1, 5, 1, 64, 64)),),
        outputs=(("probs", (1, 2)),),
        parity_inputs=parity_inputs,
    )
