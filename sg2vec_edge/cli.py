"""The ``sg2vec-edge`` command line. The only place that prints or exits."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from . import __version__
from .artifacts import MODELS
from .errors import UserError, first_line
from .files import cannot
from .meters import MeterOptions
from .padding import DEFAULT_MAX_NODES
from .runner import MODES as SG2VEC_MODES
from .runtimes import RUNTIMES, provider_names, runtime_device

PROG = "sg2vec-edge"
MAX_NODES_LIMIT = 512
# What export and the torch runtimes need beyond a board install (ONNX Runtime, NumPy, psutil).
WORKSTATION_MODULES = ("torch", "onnx", "onnxscript")
# What simulate, extract, train and evaluate need beyond it: the [train] extra.
TRAIN_MODULES = ("highway_env", "gymnasium", "sklearn", "cv2", "tqdm")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, as for every user error
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _whole(minimum: int):
    """An argparse type: a whole number of at least ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"'{text}' is not a whole number") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        return value

    return parse


_positive_int = _whole(1)


def _max_nodes(text: str) -> int:
    value = _positive_int(text)
    if value > MAX_NODES_LIMIT:
        raise argparse.ArgumentTypeError(
            f"{value} is more than {MAX_NODES_LIMIT}: the dense adjacency [1, R, N_max, N_max] would exceed "
            f"{12 * MAX_NODES_LIMIT**2 * 4 // 10**6} MB per frame"
        )
    return value


def _ratio(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {value}")
    return value


def _add_export(commands) -> None:
    export = commands.add_parser("export", help="write TorchScript and ONNX artifacts and manifest.json")
    export.add_argument("--model", choices=(*MODELS, "all"), default="all")
    export.add_argument(
        "--checkpoint",
        type=Path,
        help="a state_dict (this project's or the public PyG layout); needs --model sg2vec or dpm",
    )
    export.add_argument(
        "--untrained",
        action="store_true",
        help="export seeded untrained weights instead of the bundled trained ones (for tests of the toolchain)",
    )
    export.add_argument(
        "--max-nodes",
        type=_max_nodes,
        default=DEFAULT_MAX_NODES,
        help=f"N_max, the node slots of the padded sg2vec inputs (default {DEFAULT_MAX_NODES})",
    )
    export.add_argument(
        "--pooling-ratio",
        type=_ratio,
        help="SAGPool ratio of sg2vec (default 0.25, the paper's; the public code's default is 0.5)",
    )
    export.add_argument(
        "--target", default="host", help="a shipped target's name or a target .toml path (default host)"
    )
    export.add_argument("--out", type=Path, default=Path("export"), help="output folder (default export/)")
    export.set_defaults(handler=_export)


def _add_profile(commands) -> None:
    profile = commands.add_parser("profile", help="measure AIT, size, power and energy per frame of the artifacts")
    profile.add_argument("--target", required=True, help="a shipped target's name or a target .toml path")
    profile.add_argument("--model", choices=(*MODELS, "all"), default="all")
    profile.add_argument(
        "--runtime",
        choices=tuple(RUNTIMES),
        default="onnxruntime",
        help="onnxruntime (default), torchscript, eager PyTorch with the exported weights, the C++ harness "
        "(cpp-onnxruntime, cpp-libtorch; built on first use), or TensorRT's trtexec",
    )
    profile.add_argument(
        "--providers",
        help="ONNX Runtime's execution providers in order, e.g. tensorrt,cuda,cpu (default cpu); "
        "one this install lacks is an error",
    )
    profile.add_argument("--trtexec", type=Path, help="the trtexec program (default: on PATH or /usr/src/tensorrt/bin)")
    profile.add_argument("--fp16", action="store_true", help="trtexec: build the engine with FP16 kernels allowed")
    profile.add_argument(
        "--meter",
        default="auto",
        help="auto (default), none, rapl, tegrastats, ina3221, nvml, "
        "or csv:PATH (an external meter's log, written during the run)",
    )
    profile.add_argument(
        "--rail",
        action="append",
        default=[],
        help="a tegrastats / INA3221 rail to count (repeatable); default: the target's module-input rail",
    )
    profile.add_argument(
        "--duration", type=_seconds, default=10.0, help="the measured run window per model, s (default 10)"
    )
    profile.add_argument("--idle", type=_seconds, default=5.0, help="the idle window before it, s (default 5)")
    profile.add_argument("--warmup", type=_whole(0), default=100, help="warm-up queries, excluded (default 100)")
    profile.add_argument(
        "--min-queries",
        type=_positive_int,
        default=1024,
        help="timed queries at least (default 1024, MLPerf's SingleStream minimum)",
    )
    profile.add_argument("--threads", type=_positive_int, default=1, help="intra-op threads (default 1)")
    profile.add_argument("--cpus", type=_cpu_list, help="pin to these CPUs, e.g. 0 or 2,3")
    profile.add_argument(
        "--clip",
        type=Path,
        help="a scene-graph dataset pickle (sg-collision-prediction format) or a dataset folder "
        "(simulate, extract, convert) whose clip sg2vec is timed on (default: a synthetic clip)",
    )
    profile.add_argument(
        "--frames",
        type=Path,
        help="a DPM dataset pickle or a dataset folder whose clip's windows DPM is timed on (default: synthetic frames)",
    )
    profile.add_argument("--clip-index", type=_whole(0), default=0, help="which clip of --clip/--frames (default 0)")
    profile.add_argument(
        "--artifacts",
        type=Path,
        default=Path("export"),
        help="folder of the exported artifacts (default export/; exported first if missing)",
    )
    profile.add_argument(
        "--out", type=Path, default=Path("profiles"), help="folder for profile files (default profiles/)"
    )
    _add_meter_options(profile)
    profile.set_defaults(handler=_profile)


def _add_table(commands) -> None:
    table = commands.add_parser("table", help="the paper's hardware comparison table from profile files")
    table.add_argument("profiles", nargs="+", type=Path)
    table.add_argument("--format", choices=("markdown", "csv", "latex"), default="markdown")
    table.add_argument("--no-reference", action="store_true", help="leave out the paper's reference rows")
    table.set_defaults(handler=_table)


def _add_energy(commands) -> None:
    energy = commands.add_parser("energy", help="fill power and energy into a finished profile from a meter log")
    energy.add_argument("profile", type=Path)
    energy.add_argument("--meter", required=True, help="csv:PATH, the external meter's log")
    energy.add_argument("--rail", action="append", default=[])
    energy.add_argument("--out", type=Path, help="write the completed profile here instead of filling it in place")
    _add_meter_options(energy)
    energy.set_defaults(handler=_energy)


def _add_check(commands) -> None:
    check = commands.add_parser(
        "check", help="will these ONNX files parse on a target's runtime? one line per problem, exit 1 if any"
    )
    check.add_argument("--target", required=True, help="a shipped target's name or a target .toml path")
    check.add_argument("files", nargs="+", type=Path, metavar="FILE.onnx")
    check.set_defaults(handler=_check)


def _add_simulate(commands) -> None:
    simulate = commands.add_parser("simulate", help="generate lane-change clips with highway-env (a dataset folder)")
    simulate.add_argument("--clips", type=_positive_int, required=True, help="how many clips")
    simulate.add_argument("--seed", type=_whole(0), default=0, help="the seed of the whole dataset (default 0)")
    simulate.add_argument(
        "--risky-share",
        type=_share,
        default=None,
        help="share of episodes whose ego waits for a too-small gap (default 0.55: about 1 collision clip in 8)",
    )
    simulate.add_argument("--out", type=Path, required=True, help="the new dataset folder")
    simulate.set_defaults(handler=_simulate)


def _add_train(commands) -> None:
    train = commands.add_parser("train", help="cross-validate and train sg2vec or DPM on a dataset folder")
    train.add_argument("--model", choices=MODELS, required=True)
    train.add_argument("--data", type=Path, required=True, help="a dataset folder (simulate, extract or convert)")
    train.add_argument("--mode", choices=SG2VEC_MODES, default="full", help="sg2vec's LSTM history (default full)")
    train.add_argument("--folds", type=_whole(2), default=5, help="stratified folds over clips (default 5)")
    train.add_argument("--seed", type=_whole(0), default=0)
    train.add_argument("--epochs", type=_positive_int, help="most epochs per training (default sg2vec 150, dpm 6)")
    train.add_argument("--patience", type=_positive_int, help="epochs without a better validation AUC before stopping")
    train.add_argument("--windows-per-clip", type=_positive_int, default=3, help="DPM windows drawn per clip per epoch")
    train.add_argument("--threads", type=_positive_int, help="torch threads (default sg2vec 1, dpm 2)")
    train.add_argument("--out", type=Path, required=True, help="folder for MODEL.pt and MODEL-metrics.json")
    train.set_defaults(handler=_train)


def _add_evaluate(commands) -> None:
    evaluate = commands.add_parser(
        "evaluate", help="the paper's metrics of an exported file on a dataset, and its agreement with PyTorch"
    )
    evaluate.add_argument("artifact", type=Path, metavar="ARTIFACT", help="an exported .onnx or .torchscript.pt file")
    evaluate.add_argument("--data", type=Path, required=True, help="a dataset folder (simulate, extract or convert)")
    evaluate.add_argument("--mode", choices=SG2VEC_MODES, default="full", help="sg2vec's LSTM history")
    evaluate.add_argument("--checkpoint", type=Path, help="the weights to compare with, if not the ones recorded")
    evaluate.add_argument("--no-reference", action="store_true", help="skip the comparison with PyTorch")
    evaluate.add_argument("--out", type=Path, help="also write the result as JSON to this file")
    evaluate.set_defaults(handler=_evaluate)


def _add_extract(commands) -> None:
    extract = commands.add_parser("extract", help="a dataset from your own detections (camera boxes or positions)")
    extract.add_argument("detections", type=Path, metavar="DETECTIONS.json", help="see sg2vec_edge/detections.py")
    extract.add_argument("--out", type=Path, required=True, help="the new dataset folder")
    extract.set_defaults(handler=_extract)


def _add_convert(commands) -> None:
    convert = commands.add_parser("convert", help="a dataset from the public sg2vec / DPM pickles")
    convert.add_argument("--scene-graphs", type=Path, help="an sg-collision-prediction scene-graph pickle")
    convert.add_argument("--frames", type=Path, help="a DPM pickle of the same clips")
    convert.add_argument("--out", type=Path, required=True, help="the new dataset folder")
    convert.set_defaults(handler=_convert)


def _share(text: str) -> float:
    value = _finite(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="Export sg2vec and DPM for edge boards, and profile them.")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for add in (
        _add_export,
        _add_profile,
        _add_table,
        _add_energy,
        _add_check,
        _add_simulate,
        _add_extract,
        _add_convert,
        _add_train,
        _add_evaluate,
    ):
        add(commands)
    return parser


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, not {text}")
    return value


def _seconds(text: str) -> float:
    value = _finite(text)
    if not 0.0 < value <= 86_400:
        raise argparse.ArgumentTypeError(f"must be more than 0 and at most 86400 s, got {text}")
    return value


def _cpu_list(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a comma-separated list of CPU numbers") from None


def _add_meter_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("meter options")
    group.add_argument(
        "--csv-format",
        help="the log's layout: generic, ptdaemon, ptdaemon-dmy, monsoon, um25c, "
        "or a format .toml file (default: detected from the first line)",
    )
    group.add_argument("--csv-offset", type=_finite, default=0.0, help="seconds to add to the meter's clock")
    group.add_argument("--csv-start", type=_finite, help="Unix time of the log's start (Monsoon's ms-since-start)")
    group.add_argument("--tegrastats-interval", type=_positive_int, default=100, help="ms (default 100)")
    group.add_argument("--rapl-root", default=MeterOptions.rapl_root, help=argparse.SUPPRESS)
    group.add_argument("--rapl-dram", action="store_true", help="add the RAPL dram zones to the packages")
    group.add_argument("--ina3221-root", default=MeterOptions.ina3221_root, help=argparse.SUPPRESS)


def _meter_options(args, target=None):
    from .meters.rails import TOTAL_RAILS

    totals = target.power.total_rails if target else TOTAL_RAILS
    return MeterOptions(
        rails=tuple(args.rail),
        total_rails=tuple(totals),
        tegrastats_interval_ms=getattr(args, "tegrastats_interval", 100),
        rapl_root=args.rapl_root,
        rapl_dram=args.rapl_dram,
        ina3221_root=args.ina3221_root,
        csv_format=args.csv_format,
        csv_offset_s=args.csv_offset,
        csv_start_s=args.csv_start,
    )


def _err(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _profile(args) -> int:
    from .artifacts import read_facts
    from .files import check_writable
    from .meters import choose
    from .profiling.session import TimingSettings, artifact_path, check_windows, prepare_runtime, profile_model
    from .profiling.store import load_profile, write_profile
    from .report.table import render
    from .targets import load_target

    target = load_target(args.target)
    names = MODELS if args.model == "all" else (args.model,)
    # Every input is checked before the first idle window, so that nothing fails after minutes of measuring.
    providers = provider_names(args.providers) if args.providers else ()
    device = runtime_device(args.runtime, providers)
    meter, reason = choose(args.meter, target.power.meters, _meter_options(args, target), device)
    recorded = _recorded_clips(args)
    check_writable(args.out, "--out")
    missing = [n for n in names if not artifact_path(args.artifacts, n, args.runtime).is_file()]
    if missing:
        print(f"no {', '.join(missing)} artifacts in {args.artifacts}: exporting them first for target {target.name}")
        _export_models(missing, target, args.artifacts, DEFAULT_MAX_NODES)
    timing = TimingSettings(
        duration_s=args.duration,
        idle_s=args.idle,
        warmup_queries=args.warmup,
        min_queries=args.min_queries,
        threads=args.threads,
        cpus=args.cpus,
    )
    check_windows(meter, timing)
    for name in names:  # a damaged or swapped file fails now, not after the models before it were measured
        read_facts(artifact_path(args.artifacts, name, args.runtime), name)
    setup = prepare_runtime(args.runtime, providers, args.trtexec, args.fp16, print)
    print(reason)
    written = []
    for name in names:
        profile = profile_model(
            name,
            setup,
            args.artifacts,
            target,
            meter,
            reason,
            timing,
            lambda message: print(message, flush=True),
            recorded.get(name, ()),
        )
        path = write_profile(profile, args.out)
        written.append(path)
        print(f"{_profile_summary(profile)} -> {path}")
        for warning in profile["warnings"]:
            _err(f"warning: {name}: {warning}")
    print()
    print(render([load_profile(p) for p in written + _reference_profiles()]), end="")
    return 0


def _profile_summary(profile: dict) -> str:
    ait = profile["ait_ms"]
    p90 = f"p90 {ait['p90']:.4f}, " if ait.get("p90") is not None else ""
    line = f"{profile['model']}: AIT {ait['mean']:.4f} ms ({p90}n {ait['n']}), {profile['size_kb']:.0f} KB"
    if profile["power_w"]:
        line += f", {profile['power_w']['net']:.3f} W net, {profile['energy_per_frame_mj']['net']:.3f} mJ/frame net"
    return line


def _recorded_clips(args) -> dict:
    """model -> (Clip, file) for the recorded clips asked for: a public pickle, or a dataset folder."""
    from .datasets import load_dpm_clips, load_scene_graph_clips
    from .profiling.inputs import dataset_clips

    recorded = {}
    for model, path, load in (("sg2vec", args.clip, load_scene_graph_clips), ("dpm", args.frames, load_dpm_clips)):
        if path:
            clips = dataset_clips(path, model) if path.is_dir() else load(path)
            if args.clip_index >= len(clips):
                held = f"{len(clips)} clip{'s' if len(clips) != 1 else ''}"
                raise UserError(f"{path} holds {held}: --clip-index must be below {len(clips)}")
            recorded[model] = (clips[args.clip_index], str(path))
    return recorded


def _reference_profiles() -> list[Path]:
    from .data import bundled

    return sorted(Path(str(p)) for p in bundled("reference_profiles").iterdir() if p.name.endswith(".json"))


def _table(args) -> int:
    from .profiling.store import load_profile
    from .report.table import render

    paths = list(args.profiles) + ([] if args.no_reference else _reference_profiles())
    unique = {}  # the same file named twice counts once; messages keep the name given
    for path in paths:
        unique.setdefault(path.resolve(), path)
    profiles = [load_profile(p) for p in unique.values()]
    print(render(profiles, args.format), end="")
    return 0


def _energy(args) -> int:
    from .energy import Window
    from .files import check_writable
    from .meters import choose
    from .profiling.session import power_figures
    from .profiling.store import load_profile, run_windows, write_updated

    if not args.meter.startswith("csv:"):
        raise UserError("energy reads an external meter's log: give --meter csv:PATH")
    profile = load_profile(args.profile)
    if profile.get("reference"):
        raise UserError(f"{args.profile} is a reference profile from the paper, not a measured run")
    if profile["power_w"] is not None and args.out is None:
        raise UserError(f"{args.profile} already has power figures: give --out to write a second version")
    windows = {name: Window.from_dict(name, w) for name, w in run_windows(args.profile, profile).items()}
    destination = args.out or args.profile
    check_writable(destination.parent, "--out")
    device = runtime_device(profile["runtime"], profile.get("providers", ()))
    meter, _ = choose(args.meter, (), _meter_options(args), device)
    figures = power_figures(meter, meter.read(), windows, profile["ait_ms"]["mean"])
    profile.update(figures)
    profile["meter_choice"] = f"meter csv: filled in afterwards by 'sg2vec-edge energy' from {meter.path}"
    write_updated(profile, destination)
    print(
        f"{profile['model']}: {figures['power_w']['net']:.3f} W net, "
        f"{figures['energy_per_frame_mj']['net']:.3f} mJ/frame net -> {destination}"
    )
    return 0


def _check(args) -> int:
    import onnx
    from google.protobuf.message import DecodeError

    from .compat import check_model, summary
    from .targets import load_target

    target = load_target(args.target)
    models = {}
    for path in args.files:  # every file is read before any is reported on
        try:
            models[path] = onnx.load(str(path), load_external_data=False)
        except OSError as exc:
            raise cannot("read", path, exc) from exc
        except (DecodeError, ValueError, RuntimeError) as exc:
            raise UserError(f"{path} is not an ONNX file ({first_line(exc)}): give a .onnx model") from exc
    failed = False
    for path, model in models.items():
        problems = check_model(model, target)
        for problem in problems:
            print(f"{path}: {problem}")
        if not problems:
            print(f"{path}: {summary(model, target)}")
        failed = failed or bool(problems)
    return 1 if failed else 0


def _export(args) -> int:
    from .targets import load_target

    target = load_target(args.target)
    names = MODELS if args.model == "all" else (args.model,)
    if args.checkpoint and len(names) > 1:
        raise UserError("--checkpoint holds one model's weights: add --model sg2vec or --model dpm")
    if args.checkpoint and args.untrained:
        raise UserError("--untrained and --checkpoint exclude each other: give one of them")
    _export_models(names, target, args.out, args.max_nodes, args.pooling_ratio, args.checkpoint, args.untrained)
    return 0


def _export_models(
    names, target, out: Path, max_nodes: int, pooling_ratio=None, checkpoint: Path | None = None, untrained=False
):
    """Export ``names`` for ``target`` into ``out``, saying what was written
    (``pooling_ratio`` None: the model's default, the paper's). Without a
    checkpoint, the bundled trained weights, or with ``untrained`` seeded ones."""
    from .checkpoints import bundled_weights, default_weights, load_checkpoint
    from .exporters.pipeline import ExportRequest, run_export
    from .models import Sg2vecConfig

    given_ratio = pooling_ratio
    if pooling_ratio is None:
        pooling_ratio = Sg2vecConfig.pooling_ratio
    if checkpoint:
        weights = (load_checkpoint(checkpoint, names[0], pooling_ratio),)
    elif untrained:
        weights = tuple(default_weights(n, Sg2vecConfig(pooling_ratio=pooling_ratio)) for n in names)
    else:
        weights = tuple(bundled_weights(n) for n in names)
        trained = [w.sg2vec_config.pooling_ratio for w in weights if w.sg2vec_config]
        if given_ratio is not None and trained and trained[0] != given_ratio:
            raise UserError(
                f"the bundled sg2vec was trained with pooling ratio {trained[0]}, not {given_ratio}: leave out "
                "--pooling-ratio, or give a --checkpoint trained with it (or --untrained)"
            )
    for w in weights:
        for notice in w.notices:
            print(f"{w.model}: {notice}")
        if w.source["kind"] == "untrained":
            print(
                f"{w.model}: --untrained: exporting UNTRAINED seeded weights "
                f"(seed {w.source['seed']}); its predictions mean nothing"
            )
        elif w.source["kind"] == "bundled":
            cv = w.source["training"]["cross_validation"]
            print(
                f"{w.model}: bundled weights, trained on {w.source['training']['data']['clips']} simulated "
                f"highway-env clips; {cv['folds']}-fold pooled ROC AUC {cv['pooled']['roc_auc']:.3f}, "
                f"MCC {cv['pooled']['mcc']:.3f}"
            )
    manifest = run_export(ExportRequest(weights, target, out, max_nodes), progress=print)
    for artifact in manifest["artifacts"]:
        if artifact["model"] in names:
            print(f"wrote {out / artifact['file']} ({artifact['bytes'] / 1000:.1f} KB)")
    for name in names:
        print(f"{name}: {_parity_summary(manifest['models'][name]['parity'])}")
    print(f"wrote {out / 'manifest.json'} (target {target.name})")


def _simulate(args) -> int:
    import time

    from . import simulation
    from .clips import check_new_folder, write_dataset
    from .vocab import SG_COLLISION
    from .versions import source_commit

    check_new_folder(args.out)
    risky = simulation.DEFAULT_RISKY if args.risky_share is None else args.risky_share
    started = time.monotonic()
    simulated = simulation.simulate(args.clips, args.seed, risky)
    clips = [simulation.to_clip(sim, f"sim-{args.seed}-{number:05d}") for number, sim in enumerate(simulated)]
    provenance = {
        "source": "highway-env lane-change episodes (sg2vec_edge.simulation)",
        "simulator": simulation.versions(),
        "config": simulation.config(),
        "seed": args.seed,
        "risky_share": risky,
        "episode_seeds": [sim.episode_seed for sim in simulated],
        "sg2vec_edge": {"version": __version__, "commit": source_commit()},
        "scene_graphs": "sg2vec_edge.extraction rules, sg-collision-prediction vocabulary, 25 ft radius",
        "frames": "sg2vec_edge.frames.render: top-down ego-centred view drawn with OpenCV",
        "seconds": round(time.monotonic() - started, 1),
    }
    write_dataset(args.out, clips, SG_COLLISION, simulation.FPS, provenance)
    collisions = sum(c.label for c in clips)
    frames = sum(c.length for c in clips)
    print(
        f"wrote {args.out}: {len(clips)} clips, {collisions} collision ({collisions / len(clips):.1%}), "
        f"{frames / len(clips):.1f} frames each on average, in {time.monotonic() - started:.0f} s"
    )
    _padding_advice(clips)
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
    from .padding import covering_nodes, fitting_max_nodes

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


def _extract(args) -> int:
    from .clips import check_new_folder, write_dataset
    from .detections import read_detections
    from .versions import source_commit
    from .vocab import SG_COLLISION

    check_new_folder(args.out)
    clips, fps = read_detections(args.detections)
    provenance = {
        "source": f"sg2vec-edge extract {args.detections}",
        "scene_graphs": "sg2vec_edge.extraction rules, sg-collision-prediction vocabulary, 25 ft radius",
        "sg2vec_edge": {"version": __version__, "commit": source_commit()},
    }
    write_dataset(args.out, clips, SG_COLLISION, fps, provenance)
    _written(args.out, clips)
    return 0


def _convert(args) -> int:
    from .artifacts import file_sha256
    from .clips import check_new_folder, from_public, write_dataset

    if not args.scene_graphs and not args.frames:
        raise UserError("convert needs --scene-graphs PKL, --frames PKL, or both")
    check_new_folder(args.out)
    clips, vocabulary = from_public(args.scene_graphs, args.frames)
    provenance = {
        "source": "converted from the public pickles",
        "pickles": {str(p): file_sha256(p) for p in (args.scene_graphs, args.frames) if p is not None},
    }
    write_dataset(args.out, clips, vocabulary, None, provenance)
    _written(args.out, clips)
    return 0


def _train(args) -> int:
    from .clips import read_dataset
    from .training import Settings, format_metrics, write_run

    checkpoint, metrics_file = args.out / f"{args.model}.pt", args.out / f"{args.model}-metrics.json"
    for path in (checkpoint, metrics_file):
        if path.exists():
            raise UserError(f"{path} already exists: choose another --out, or remove it first")
    dataset = read_dataset(args.data)
    settings = Settings(
        model=args.model,
        mode=args.mode,
        folds=args.folds,
        seed=args.seed,
        epochs=args.epochs,
        patience=args.patience,
        windows_per_clip=args.windows_per_clip,
        threads=args.threads,
    )
    given = ("model", "data", "mode", "folds", "seed", "epochs", "patience", "windows_per_clip", "threads", "out")
    options = {k: getattr(args, k) for k in given if getattr(args, k) is not None}
    command = "sg2vec-edge train " + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in options.items())
    metrics = write_run(dataset, settings, args.out, command, progress=print)
    name = f"sg2vec ({args.mode})" if args.model == "sg2vec" else "dpm"
    print(f"{name}, {args.folds}-fold pooled: {format_metrics(metrics['pooled'])}")
    print(f"wrote {checkpoint} and {metrics_file} in {metrics['seconds']['total']:.0f} s")
    return 0


def _evaluate(args) -> int:
    import json

    from .clips import read_dataset
    from .evaluation import evaluate
    from .training import format_metrics

    if not args.artifact.is_file():
        raise UserError(f"{args.artifact} does not exist: export it first with sg2vec-edge export")
    if args.out is not None and args.out.exists():
        raise UserError(f"--out {args.out} already exists: choose another file")
    result = evaluate(args.artifact, read_dataset(args.data), args.mode, args.checkpoint, not args.no_reference)
    mode = f", {result['mode']}" if result["model"] == "sg2vec" else ""
    print(
        f"{result['model']} ({args.artifact.name}{mode}) on {result['clips']} clips: {format_metrics(result['metrics'])}"
    )
    agreement = result["agreement"]
    if agreement:
        print(
            f"decisions agree with PyTorch on {agreement['decisions_agree']:.2%} of {agreement['frames']} frames "
            f"(largest |diff| in p(collision) {agreement['max_abs_diff_p_collision']:.2e})"
        )
    if args.out is not None:
        from .files import write_atomic

        write_atomic(args.out, json.dumps(result, indent=1) + "\n")
        print(f"wrote {args.out}")
    return 0


def _parity_summary(parity: dict) -> str:
    """The quantity closest to its bound, from a manifest's parity entry."""
    from .exporters.parity import PYTORCH32

    closest = max(
        (
            (q, runtime, diff)
            for q, entry in parity["quantities"].items()
            for runtime, diff in entry["max_abs_diff"].items()
            if runtime != PYTORCH32
        ),
        key=lambda item: item[2] / parity["quantities"][item[0]]["bound"],
    )
    name, runtime, diff = closest
    entry = parity["quantities"][name]
    return (
        f"parity with PyTorch float64 on {parity['cases']} inputs: closest to its bound is {name} in {runtime}, "
        f"|diff| {diff:.2e} (bound {entry['bound']:.2e}; PyTorch float32 {entry['max_abs_diff'][PYTORCH32]:.2e})"
    )


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except UserError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        if exc.name in TRAIN_MODULES:
            print(
                f"{PROG}: error: {args.command} needs {exc.name}, which this install lacks: "
                "pip install 'sg2vec-edge[train]'",
                file=sys.stderr,
            )
            return 2
        if exc.name not in WORKSTATION_MODULES:
            raise
        print(
            f"{PROG}: error: {args.command} needs {exc.name}, which this install lacks (a board install has only "
            f"ONNX Runtime): export on the workstation, or profile with --runtime onnxruntime",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; nothing half-written was left behind", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
