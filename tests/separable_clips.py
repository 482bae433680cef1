"""A scene-graph set a model can learn: a car in the next lane that, in each collision
clip (every third), closes in to touch the ego."""

from __future__ import annotations

import numpy as np

from sg2vec_edge.datasets.format import Clip, Dataset
from sg2vec_edge.scenegraph.extraction import CAR, RoadObject, frame_graph
from sg2vec_edge.scenegraph.vocabulary import SG_COLLISION


def approaching_clip(rng, collision: bool, frames: int = 12) -> list:
    """A car in the next lane; in a collision clip it closes in to touch the ego."""
    start = rng.uniform(18, 24)
    end = 0.5 if collision else start + rng.uniform(-3, 3)
    return [
        frame_graph([RoadObject(CAR, float(x), 11.0 if not collision else float(x) / 2, 1)])
        for x in np.linspace(start, end, frames)
    ]


def separable(count: int = 24, seed: int = 0) -> Dataset:
    rng = np.random.default_rng(seed)
    clips = []
    for number in range(count):
        collision = number % 3 == 0
        clips.append(
            Clip(f"c{number}", int(collision), 11 if collision else None, approaching_clip(rng, collision), None)
        )
    return Dataset(None, clips, SG_COLLISION.as_dict(), 15, {})
