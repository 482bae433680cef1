"""Synthetic scene graphs built by the extraction rules of the sg2vec paper, in the
sg-collision-prediction vocabulary: one road, three relative lanes, the ego, and road
users with proximity, directional and lateral relations. Used as profiling input
where no recorded clip is given, and by the tests."""

from __future__ import annotations

import math

import numpy as np

from .artifacts import DPM_SIZE
from .padding import SceneGraph, scene_graph

CAR, MOTO, BICYCLE, PED, LANE, LIGHT, SIGN, ROAD = range(8)
IS_IN, NEAR_COLL, SUPER_NEAR, VERY_NEAR, NEAR, VISIBLE = range(6)
IN_D_FRONT_OF, IN_S_FRONT_OF, AT_D_REAR_OF, AT_S_REAR_OF, TO_LEFT_OF, TO_RIGHT_OF = range(6, 12)
PROXIMITY = ((4, NEAR_COLL), (7, SUPER_NEAR), (10, VERY_NEAR), (16, NEAR), (25, VISIBLE))
# Every frame's first nodes: the road, the three relative lanes (left, middle, right), the ego.
SKELETON = (ROAD, LANE, LANE, LANE, CAR)


def _lanes(y: float) -> list[int]:
    lanes = []
    if y < -6:
        lanes.append(0)
    if abs(y) <= 9:
        lanes.append(1)
    if y > 6:
        lanes.append(2)
    return lanes


def random_frame(rng: np.random.Generator, num_users: int, extra_columns: int = 0) -> SceneGraph:
    """One frame: node 0 road, 1-3 lanes (left, middle, right), 4 ego, then road users
    at random positions in the ego frame (x ahead, y lateral, feet)."""
    types = list(SKELETON)
    positions = [(0.0, 0.0)] * len(SKELETON)
    for _ in range(num_users):
        types.append(int(rng.choice([CAR, CAR, CAR, MOTO, BICYCLE, PED, SIGN, LIGHT])))
        positions.append((float(rng.uniform(-30, 30)), float(rng.uniform(-14, 14))))
    edges = [(lane, 0, IS_IN) for lane in (1, 2, 3)] + [(4, 2, IS_IN)]
    ego = 4
    for v in range(5, len(types)):
        x, y = positions[v]
        for lane in _lanes(y):
            edges.append((v, 1 + lane, IS_IN))
        d = math.hypot(x, y)
        for limit, relation in PROXIMITY:
            if d <= limit:
                edges.extend([(v, ego, relation), (ego, v, relation)])
                break
        if types[v] == CAR and d <= 16:
            angle = abs(math.degrees(math.atan2(y, x)))
            relation = (
                AT_D_REAR_OF
                if angle <= 45
                else AT_S_REAR_OF
                if angle <= 90
                else (IN_S_FRONT_OF if angle <= 135 else IN_D_FRONT_OF)
            )
            edges.extend([(ego, v, relation), (v, ego, relation)])
        if y < -6:
            edges.append((v, ego, TO_LEFT_OF))
        elif y > 6:
            edges.append((v, ego, TO_RIGHT_OF))
    features = np.zeros((len(types), 8 + extra_columns), np.float32)
    features[np.arange(len(types)), types] = 1.0
    if extra_columns:
        # Relative position and distance in units of the 25 ft visibility radius.
        xyz = np.array([(x, y, 0.0, math.hypot(x, y)) for x, y in positions], np.float32) / 25.0
        features[:, 8:] = xyz[:, :extra_columns]
    src, dst, rel = zip(*edges)
    return scene_graph(features, np.array([src, dst]), np.array(rel))


def random_clip(rng: np.random.Generator, frames: int, max_users: int, extra_columns: int = 0) -> list[SceneGraph]:
    return [random_frame(rng, int(rng.integers(0, max_users + 1)), extra_columns) for _ in range(frames)]


def synthetic_frames(rng: np.random.Generator, count: int, size: int = DPM_SIZE) -> np.ndarray:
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
