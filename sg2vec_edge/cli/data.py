"""``simulate``, ``extract`` and ``convert``: the three ways to a dataset folder."""

from __future__ import annotations

import time
from pathlib import Path

from ..datasets.detections import extract_dataset
from ..datasets.public import convert_dataset
from ..datasets.simulation import (
    DEFAULT_HORIZON_S,
    DEFAULT_RISKY,
    DEFAULT_VIEW,
    FPS,
    HORIZONS_S,
    VIEWS,
    simulate_dataset,
)
from ..scenegraph.extraction import SIMULATION_RULES, UNITS_FT, Rules
from ..scenegraph.padding import DEFAULT_MAX_NODES, covering_nodes, fitting_max_nodes
from .arguments import add_workers, chosen_workers, given_path, number


def register(commands) -> None:
    simulate = commands.add_parser("simulate", help="generate lane-change clips with highway-env (a dataset folder)")
    simulate.add_argument("--clips", type=number(int, 1), required=True, help="how many clips")
    simulate.add_argument("--seed", type=number(int, 0), default=0, help="the seed of the whole dataset (default 0)")
    simulate.add_argument(
        "--risky-share",
        type=number(float, 0, 1),
        default=DEFAULT_RISKY,
        help=f"share of episodes whose ego waits for a gap under 15 m rather than one of 15 to 30 m (default "
        f"{DEFAULT_RISKY}: about 1 collision clip in 8)",
    )
    simulate.add_argument(
        "--horizon",
        type=number(float, *HORIZONS_S),
        default=DEFAULT_HORIZON_S,
        metavar="S",
        help=f"seconds from a collision clip's end to its impact, rounded to whole frames of 1/{FPS} s (default "
        f"{DEFAULT_HORIZON_S}; 0 ends it at the impact)",
    )
    simulate.add_argument(
        "--view",
        choices=tuple(VIEWS),
        default=DEFAULT_VIEW,
        help="what both models see: forward, the public code's view cone (graph) and a forward camera's view of it "
        f"(DPM); around, every vehicle in range (graph) and the view from above (DPM) (default {DEFAULT_VIEW})",
    )
    simulate.add_argument(
        "--distance-unit",
        choices=tuple(UNITS_FT),
        default=SIMULATION_RULES.unit,
        help="the unit the public code's distance thresholds (4, 7, 10, 16) are read in (default "
        f"{SIMULATION_RULES.unit}, as its CARLA path; ft as the paper's text)",
    )
    simulate.add_argument(
        "--range",
        type=number(float, 0, low_open=True),
        default=SIMULATION_RULES.range_m,
        metavar="M",
        help=f"metres from the ego beyond which vehicles are not recorded (default {SIMULATION_RULES.range_m:g}, "
        "as the public code's recorder)",
    )
    add_workers(simulate, "the episodes")
    simulate.add_argument("--out", type=given_path, required=True, help="the new dataset folder")
    simulate.set_defaults(run=run)

    extract = commands.add_parser("extract", help="a dataset from your own detections (camera boxes or positions)")
    extract.add_argument(
        "detections", type=given_path, metavar="DETECTIONS.json", help="see sg2vec_edge/datasets/detections.py"
    )
    extract.add_argument("--out", type=given_path, required=True, help="the new dataset folder")
    extract.set_defaults(run=run)

    convert = commands.add_parser("convert", help="a dataset from the public sg2vec / DPM pickles")
    convert.add_argument("--scene-graphs", type=given_path, help="an sg-collision-prediction scene-graph pickle")
    convert.add_argument("--frames", type=given_path, help="a DPM pickle of the same clips")
    convert.add_argument("--out", type=given_path, required=True, help="the new dataset folder")
    convert.set_defaults(run=run)


def run(args) -> int:
    return {"simulate": _simulate, "extract": _extract, "convert": _convert}[args.command](args)


def _simulate(args) -> int:
    started = time.monotonic()
    workers = chosen_workers(args)
    rules = Rules(args.distance_unit, args.range)
    clips = simulate_dataset(args.out, args.clips, args.seed, args.risky_share, args.horizon, workers, args.view, rules)
    collisions = sum(c.label for c in clips)
    frames = sum(c.length for c in clips)
    print(
        f"wrote {args.out}: {len(clips)} clips, {collisions} collision ({collisions / len(clips):.1%}), "
        f"{frames / len(clips):.1f} frames each on average, in {time.monotonic() - started:.0f} s on {workers.describe()}"
    )
    _padding_advice(clips)
    return 0


def _extract(args) -> int:
    _written(args.out, extract_dataset(args.detections, args.out))
    return 0


def _convert(args) -> int:
    _written(args.out, convert_dataset(args.scene_graphs, args.frames, args.out))
    return 0


def _written(out: Path, clips) -> None:
    collisions = sum(c.label for c in clips)
    parts = [
        p for p, has in (("scene graphs", clips[0].graphs is not None), ("frames", clips[0].images is not None)) if has
    ]
    print(f"wrote {out}: {len(clips)} clips ({collisions} collision) with {' and '.join(parts)}")
    _padding_advice(clips)


def _padding_advice(clips) -> None:
    """The N_max the dataset's scene graphs need, for ``export --max-nodes``."""
    counts = [g.num_nodes for c in clips if c.graphs is not None for g in c.graphs]
    if not counts:
        return
    needed = fitting_max_nodes(counts)
    advice = (
        f"the default N_max {DEFAULT_MAX_NODES} holds them all"
        if needed <= DEFAULT_MAX_NODES
        else f"export sg2vec with --max-nodes {needed} (the default {DEFAULT_MAX_NODES} holds "
        f"{sum(n <= DEFAULT_MAX_NODES for n in counts) / len(counts):.1%} of the frames)"
    )
    print(
        f"scene graphs of {min(counts)} to {max(counts)} nodes, 99.9% of the frames at most "
        f"{covering_nodes(counts)}: {advice}"
    )
