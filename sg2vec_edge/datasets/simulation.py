"""Lane-change clips from highway-env (a multi-lane highway with IDM/MOBIL traffic).

Each episode is one clip. On a three-lane highway the ego is swapped for an IDM
driver that never changes lanes on its own; after a random delay it is told to
change into an adjacent lane. In a share ``risky_share`` of the episodes it waits
for a gap that is too small (a car in the target lane within a random 0 to
``RISKY_GAP_M`` of it, lengthwise) and cuts in; otherwise it waits until no car in
the target lane is within ``SAFE_GAP_M``. Either gives up waiting after
``LONGEST_WAIT`` frames and changes anyway. An episode whose ego crashes
gives a collision clip, the ``length`` frames up to and including the frame of
impact; one without a crash gives a safe clip of the same length ending the same
few frames after the lane change began as crashes typically follow it. One frame is
one simulation step of 1/15 s (highway-env's default rate).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from ..scenegraph.extraction import CAR, FEET_PER_METRE, VISIBLE_FT, RoadObject, frame_graph, to_ego_frame
from ..scenegraph.vocabulary import SG_COLLISION
from ..util.versions import installed, source_commit
from .format import Clip, check_new_folder, write_dataset
from .frames import render

FPS = 15
LANES = 3
VEHICLES = 20
DENSITY = 1.5
SAFE_GAP_M = 20.0
RISKY_GAP_M = 15.0
# Clip length in frames: uniform in this range, about the paper's 34 (271-syn).
CLIP_FRAMES = (30, 38)
# Frames from the start of a lane change to a safe clip's end: the span in which
# crashes followed it in trial runs (4 to 15 frames).
AFTER_CHANGE = (4, 15)
FIRST_CHANGE = (40, 70)  # the earliest frame a lane change may begin, from reset
LONGEST_WAIT = 60  # frames a careful ego waits for a gap before it gives up and changes anyway
# Objects farther than this are left out of a frame (the renderer's view; the scene
# graph keeps only those within the rules' 25 ft).
VIEW_FT = 150.0
DEFAULT_RISKY = 0.55


@dataclass(frozen=True)
class SimFrame:
    """The ego and the road users around it (ego frame, feet, with footprints), and
    the lane boundaries as ``(y at x = 0, slope dy/dx)`` in the ego frame."""

    ego: RoadObject
    objects: tuple[RoadObject, ...]
    lane_lines: tuple[tuple[float, float], ...]
    travelled: float  # how far the ego has driven along the road (ft): the phase of the lane marks


@dataclass(frozen=True)
class SimClip:
    frames: list[SimFrame]
    label: int
    impact_frame: int | None
    episode_seed: int
    risky: bool


def versions() -> dict:
    return {name: installed(name) for name in ("highway-env", "gymnasium", "numpy")}


def config() -> dict:
    """The highway-env settings, recorded in the dataset's provenance."""
    return {
        "env": "highway-v0",
        "lanes_count": LANES,
        "vehicles_count": VEHICLES,
        "vehicles_density": DENSITY,
        "simulation_frequency": FPS,
        "policy_frequency": FPS,
        "duration": 1000,
    }


def make_env():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gymnasium's notes on render modes and env checkers
        import gymnasium
        import highway_env

        gymnasium.register_envs(highway_env)
        settings = config()
        return gymnasium.make(settings.pop("env"), config=settings)


def _footprint(vehicle, ego, x: float, y: float, lane: int | None) -> RoadObject:
    return RoadObject(
        CAR,
        float(x),
        float(y),
        lane,
        vehicle.LENGTH * FEET_PER_METRE,
        vehicle.WIDTH * FEET_PER_METRE,
        float(vehicle.heading - ego.heading),
    )


def _frame(road, ego) -> SimFrame:
    objects = []
    for vehicle in road.vehicles:
        if vehicle is ego:
            continue
        x, y = to_ego_frame(vehicle.position, ego.position, ego.heading)
        if math.hypot(x, y) <= VIEW_FT:
            objects.append(_footprint(vehicle, ego, x, y, vehicle.lane_index[2] - ego.lane_index[2]))
    lines = []
    start, end, _ = ego.lane_index
    for lane_id in range(len(road.network.graph[start][end])):
        lane = road.network.get_lane((start, end, lane_id))
        for side in (-0.5, 0.5):
            point = lane.position(lane.local_coordinates(ego.position)[0], side * lane.width_at(0))
            _, y = to_ego_frame(point, ego.position, ego.heading)
            lines.append((round(float(y), 6), math.tan(-ego.heading)))
    travelled = float(ego.lane.local_coordinates(ego.position)[0] * FEET_PER_METRE)
    return SimFrame(_footprint(ego, ego, 0.0, 0.0, 0), tuple(objects), tuple(sorted(set(lines))), travelled)


def simulate_episode(env, seed: int, risky_share: float) -> SimClip | None:
    """One episode; None when it cannot give a clip (a crash before enough frames)."""
    from highway_env.vehicle.behavior import IDMVehicle

    rng = np.random.default_rng(seed)
    env.reset(seed=int(rng.integers(2**31)))
    world = env.unwrapped
    road = world.road
    ego = IDMVehicle.create_from(world.vehicle)
    ego.enable_lane_change = False
    road.vehicles[road.vehicles.index(world.vehicle)] = ego
    world.controlled_vehicles = [ego]
    length = int(rng.integers(CLIP_FRAMES[0], CLIP_FRAMES[1] + 1))
    first_change = int(rng.integers(*FIRST_CHANGE))
    risky = bool(rng.random() < risky_share)
    gap = float(rng.uniform(0, RISKY_GAP_M)) if risky else SAFE_GAP_M
    direction = int(rng.choice([-1, 1]))
    tail = int(rng.integers(AFTER_CHANGE[0], AFTER_CHANGE[1] + 1))
    frames, changed = [], None
    while True:
        step = len(frames)
        if changed is None and step >= first_change:
            start, end, lane = ego.lane_index
            target = lane + direction if 0 <= lane + direction < LANES else lane - direction
            within_gap = any(
                v is not ego and v.lane_index[2] == target and abs(v.position[0] - ego.position[0]) < gap
                for v in road.vehicles
            )
            if within_gap == risky or step >= first_change + LONGEST_WAIT:
                ego.target_lane_index = (start, end, target)
                changed = step
        road.act()
        road.step(1 / FPS)
        frames.append(_frame(road, ego))
        if ego.crashed:
            if len(frames) < length:
                return None
            return SimClip(frames[-length:], 1, length - 1, seed, risky)
        if changed is not None and len(frames) - 1 >= changed + tail:
            return SimClip(frames[-length:], 0, None, seed, risky)


def simulate(count: int, seed: int, risky_share: float = DEFAULT_RISKY) -> list[SimClip]:
    """``count`` clips, deterministic for ``seed``; episodes that give no clip are
    replaced by further ones of the same seed sequence."""
    from tqdm import tqdm

    env = make_env()
    seeds = np.random.SeedSequence(seed)
    clips = []
    # Off where stderr is no terminal (disable=None): a log would keep the bar above a late error.
    with tqdm(total=count, desc="simulate", unit="clip", disable=None, leave=False) as bar:
        while len(clips) < count:
            clip = simulate_episode(env, int(seeds.spawn(1)[0].generate_state(1)[0]), risky_share)
            if clip is not None:
                clips.append(clip)
                bar.update()
                bar.set_postfix(collisions=sum(c.label for c in clips))
    env.close()
    return clips


def to_clip(sim: SimClip, name: str, radius: float = VISIBLE_FT):
    """A simulated clip as a dataset clip: each frame's scene graph by the extraction
    rules, and its DPM frame drawn by ``frames.render``."""
    graphs = [frame_graph(list(f.objects), radius, f.ego) for f in sim.frames]
    images = np.stack([render(f) for f in sim.frames])
    return Clip(name, sim.label, sim.impact_frame, graphs, images)


def simulate_dataset(folder: Path, count: int, seed: int, risky_share: float = DEFAULT_RISKY) -> list[Clip]:
    """``count`` clips simulated with ``seed``, written as a new dataset folder with
    how they were made; the clips."""
    check_new_folder(folder)
    started = time.monotonic()
    simulated = simulate(count, seed, risky_share)
    clips = [to_clip(sim, f"sim-{seed}-{number:05d}") for number, sim in enumerate(simulated)]
    provenance = {
        "source": "highway-env lane-change episodes (sg2vec_edge.datasets.simulation)",
        "simulator": versions(),
        "config": config(),
        "seed": seed,
        "risky_share": risky_share,
        "episode_seeds": [sim.episode_seed for sim in simulated],
        "sg2vec_edge": {"version": __version__, "commit": source_commit()},
        "scene_graphs": "sg2vec_edge.scenegraph.extraction rules, sg-collision-prediction vocabulary, 25 ft radius",
        "frames": "sg2vec_edge.datasets.frames.render: top-down ego-centred view drawn with OpenCV",
        "seconds": round(time.monotonic() - started, 1),
    }
    write_dataset(folder, clips, SG_COLLISION, FPS, provenance)
    return clips
