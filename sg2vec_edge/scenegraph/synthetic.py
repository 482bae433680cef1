"""Synthetic scene graphs (random road users put through the extraction rules of
``extraction``) and synthetic road frames: profiling input where no recorded clip is
given, and test input."""

from __future__ import annotations

import math

import numpy as np

from .extraction import BICYCLE, CAR, LIGHT, MOTO, PED, SIGN, SKELETON, VISIBLE_FT, RoadObject, frame_graph
from .padding import SceneGraph, scene_graph


def random_frame(rng: np.random.Generator, num_users: int, extra_columns: int = 0) -> SceneGraph:
    """One frame: node 0 road, 1-3 lanes (left, middle, right), 4 ego, then
    ``num_users`` road users at random positions ahead in the ego frame (x ahead, y
    right, feet), in the view cone, so all of them are nodes."""
    users = []
    for _ in range(num_users):
        x = float(rng.uniform(3, 40))
        users.append(
            RoadObject(
                int(rng.choice([CAR, CAR, CAR, MOTO, BICYCLE, PED, SIGN, LIGHT])),
                x,
                float(rng.uniform(-1, 1) * min(14.0, x)),  # at most 45 degrees off: in view
                heading=float(rng.uniform(-0.3, 0.3)),
            )
        )
    graph = frame_graph(users)
    if not extra_columns:
        return graph
    # Relative position and distance in units of the 25 ft of the public code's visible relation.
    positions = [(0.0, 0.0)] * len(SKELETON) + [(u.x, u.y) for u in users]
    xyzd = np.array([(x, y, 0.0, math.hypot(x, y)) for x, y in positions], np.float32) / VISIBLE_FT
    features = np.concatenate([graph.node_features, xyzd[:, :extra_columns]], axis=1)
    return scene_graph(features, graph.edge_index, graph.edge_type)


def random_clip(rng: np.random.Generator, frames: int, max_users: int, extra_columns: int = 0) -> list[SceneGraph]:
    return [random_frame(rng, int(rng.integers(0, max_users + 1)), extra_columns) for _ in range(frames)]


def synthetic_frames(rng: np.random.Generator, count: int, size: int) -> np.ndarray:
    """Grayscale road-scene frames [count, size, size], raw 0-255: a darker road
    with lane marks and a few bright vehicles drifting towards the camera."""
    rows, cols = np.mgrid[0:size, 0:size]
    base = np.where(np.abs(cols - size / 2) < (rows + 8) * 0.5, 70.0, 140.0)  # road trapezoid on verge
    base[(np.abs(cols - size / 2) < 1) & (rows % 8 < 4)] = 230.0  # centre line
    vehicles = [
        (rng.uniform(0, size / 3), rng.uniform(size / 3, 2 * size / 3), rng.uniform(0.5, 1.5)) for _ in range(3)
    ]
    frames = np.empty((count, size, size), np.float32)
    for t in range(count):
        frame = base.copy()
        for row0, col0, speed in vehicles:
            row = (row0 + speed * t) % size
            half = 2 + row / 10
            frame[(np.abs(rows - row) < half) & (np.abs(cols - col0) < half * 1.4)] = 200.0
        frames[t] = np.clip(frame + rng.normal(0, 4, frame.shape), 0, 255).round()
    return frames
