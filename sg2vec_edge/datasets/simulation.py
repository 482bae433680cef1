"""Lane-change clips from highway-env (a multi-lane highway with IDM/MOBIL traffic).

Each episode is one clip, and every episode is the same manoeuvre: on a three-lane
highway the ego is swapped for an IDM driver that never changes lanes on its own;
after a random delay it is told to change into an adjacent lane as soon as a car
ahead in that lane is within a gap it drew (lengthwise, centre to centre; ahead, where
the view cone of the scene graphs sees it): in a share
``risky_share`` of the episodes from 0 to ``RISKY_GAP_M``, in the others from there to
``GAP_M``, just large enough (it changes anyway after ``LONGEST_WAIT`` frames). Its
lane change is slower than highway-env's default (``LANE_CHANGE_S``), as a driver's.
An episode whose ego crashes within ``AFTER_CHANGE_S`` of the change is a collision
clip, the others safe ones, so safe and collision episodes have the same traffic and a
car as near in the target lane; only the outcome tells them apart.

A collision clip ends ``horizon`` seconds before the frame of impact (which the
dataset records, past the clip's last frame when the horizon is not 0). A safe clip
ends at the same phase of the manoeuvre: its offset from the start of the lane change
is drawn from the collision clips' offsets (impact minus start of change, less the
horizon), so the end of a clip says nothing of its label. Clips are ``CLIP_FRAMES``
long, whatever their label. One frame is one simulation step of 1/15 s (highway-env's
default rate).

The scene graphs follow the public code's CARLA path (``extraction.SIMULATION_RULES``:
its thresholds in metres, the vehicles within 100 m of the ego), and both models see
the same field of view (``VIEWS``): ``forward``, the public code's view cone for the
graph and a forward camera's view of that cone for DPM; or ``around``, every vehicle
in range for the graph and the view from above, centred on the ego, for DPM.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .. import __version__
from ..scenegraph.extraction import (
    CAR,
    FEET_PER_METRE,
    SIMULATION_RULES,
    RoadObject,
    Rules,
    frame_graph,
    to_ego_frame,
)
from ..scenegraph.vocabulary import SG_COLLISION
from ..util.versions import installed, source_commit
from ..util.workers import Workers, run_tasks
from .format import Clip, check_new_folder, write_dataset
from .frames import render

FPS = 15
LANES = 3
VEHICLES = 20
DENSITY = 1.5
RISKY_GAP_M = 15.0
GAP_M = 30.0
# The ego's lateral time constant (highway-env's ControlledVehicle.TAU_LATERAL, 0.6 s
# by default, which crosses a lane in about a second; drivers take several).
LANE_CHANGE_S = 2.0
# Clip length in frames: uniform in this range, about the paper's 34 (271-syn).
CLIP_FRAMES = (30, 38)
# The earliest frame a lane change may begin, from reset, before the horizon's frames:
# room for a whole clip before any clip's end.
FIRST_CHANGE = (40, 70)
LONGEST_WAIT = 60  # frames the ego waits for its gap before it changes anyway
AFTER_CHANGE_S = 4.0  # how long an episode runs after the change begins, unless it crashes
DEFAULT_RISKY = 0.9
# The field of view both models see, by ``simulate --view``: the scene graph's nodes
# and the DPM frame's view (``frames.FRAME_VIEWS``).
VIEWS = {"forward": ("cone", "forward"), "around": ("around", "top-down")}
DEFAULT_VIEW = "forward"
# Where the simulated clips depart from the public code's CARLA ones.
DEPARTURES = (
    "highway-env's top-down road instead of CARLA's camera: the road users the public code's recorder would keep "
    "(within its range of the ego) are taken from the simulator, and the DPM frames are drawn from the same "
    "positions rather than rendered by a camera",
    f"the ego changes lanes with highway-env's lateral controller at a time constant of {LANE_CHANGE_S:g} s "
    "(its default 0.6 s crosses a lane in about a second)",
)
AROUND_DEPARTURE = (
    "--view around: every vehicle within range becomes a node, in any direction, rather than those in the public "
    "code's view cone, so that the graph covers what DPM's frame from above shows"
)
DEFAULT_HORIZON_S = 1.0
HORIZONS_S = (0.0, 3.0)  # the horizons simulate accepts


@dataclass(frozen=True)
class SimFrame:
    """The ego and the road users around it (ego frame, feet, with footprints), and
    the lane boundaries as ``(y at x = 0, slope dy/dx)`` in the ego frame."""

    ego: RoadObject
    objects: tuple[RoadObject, ...]
    lane_lines: tuple[tuple[float, float], ...]
    travelled: float  # how far the ego has driven along the road (ft): the phase of the lane marks


@dataclass(frozen=True)
class Episode:
    """An episode's frames from ``first`` on (earlier ones can be in no clip), the
    frame its lane change began (None if it crashed before), its frame of impact
    (None if safe), and the length its clip is to have."""

    frames: list[SimFrame]
    first: int
    change: int | None
    impact: int | None
    length: int
    episode_seed: int
    gap_m: float


@dataclass(frozen=True)
class SimClip:
    """A clip cut from an episode; its frame indices count from its first frame, so
    ``impact_frame`` is past its end when the clip ends before the impact, and
    ``change_frame`` past it when the clip ends before the lane change began."""

    frames: list[SimFrame]
    label: int
    impact_frame: int | None
    change_frame: int | None
    episode_seed: int
    gap_m: float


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
        if vehicle is not ego:
            x, y = to_ego_frame(vehicle.position, ego.position, ego.heading)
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


def simulate_episode(env, seed: int, risky_share: float, horizon_frames: int = 0) -> Episode:
    """One episode, run until its ego crashes or ``AFTER_CHANGE_S`` after its lane change began."""
    from highway_env.vehicle.behavior import IDMVehicle

    rng = np.random.default_rng(seed)
    env.reset(seed=int(rng.integers(2**31)))
    world = env.unwrapped
    road = world.road
    ego = IDMVehicle.create_from(world.vehicle)
    ego.enable_lane_change = False
    ego.KP_LATERAL = 1 / LANE_CHANGE_S
    road.vehicles[road.vehicles.index(world.vehicle)] = ego
    world.controlled_vehicles = [ego]
    length = int(rng.integers(CLIP_FRAMES[0], CLIP_FRAMES[1] + 1))
    first_change = int(rng.integers(*FIRST_CHANGE)) + horizon_frames
    gap = float(rng.uniform(0, RISKY_GAP_M) if rng.random() < risky_share else rng.uniform(RISKY_GAP_M, GAP_M))
    direction = int(rng.choice([-1, 1]))
    after = round(AFTER_CHANGE_S * FPS)
    frames, changed = [], None
    while True:
        step = len(frames)
        if changed is None and step >= first_change:
            start, end, lane = ego.lane_index
            target = lane + direction if 0 <= lane + direction < LANES else lane - direction
            within_gap = any(
                v is not ego and v.lane_index[2] == target and 0 < v.position[0] - ego.position[0] < gap
                for v in road.vehicles
            )
            if within_gap or step >= first_change + LONGEST_WAIT:
                ego.target_lane_index = (start, end, target)
                changed = step
        road.act()
        road.step(1 / FPS)
        frames.append(_frame(road, ego))
        if ego.crashed or (changed is not None and len(frames) - 1 >= changed + after):
            impact = len(frames) - 1 if ego.crashed else None
            # No clip ends before the lane change less the horizon, nor begins a clip before that.
            first = 0 if changed is None else max(0, changed - horizon_frames - CLIP_FRAMES[1])
            return Episode(frames[first:], first, changed, impact, length, seed, gap)


def cut(episode: Episode, end: int) -> SimClip | None:
    """The clip of ``episode`` whose last frame is ``end`` (counted from reset), or
    None where the episode has too few frames before it."""
    start = end - episode.length + 1
    if start < episode.first:
        return None
    shift = lambda frame: None if frame is None else frame - start  # noqa: E731
    return SimClip(
        episode.frames[start - episode.first : end + 1 - episode.first],
        int(episode.impact is not None),
        shift(episode.impact),
        shift(episode.change),
        episode.episode_seed,
        episode.gap_m,
    )


def episode_seed(seed: int, index: int) -> int:
    """The seed of a dataset's ``index``-th episode: its ``index``-th child of the
    dataset's seed, whichever worker runs it."""
    return int(np.random.SeedSequence(seed, spawn_key=(index,)).generate_state(1)[0])


@functools.cache
def _process_env():
    """This process's environment, made once: every episode resets it with its own seed."""
    return make_env()


def _run_episode(run: tuple[int, float, int], index: int) -> Episode:
    """Episode ``index`` of the run ``(seed, risky_share, horizon_frames)``, as a worker runs it."""
    seed, risky_share, horizon = run
    return simulate_episode(_process_env(), episode_seed(seed, index), risky_share, horizon)


def _kept(episode: Episode, horizon: int) -> SimClip | Episode | None:
    """A collision episode's clip, a safe episode itself (cut once the collisions'
    offsets are known), or None: a crash before the lane change (not the manoeuvre
    these clips are of), or too early for a whole clip before the horizon."""
    if episode.impact is None:
        return episode
    if episode.change is None:
        return None
    return cut(episode, episode.impact - horizon)


def simulate(
    count: int,
    seed: int,
    risky_share: float = DEFAULT_RISKY,
    horizon_s: float = DEFAULT_HORIZON_S,
    workers: Workers = Workers(),
) -> list[SimClip]:
    """``count`` clips, deterministic for ``seed`` whatever ``workers`` run them: those
    of the first ``count`` episodes, by index, that give one."""
    horizon = round(horizon_s * FPS)
    kept: dict[int, SimClip | Episode] = {}
    ran = 0  # episodes run, by index: 0 .. ran - 1
    while len(kept) < count:
        # As many more as are missing, and at least one per worker; any past the
        # count'th kept one are dropped below, so the clips do not depend on the batches.
        batch = range(ran, ran + max(count - len(kept), workers.count))
        episodes = run_tasks(
            _run_episode,
            list(batch),
            workers,
            shared=(seed, risky_share, horizon),
            describe=f"simulate ({len(kept)} of {count} clips kept)",
            unit="episode",
        )
        kept.update((i, k) for i, e in zip(batch, episodes) if (k := _kept(e, horizon)) is not None)
        ran = batch.stop
    chosen = sorted(kept)[:count]
    clips_and_safe = [kept[i] for i in chosen]
    offsets = [
        c.impact_frame - c.change_frame for c in clips_and_safe if isinstance(c, SimClip) and c.change_frame is not None
    ]
    offsets = [o for o in offsets if o >= 0] or list(range(round(AFTER_CHANGE_S * FPS) + 1))
    # The child after the last episode used: the one a run of exactly those episodes spawns next.
    draw = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(chosen[-1] + 1,)))
    return [
        k if isinstance(k, SimClip) else cut(k, k.change + int(draw.choice(offsets)) - horizon) for k in clips_and_safe
    ]


def rules_for(view: str = DEFAULT_VIEW, rules: Rules = SIMULATION_RULES) -> Rules:
    """The scene graph's rules of ``view``, from ``rules``' unit and range."""
    return replace(rules, view=VIEWS[view][0])


def to_clip(sim: SimClip, name: str, view: str = DEFAULT_VIEW, rules: Rules = SIMULATION_RULES):
    """A simulated clip as a dataset clip seen in ``view``: each frame's scene graph by
    the extraction rules, and its DPM frame drawn by ``frames.render``."""
    graph_rules = rules_for(view, rules)
    graphs = [frame_graph(list(f.objects), graph_rules) for f in sim.frames]
    images = np.stack([render(f, VIEWS[view][1], graph_rules.feet_per_unit) for f in sim.frames])
    return Clip(name, sim.label, sim.impact_frame, graphs, images)


def simulate_dataset(
    folder: Path,
    count: int,
    seed: int,
    risky_share: float = DEFAULT_RISKY,
    horizon_s: float = DEFAULT_HORIZON_S,
    workers: Workers = Workers(),
    view: str = DEFAULT_VIEW,
    rules: Rules = SIMULATION_RULES,
) -> list[Clip]:
    """``count`` clips simulated with ``seed``, written as a new dataset folder with
    how they were made (nothing of how long it took, or where: the folder is the same
    bytes however many workers made it); the clips."""
    check_new_folder(folder)
    simulated = simulate(count, seed, risky_share, horizon_s, workers)
    return write_simulated(folder, simulated, seed, risky_share, horizon_s, view, rules)


def write_simulated(
    folder: Path,
    simulated: list[SimClip],
    seed: int,
    risky_share: float,
    horizon_s: float,
    view: str = DEFAULT_VIEW,
    rules: Rules = SIMULATION_RULES,
) -> list[Clip]:
    """The clips of ``simulate(len(simulated), seed, risky_share, horizon_s)`` seen in
    ``view``, written as a new dataset folder: the same bytes as ``simulate_dataset``
    of those settings, so one simulation can be written in several views."""
    check_new_folder(folder)
    clips = [to_clip(sim, f"sim-{seed}-{number:05d}", view, rules) for number, sim in enumerate(simulated)]
    graph_rules = rules_for(view, rules)
    provenance = {
        "source": "highway-env lane-change episodes (sg2vec_edge.datasets.simulation)",
        "simulator": versions(),
        "config": config(),
        "seed": seed,
        "risky_share": risky_share,
        "horizon_s": horizon_s,
        "horizon_frames": round(horizon_s * FPS),
        "lane_change_time_constant_s": LANE_CHANGE_S,
        "view": view,
        "scene_graph_rules": graph_rules.as_dict(),
        "departures_from_public_code": list(DEPARTURES) + ([AROUND_DEPARTURE] if view == "around" else []),
        "episode_seeds": [sim.episode_seed for sim in simulated],
        "gaps_m": [round(sim.gap_m, 3) for sim in simulated],
        # Counted from each clip's first frame: past its end where the clip ends before the change.
        "lane_change_frames": [sim.change_frame for sim in simulated],
        "sg2vec_edge": {"version": __version__, "commit": source_commit()},
        "scene_graphs": "sg2vec_edge.scenegraph.extraction: the rules of AICPS/sg-collision-prediction "
        f"(relation_extractor.py, scene_graph.py), its vocabulary, its thresholds in {graph_rules.unit}",
        "frames": f"sg2vec_edge.datasets.frames.render: the {VIEWS[view][1]} view drawn with OpenCV",
    }
    write_dataset(folder, clips, SG_COLLISION, FPS, provenance)
    return clips
