"""Model inputs for the timed loop, prepared before it (the paper timed the model
only: no data loading or preprocessing inside a query)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..padding import pad_graph
from ..scenes import random_clip, synthetic_frames

CLIP_FRAMES = 40  # the 1043-syn clips average 37.3 frames
CLIP_SEED = 0


@dataclass(frozen=True)
class Inputs:
    feeds: list  # one dict of named arrays per query, cycled
    description: dict


def sg2vec_inputs(facts: dict) -> Inputs:
    """One padded frame per query; the runner carries (h, c) and resets at each
    clip start."""
    rng = np.random.default_rng(CLIP_SEED)
    extra = facts["F"] - 8
    clip = random_clip(rng, CLIP_FRAMES, max_users=facts["n_max"] - 5, extra_columns=max(0, extra))
    feeds = [pad_graph(g, facts["n_max"], facts["R"], facts["F"]).inputs() for g in clip]
    nodes = [g.num_nodes for g in clip]
    return Inputs(
        feeds,
        {
            "source": "synthetic clip: scene graphs built by the paper's extraction rules (sg2vec_edge.scenes), "
            "no recorded clip being available here",
            "seed": CLIP_SEED,
            "frames": CLIP_FRAMES,
            "nodes_min": min(nodes),
            "nodes_max": max(nodes),
            "nodes_mean": float(np.mean(nodes)),
            "per_query": "one frame, LSTM state carried, reset at the clip's start",
        },
    )


def dpm_inputs() -> Inputs:
    frames = synthetic_frames(np.random.default_rng(CLIP_SEED), CLIP_FRAMES)
    windows = [frames[t : t + 5][None, :, None] for t in range(CLIP_FRAMES - 4)]
    return Inputs(
        [{"frames": np.ascontiguousarray(w)} for w in windows],
        {
            "source": "synthetic clip: rendered 64x64 grayscale road frames (sg2vec_edge.scenes), "
            "no recorded clip being available here",
            "seed": CLIP_SEED,
            "frames": CLIP_FRAMES,
            "per_query": "one 5-frame window, stride 1",
        },
    )
