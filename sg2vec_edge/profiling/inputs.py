"""Model inputs for the timed loop, prepared before it (the paper timed the model
only: no data loading or preprocessing inside a query): a synthetic clip, or a
recorded one from a public pickle or a dataset folder."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..datasets.public import load_public_clips
from ..datasets.reading import read_dataset
from ..errors import GraphError, UserError
from ..models.registry import ModelEntry


@dataclass(frozen=True)
class RecordedClip:
    """A clip to time on: sg2vec's scene graphs or DPM's stride-1 windows [n, 5, 64, 64]."""

    name: str
    label: int
    source: list | np.ndarray  # sg2vec's scene graphs, DPM's windows
    origin: str  # the file or folder it came from


@dataclass(frozen=True)
class Inputs:
    feeds: list  # one dict of named arrays per query, cycled
    description: dict
    source: list | np.ndarray  # what the feeds were made of: sg2vec's scene graphs, DPM's windows [n, 5, 64, 64]


def dataset_clips(folder: Path, entry: ModelEntry) -> list[RecordedClip]:
    """The clips of a dataset folder (``simulate``, ``extract``, ``convert``) as the
    timed loop takes them; a clip with nothing for this model is left out."""
    clips = []
    for clip in read_dataset(folder, copies_meant=True).clips:  # a copy times as the clip does
        source = entry.queries.recorded(clip)
        if source is not None:
            clips.append(RecordedClip(clip.name, clip.label, source, str(folder)))
    if not clips:
        kind = entry.queries
        what = f"{kind.min_frames} {kind.noun} or more" if kind.min_frames > 1 else kind.noun
        raise UserError(
            f"no clip of the dataset {folder} has {what}: give a dataset whose clips have them "
            "(simulate writes scene graphs and frames)"
        )
    return clips


def recorded_clip(path: Path, entry: ModelEntry, index: int) -> RecordedClip:
    """Clip ``index`` of a public pickle or a dataset folder, for ``entry``."""
    if path.is_dir():
        clips = dataset_clips(path, entry)
    else:
        clips = [
            RecordedClip(c.folder, c.label, c.frames, str(path))
            for c in load_public_clips(path, entry.queries.public_format)
        ]
    if index >= len(clips):
        held = f"{len(clips)} clip{'s' if len(clips) != 1 else ''}"
        raise UserError(f"{path} holds {held}: --clip-index must be below {len(clips)}")
    return clips[index]


def model_inputs(entry: ModelEntry, facts: dict, recorded: RecordedClip | None = None) -> Inputs:
    """One query's inputs per frame or window of a recorded clip if given, else of a
    synthetic one."""
    if recorded is None:
        source, description = entry.queries.synthetic(facts)
    else:
        source = recorded.source
        description = {"source": f"recorded clip {recorded.name} (label {recorded.label}) of {recorded.origin}"}
    try:
        feeds = entry.queries.feeds(facts, source)
    except GraphError as exc:
        if recorded is None:
            raise
        raise UserError(f"clip {recorded.name} of {recorded.origin}: {exc}") from None
    return Inputs(feeds, {**description, **entry.queries.describe(source)}, source)
