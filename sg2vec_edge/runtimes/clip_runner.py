"""Stream a clip through an exported sg2vec artifact, as a C++ consumer would."""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

import numpy as np

from ..models.registry import SG2VEC
from ..scenegraph.padding import SceneGraph
from .artifacts import open_facts, read_facts

MODES = SG2VEC.queries.modes


class ClipRunner:
    """Runs one frame per step, carrying the LSTM state ``(h, c)`` between frames.

    ``full`` mode keeps the state over the whole clip (the paper's sg2vec);
    ``5-frames`` mode restarts from zeros for each frame and replays the last 5
    frames (the paper's "5-frames" sg2vec), the last output counting.
    ``module``: run this torch module (the eager model of the same weights) in the
    artifact's place, fed the artifact's inputs.
    """

    def __init__(self, artifact: str | Path, module=None):
        self.facts = read_facts(artifact, SG2VEC.name)
        self.runtime = open_facts(artifact, self.facts, module)
        self.n_max, self.num_relations, self.num_features = self.facts["n_max"], self.facts["R"], self.facts["F"]
        self.state_dim = self.facts["config"]["lstm_dim"]
        self.reset()

    @property
    def h(self) -> np.ndarray:
        """The LSTM's hidden state after the last frame run [1, 1, 20]."""
        return self.state["h0"]

    @property
    def c(self) -> np.ndarray:
        """The LSTM's cell state after the last frame run [1, 1, 20]."""
        return self.state["c0"]

    def reset(self) -> None:
        self.state = SG2VEC.queries.start_state(self.facts)

    def step(self, graph: SceneGraph) -> np.ndarray:
        """log-probabilities [2] of one frame (class 1 = collision)."""
        log_probs, self.state = SG2VEC.queries.step(self.runtime.run, self.facts, graph, self.state)
        return log_probs

    def run_clip(self, frames: Iterable[SceneGraph], mode: str = "full") -> np.ndarray:
        """log-probabilities [T, 2], one row per frame."""
        rows, self.state = SG2VEC.queries.run_clip(self.runtime.run, self.facts, frames, mode)
        return rows
