"""How a model is queried, one query per step at batch size 1: what the profiler times
and what ``evaluate`` and the clip runner run.

- ``GraphStream`` (sg2vec): one padded scene graph per query, the LSTM state carried
  from query to query and reset at a clip's start (full history), or restarted over
  each frame's last five frames (the paper's "5-frames" mode);
- ``FrameWindows`` (DPM): one window of five consecutive frames per query, stride 1.

``run`` is any runtime's ``run(inputs) -> outputs``; ``facts`` is what an exported
file says of itself (its manifest entry). A kind also writes its queries' inputs as the
C++ harness reads them (``inputs_lines``) and names the public pickle format its clips
come in (``public_format``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import HarnessError, UserError
from ..scenegraph.extraction import SKELETON
from ..scenegraph.padding import SceneGraph, pad_graph
from ..scenegraph.synthetic import random_clip, synthetic_frames
from .config import DPM_FRAMES, DPM_SIZE, HISTORY_FRAMES

Arrays = dict[str, np.ndarray]
Run = Callable[[Arrays], Arrays]

# The synthetic clip timed where no recorded one is given (the 1043-syn clips average
# 37.3 frames), and its seed.
SYNTHETIC_FRAMES = 40
SYNTHETIC_SEED = 0


def windows(images: np.ndarray, ends) -> np.ndarray:
    """The 5-frame windows ending at frames ``ends`` as float32 [n, 5, 1, 64, 64], raw 0-255."""
    ends = np.asarray(ends)
    index = ends[:, None] + np.arange(1 - DPM_FRAMES, 1)[None, :]
    return images[index][:, :, None].astype(np.float32)


def scored(p: np.ndarray, frames: np.ndarray, clip: str) -> np.ndarray:
    """``p``, the p(collision) a model gave for ``frames`` of ``clip``, if each is a
    number in [0, 1]: NaN marks a frame no query ends on, so a model's own NaN (from
    inputs so large that float32 arithmetic overflows) is refused here, by name."""
    bad = ~((p >= 0) & (p <= 1))
    if bad.any():
        first = int(np.argmax(bad))
        raise UserError(
            f"clip {clip}: the model's p(collision) for frame {int(frames[first])} is {p[first]}: its inputs are so "
            "large that float32 arithmetic overflows; rescale them"
        )
    return p


class GraphStream:
    """sg2vec's queries: a stream of padded scene graphs, the LSTM state carried."""

    part = "graphs"  # what of a dataset clip it reads
    noun = "scene graphs"
    option = "--clip"  # how ``profile`` is given a recorded clip
    public_format = "scene-graph pickle"  # AICPS/sg-collision-prediction's (datasets.public.READERS)
    modes = ("full", "5-frames")
    per_query = "one frame, LSTM state carried, reset at the clip's start"
    min_frames = 1
    carried: dict[str, str] = {"h0": "h1", "c0": "c1"}  # input -> the output it takes from the query before

    def feed(self, facts: dict, graph: SceneGraph) -> Arrays:
        """One frame's padded inputs, without the state."""
        return pad_graph(graph, facts["n_max"], facts["R"], facts["F"]).inputs()

    def start_state(self, facts: dict) -> Arrays:
        zeros = np.zeros((1, 1, facts["config"]["lstm_dim"]), np.float32)
        return {"h0": zeros, "c0": zeros}

    def recorded(self, clip) -> list[SceneGraph] | None:
        """What a dataset clip gives to time on: its scene graphs, if it has them."""
        return clip.graphs

    def synthetic(self, facts: dict) -> tuple[list[SceneGraph], dict]:
        if facts["n_max"] < len(SKELETON):
            raise UserError(
                f"the sg2vec artifact has N_max={facts['n_max']} node slots, fewer than the {len(SKELETON)} nodes "
                "(road, three lanes, ego) of every synthetic frame: profile it on a recorded clip with --clip, "
                f"or re-export with --max-nodes {len(SKELETON)} or more"
            )
        rng = np.random.default_rng(SYNTHETIC_SEED)
        max_users = facts["n_max"] - len(SKELETON)
        clip = random_clip(rng, SYNTHETIC_FRAMES, max_users=max_users, extra_columns=max(0, facts["F"] - 8))
        description = {
            "source": "synthetic clip: scene graphs built by the paper's extraction rules "
            "(sg2vec_edge.scenegraph.synthetic); pass --clip for a recorded one",
            "seed": SYNTHETIC_SEED,
        }
        return clip, description

    def describe(self, source: list[SceneGraph]) -> dict:
        nodes = [g.num_nodes for g in source]
        return {
            "frames": len(source),
            "nodes_min": min(nodes),
            "nodes_max": max(nodes),
            "nodes_mean": float(np.mean(nodes)),
            "per_query": self.per_query,
        }

    def feeds(self, facts: dict, source: list[SceneGraph]) -> list[Arrays]:
        return [self.feed(facts, graph) for graph in source]

    def run_clip(self, run: Run, facts: dict, frames, mode: str = "full") -> tuple[np.ndarray, Arrays]:
        """log-probabilities [T, 2], one row per frame, and the state after the last."""
        frames = list(frames)
        if mode not in self.modes:
            raise UserError(f"unknown mode '{mode}': use {' or '.join(self.modes)}")
        rows, state = [], self.start_state(facts)
        for t, frame in enumerate(frames):
            if mode == "5-frames":
                state = self.start_state(facts)
                for earlier in frames[max(0, t - HISTORY_FRAMES + 1) : t]:
                    state = self.step(run, facts, earlier, state)[1]
            log_probs, state = self.step(run, facts, frame, state)
            rows.append(log_probs)
        return np.stack(rows), state

    def step(self, run: Run, facts: dict, graph: SceneGraph, state: Arrays) -> tuple[np.ndarray, Arrays]:
        """One frame's log-probabilities [2] and the state after it."""
        out = run({**self.feed(facts, graph), **state})
        return out["log_probs"][0], {name: out[output] for name, output in self.carried.items()}

    def p_collision(self, run: Run, facts: dict, frames, mode: str) -> np.ndarray:
        """p(collision) of every frame of a clip, as deployed."""
        return np.exp(self.run_clip(run, facts, frames, mode)[0][:, 1].astype(np.float64))

    def inputs_lines(self, source: list[SceneGraph], folder: Path) -> list[str]:
        """One clip as the C++ harness reads it (``inputs.hpp``): a ``clip`` line (the
        state resets), then per frame ``graph N E``, N rows of features and E ``src dst
        relation`` lines."""
        lines = ["clip"]
        for graph in source:
            lines.append(f"graph {graph.num_nodes} {graph.edge_index.shape[1]}")
            lines += [" ".join(repr(float(v)) for v in row) for row in graph.node_features]
            lines += [f"{s} {d} {r}" for (s, d), r in zip(graph.edge_index.T, graph.edge_type)]
        return lines


class FrameWindows:
    """DPM's queries: windows of five frames, nothing carried."""

    part = "images"
    noun = "frames"
    option = "--frames"
    public_format = "DPM pickle"
    modes = ("full",)
    per_query = f"one {DPM_FRAMES}-frame window"
    min_frames = DPM_FRAMES
    carried: dict[str, str] = {}  # nothing carries from one window to the next

    def start_state(self, facts: dict) -> Arrays:
        return {}

    def recorded(self, clip) -> np.ndarray | None:
        """Every stride-1 window [n, 5, 64, 64] of a dataset clip, if it has enough frames."""
        if clip.images is None or len(clip.images) < DPM_FRAMES:
            return None
        return windows(clip.images, range(DPM_FRAMES - 1, len(clip.images)))[:, :, 0]

    def synthetic(self, facts: dict) -> tuple[np.ndarray, dict]:
        frames = synthetic_frames(np.random.default_rng(SYNTHETIC_SEED), SYNTHETIC_FRAMES, DPM_SIZE)
        stacked = np.stack([frames[t : t + DPM_FRAMES] for t in range(SYNTHETIC_FRAMES - DPM_FRAMES + 1)])
        description = {
            "source": f"synthetic clip: rendered {DPM_SIZE}x{DPM_SIZE} grayscale road frames "
            "(sg2vec_edge.scenegraph.synthetic); pass --frames for a recorded one",
            "seed": SYNTHETIC_SEED,
        }
        return stacked, description

    def describe(self, source: np.ndarray) -> dict:
        return {"windows": len(source), "per_query": f"{self.per_query}, stride 1"}

    def feeds(self, facts: dict, source: np.ndarray) -> list[Arrays]:
        return [{"frames": np.ascontiguousarray(w[None, :, None], dtype=np.float32)} for w in source]

    def p_collision(self, run: Run, facts: dict, images: np.ndarray, mode: str) -> np.ndarray:
        """p(collision) of every frame a window ends on; NaN for the first four."""
        p = np.full(len(images), np.nan)
        for end in range(DPM_FRAMES - 1, len(images)):
            p[end] = float(run({"frames": windows(images, [end])})["probs"][0, 1])
        return p

    def inputs_lines(self, source: np.ndarray, folder: Path) -> list[str]:
        """Windows [n, 5, 64, 64] as the C++ harness reads them (``inputs.hpp``):
        ``window`` lines naming five 8-bit PGM frames written into ``folder``."""
        windows = np.asarray(source)
        if not (np.array_equal(windows, windows.round()) and windows.min() >= 0 and windows.max() <= 255):
            raise HarnessError("the C++ harness reads 8-bit frames: these DPM windows hold pixels outside whole 0-255")
        frames, lines = {}, []  # identical frames (stride-1 windows share four of five) are written once
        for window in windows.astype(np.uint8):
            names = []
            for frame in window:
                name = frames.setdefault(frame.tobytes(), f"frame{len(frames):05d}.pgm")
                if not (folder / name).exists():
                    (folder / name).write_bytes(b"P5\n%d %d\n255\n" % frame.shape[::-1] + frame.tobytes())
                names.append(name)
            lines.append("window " + " ".join(names))
        return lines
