"""What each model exports as: tensor names, static shapes, and the inputs that
exercise it (optimum's per-model export config, flat and frozen). Export judges the
files by them; the registry gives each model's."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import ExportError
from ..scenegraph.padding import pad_graph, scene_graph
from .config import DPM_FRAMES, DPM_HIDDEN, DPM_INPUT, DPM_SIZE

Shapes = tuple[tuple[str, tuple[int, ...]], ...]
Case = dict[str, np.ndarray]
# Draws per parity case before giving up on finding one off a top-k knife edge.
MAX_DRAWS = 50
# The least number of sg2vec parity cases, whatever N_max.
MIN_CASES = 8


@dataclass(frozen=True)
class TopK:
    """A top-k decision inside the model, which float32 noise alone may decide: the
    model's ``method``, taking the ``inputs`` named, gives the scores ranked [B, N]
    and every row as it is pooled if kept [B, N, F]; ``k = ceil(ratio * n)`` of the
    ``n`` valid nodes (``mask``) are kept."""

    method: str
    inputs: tuple[str, ...]
    mask: str
    ratio: float


@dataclass(frozen=True)
class ModelSpec:
    name: str
    inputs: Shapes
    outputs: Shapes
    # rng, knife_edge -> (cases, how many were redrawn): input dicts that together
    # cover what a constant baked in at export would break (different valid node
    # counts, garbage in padded slots); a case for which knife_edge(case) is true is
    # drawn again, since float32 noise alone decides it (see ``top_k``).
    parity_inputs: Callable[[np.random.Generator, Callable[[Case], bool]], tuple[list[Case], int]]
    # Inner tensors checked beside the outputs, each a method of the model that its
    # forward goes through (taking the model's inputs) and a tensor of that shape in
    # the ONNX graph: where the outputs hardly vary, these still do.
    probes: Shapes = ()
    # The top-k decision whose knife edges parity_inputs avoids, if the model has one.
    top_k: TopK | None = None

    @property
    def probe_names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.probes)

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


def sg2vec_spec(
    max_nodes: int,
    num_features: int,
    num_relations: int,
    num_types: int,
    lstm_dim: int,
    pooling_ratio: float,
) -> ModelSpec:
    def draw(rng: np.random.Generator, n: int) -> Case:
        graph = random_scene_graph(rng, n, num_features, num_relations, num_types)
        padded = pad_graph(graph, max_nodes, num_relations).inputs()
        # Garbage in every padded slot: the model must ignore it.
        padded["node_features"][0, n:] = rng.uniform(-50, 50, padded["node_features"][0, n:].shape)
        pad = np.ones_like(padded["adjacency"], dtype=bool)
        pad[0, :, :n, :n] = False
        padded["adjacency"][pad] = rng.integers(0, 4, int(pad.sum()))
        state = rng.uniform(-1, 1, (2, 1, 1, lstm_dim)).astype(np.float32)
        return {**padded, "h0": state[0], "c0": state[1]}

    def parity_inputs(rng: np.random.Generator, knife_edge: Callable[[Case], bool]) -> tuple[list[Case], int]:
        fixed = (1, 2, 3, 5, max_nodes // 4, max_nodes // 2, max_nodes - 1, max_nodes)
        counts = sorted({n for n in fixed if 1 <= n <= max_nodes})
        # A small N_max has fewer distinct counts: draw more graphs of those, so that
        # the outputs still vary over the cases.
        counts = [counts[i % len(counts)] for i in range(max(len(counts), MIN_CASES))]
        cases, redrawn = [], 0
        for n in counts:
            for _ in range(MAX_DRAWS):
                case = draw(rng, n)
                if not knife_edge(case):
                    break
                redrawn += 1
            else:
                raise ExportError(
                    f"sg2vec: {MAX_DRAWS} random scene graphs of {n} nodes all put SAGPool's top-k within float32 "
                    "noise of a tie, so parity cannot be judged; check the checkpoint's pool1.gnn weights"
                )
            cases.append(case)
        return cases, redrawn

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
        top_k=TopK("pool_view", ("node_features", "node_mask", "adjacency"), "node_mask", pooling_ratio),
    )


def dpm_spec() -> ModelSpec:
    def parity_inputs(rng: np.random.Generator, knife_edge: Callable[[Case], bool]) -> tuple[list[Case], int]:
        windows = [rng.integers(0, 256, DPM_INPUT).astype(np.float32) for _ in range(3)]
        windows.append(np.zeros(DPM_INPUT, np.float32))
        return [{"frames": w} for w in windows], 0

    return ModelSpec(
        name="dpm",
        inputs=(("frames", DPM_INPUT),),
        outputs=(("probs", (1, 2)),),
        parity_inputs=parity_inputs,
        # Each ConvLSTM's output and the pre-softmax scores: the untrained DPM's
        # probabilities span only about 3e-5 over all inputs, and a change to one
        # layer fades by the next.
        probes=(
            ("first_layer", (1, DPM_FRAMES, DPM_HIDDEN, DPM_SIZE, DPM_SIZE)),
            ("second_layer", (1, DPM_FRAMES, DPM_HIDDEN, DPM_SIZE // 2, DPM_SIZE // 2)),
            ("features", (1, DPM_FRAMES * DPM_HIDDEN * (DPM_SIZE // 4) ** 2)),
            ("scores", (1, 2)),
        ),
    )
