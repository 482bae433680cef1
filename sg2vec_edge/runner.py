"""Stream a clip through an exported sg2vec artifact, as a C++ consumer would."""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

import numpy as np

from .artifacts import read_facts
from .errors import UserError
from .padding import SceneGraph, pad_graph
from .runtimes import open_artifact

WINDOW_FRAMES = 5
MODES = ("full", "5-frames")


class ClipRunner:
    """Runs one frame per step, carrying the LSTM state ``(h, c)`` between frames.

    ``full`` mode keeps the state over the whole clip (the paper's sg2vec);
    ``5-frames`` mode restarts from zeros for each frame and replays the last 5
    frames (the paper's "5-frames" sg2vec), the last output counting.
    ``module``: run this torch module (the eager model of the same weights) in the
    artifact's place, fed the artifact's inputs.
    """

    def __init__(self, artifact: str | Path, module=None):
        from .runtimes import TorchModuleRuntime

        facts = read_facts(artifact, "sg2vec")
        self.n_max, self.num_relations, self.num_features = facts["n_max"], facts["R"], facts["F"]
        self.state_dim = facts["config"]["lstm_dim"]
        signature = facts["artifact"]
        names = [i["name"] for i in signature["inputs"]], [o["name"] for o in signature["outputs"]]
        self.runtime = open_artifact(artifact, *names) if module is None else TorchModuleRuntime(module, *names)
        self.reset()

    def reset(self) -> None:
        self.h = np.zeros((1, 1, self.state_dim), np.float32)
        self.c = np.zeros((1, 1, self.state_dim), np.float32)

    def step(self, graph: SceneGraph) -> np.ndarray:
        """log-probabilities [2] of one frame (class 1 = collision)."""
        padded = pad_graph(graph, self.n_max, self.num_relations, self.num_features)
        out = self.runtime.run({**padded.inputs(), "h0": self.h, "c0": self.c})
        self.h, self.c = out["h1"], out["c1"]
        return out["log_probs"][0]

    def run_clip(self, frames: Iterable[SceneGraph], mode: str = "full") -> np.ndarray:
        """log-probabilities [T, 2], one row per frame."""
        frames = list(frames)
        if mode not in MODES:
            raise UserError(f"unknown mode '{mode}': use full or 5-frames")
        rows = []
        self.reset()
        for t, frame in enumerate(frames):
            if mode == "5-frames":
                self.reset()
                for earlier in frames[max(0, t - WINDOW_FRAMES + 1) : t]:
                    self.step(earlier)
            rows.append(self.step(frame))
        return np.stack(rows)
