"""Model inputs for the timed loop, prepared before it (the paper timed the model
only: no data loading or preprocessing inside a query)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..artifacts import DPM_FRAMES
from ..datasets import Clip
from ..errors import UserError
from ..padding import pad_graph
from ..extraction import SKELETON
from ..scenes import random_clip, synthetic_frames

CLIP_FRAMES = 40  # the 1043-syn clips average 37.3 frames
CLIP_SEED = 0


@dataclass(frozen=True)
class Inputs:
    feeds: list  # one dict of named arrays per query, cycled
    description: dict
    source: object  # what the feeds were made of: sg2vec's scene graphs, DPM's windows [n, 5, 64, 64]


def _recorded(clip: Clip, source: str) -> dict:
    return {"source": f"recorded clip {clip.folder} (label {clip.label}) of {source}"}


def dataset_clips(folder, model: str) -> list[Clip]:
    """The clips of a dataset folder (``simulate``, ``extract``, ``convert``) as the
    timed loop takes them: sg2vec's scene graphs, or DPM's stride-1 windows [n, 5, 64, 64].
    A clip of the other model's kind only is left out."""
    from ..clips import read_dataset
    from ..frames import windows

    clips = []
    for clip in read_dataset(folder).clips:
        if model == "sg2vec" and clip.graphs is not None:
            clips.append(Clip(clip.label, clip.name, clip.graphs))
        elif model == "dpm" and clip.images is not None and len(clip.images) >= DPM_FRAMES:
            clips.append(
                Clip(clip.label, clip.name, windows(clip.images, range(DPM_FRAMES - 1, len(clip.images)))[:, :, 0])
            )
    if not clips:
        what = "scene graphs" if model == "sg2vec" else f"{DPM_FRAMES} frames or more"
        raise UserError(
            f"no clip of the dataset {folder} has {what}: give a dataset whose clips have them "
            "(simulate writes scene graphs and frames)"
        )
    return clips


def sg2vec_inputs(facts: dict, recorded: Clip | None = None, source: str = "") -> Inputs:
    """One padded frame per query; the runner carries (h, c) and resets at each
    clip start. A recorded clip if given, else a synthetic one."""
    if recorded is None:
        if facts["n_max"] < len(SKELETON):
            raise UserError(
                f"the sg2vec artifact has N_max={facts['n_max']} node slots, fewer than the {len(SKELETON)} nodes "
                "(road, three lanes, ego) of every synthetic frame: profile it on a recorded clip with --clip, "
                f"or re-export with --max-nodes {len(SKELETON)} or more"
            )
        rng = np.random.default_rng(CLIP_SEED)
        max_users = facts["n_max"] - len(SKELETON)
        clip = random_clip(rng, CLIP_FRAMES, max_users=max_users, extra_columns=max(0, facts["F"] - 8))
        description = {
            "source": "synthetic clip: scene graphs built by the paper's extraction rules "
            "(sg2vec_edge.scenes); pass --clip for a recorded one",
            "seed": CLIP_SEED,
        }
    else:
        clip = recorded.frames
        description = _recorded(recorded, source)
    feeds = [pad_graph(g, facts["n_max"], facts["R"], facts["F"]).inputs() for g in clip]
    nodes = [g.num_nodes for g in clip]
    description.update(
        frames=len(clip),
        nodes_min=min(nodes),
        nodes_max=max(nodes),
        nodes_mean=float(np.mean(nodes)),
        per_query="one frame, LSTM state carried, reset at the clip's start",
    )
    return Inputs(feeds, description, clip)


def dpm_inputs(recorded: Clip | None = None, source: str = "") -> Inputs:
    """One 5-frame window per query, stride 1."""
    if recorded is None:
        frames = synthetic_frames(np.random.default_rng(CLIP_SEED), CLIP_FRAMES)
        windows = np.stack([frames[t : t + DPM_FRAMES] for t in range(CLIP_FRAMES - DPM_FRAMES + 1)])
        description = {
            "source": "synthetic clip: rendered 64x64 grayscale road frames (sg2vec_edge.scenes); "
            "pass --frames for a recorded one",
            "seed": CLIP_SEED,
        }
    else:
        windows = recorded.frames
        description = _recorded(recorded, source)
    feeds = [{"frames": np.ascontiguousarray(w[None, :, None], dtype=np.float32)} for w in windows]
    description.update(windows=len(feeds), per_query="one 5-frame window, stride 1")
    return Inputs(feeds, description, windows)
