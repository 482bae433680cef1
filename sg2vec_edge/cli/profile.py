"""``profile`` (measure AIT, size, power and energy per frame of the artifacts),
``table`` (the paper's hardware comparison table from profile files), ``plot`` (its
figures) and ``energy`` (fill power into a finished profile from a meter log)."""

from __future__ import annotations

import argparse
import contextlib
import sys
import tempfile
from pathlib import Path

from ..data import bundled
from ..errors import UserError
from ..meters import choose
from ..models import registry
from ..profiling.inputs import recorded_clip
from ..profiling.remote.connect import CACHE_FOLDER
from ..profiling.remote.fleet import profile_boards
from ..profiling.remote.measure import Work
from ..profiling.runners import RUNTIMES, check_options, prepare_runner, runtime_device
from ..profiling.session import artifact_path, check_windows, pinned, power_figures, prepare_model, profile_model
from ..profiling.store import Profile, check_new, load_profile, write_profiles, write_updated
from ..profiling.timing import TimingSettings
from ..profiling.validation import run_windows
from ..report import figure_files, figures
from ..report.table import FORMATS, render
from ..runtimes.onnx_runtime import provider_names
from ..scenegraph.padding import DEFAULT_MAX_NODES
from ..targets import load_target
from ..util.files import check_writable, path_kind
from .arguments import (
    add_meter_options,
    add_models,
    chosen_models,
    cpu_list,
    given_path,
    meter_options,
    number,
    remote_route,
    threads,
)
from .export import export_models

DEFAULT_ARTIFACTS = "export"


def register(commands) -> None:
    timing = TimingSettings()
    seconds = number(float, 0, 86_400, low_open=True, unit="s")
    profile = commands.add_parser("profile", help="measure AIT, size, power and energy per frame of the artifacts")
    profile.add_argument("--target", required=True, help="a shipped target's name or a target .toml path")
    add_models(profile)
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
    profile.add_argument(
        "--trtexec", type=given_path, help="the trtexec program (default: on PATH or /usr/src/tensorrt/bin)"
    )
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
        "--duration",
        type=seconds,
        default=timing.duration_s,
        help=f"the measured run window per model, s (default {timing.duration_s:g})",
    )
    profile.add_argument(
        "--idle", type=seconds, default=timing.idle_s, help=f"the idle window before it, s (default {timing.idle_s:g})"
    )
    profile.add_argument(
        "--warmup",
        type=number(int, 0),
        default=timing.warmup_queries,
        help=f"warm-up queries, excluded (default {timing.warmup_queries})",
    )
    profile.add_argument(
        "--min-queries",
        type=number(int, 1),
        default=timing.min_queries,
        help=f"timed queries at least (default {timing.min_queries}, MLPerf's SingleStream minimum)",
    )
    profile.add_argument(
        "--threads", type=threads, default=timing.threads, help=f"intra-op threads (default {timing.threads})"
    )
    profile.add_argument("--cpus", type=cpu_list, help="pin to these CPUs, e.g. 0 or 2,3")
    profile.add_argument(
        "--clip",
        type=given_path,
        help="a scene-graph dataset pickle (sg-collision-prediction format) or a dataset folder "
        "(simulate, extract, convert) whose clip sg2vec is timed on (default: a synthetic clip)",
    )
    profile.add_argument(
        "--frames",
        type=given_path,
        help="a DPM dataset pickle or a dataset folder whose clip's windows DPM is timed on (default: synthetic frames)",
    )
    profile.add_argument(
        "--clip-index", type=number(int, 0), default=0, help="which clip of --clip/--frames (default 0)"
    )
    profile.add_argument(
        "--artifacts",
        type=given_path,
        help=f"folder of the exported artifacts (default {DEFAULT_ARTIFACTS}/, where missing ones are exported first)",
    )
    profile.add_argument(
        "--export-missing",
        action="store_true",
        help="export the default weights into --artifacts where its artifacts are missing",
    )
    profile.add_argument(
        "--out", type=given_path, default=Path("profiles"), help="folder for profile files (default profiles/)"
    )
    profile.add_argument(
        "--plot", action="store_true", help="draw the profiles' figures (png) beside them in --out (needs [plot])"
    )
    add_meter_options(profile)
    board = profile.add_argument_group("profiling a board from this machine, over SSH (docs/boards.md)")
    board.add_argument(
        "--remote",
        action="append",
        metavar="DEST",
        help="measure on this board, an ssh destination (user@host, or a Host of your ssh config); repeatable: "
        "several boards at once, a profile of each",
    )
    board.add_argument("--ssh-config", type=given_path, help="the ssh config file to use (ssh -F)")
    board.add_argument(
        "--remote-dir", help=f"the board's folder for what it is sent (default ~/.cache/{CACHE_FOLDER} there)"
    )
    board.add_argument(
        "--remote-env",
        action="append",
        metavar="NAME=VALUE",
        help="environment of every command on the board, e.g. PATH, LD_LIBRARY_PATH, ONNXRUNTIME_ROOT (repeatable)",
    )
    board.add_argument("--remote-python", help="the board's Python (default python3)")
    profile.set_defaults(run=run)

    table = commands.add_parser("table", help="the paper's hardware comparison table from profile files")
    table.add_argument("profiles", nargs="+", type=given_path)
    table.add_argument("--format", choices=FORMATS, default="markdown")
    table.add_argument("--no-reference", action="store_true", help="leave out the paper's reference rows")
    table.set_defaults(run=run)

    plot = commands.add_parser("plot", help="figures of profile files: latency, its distribution, power, comparison")
    plot.add_argument("profiles", nargs="+", type=given_path, metavar="PROFILE.json")
    plot.add_argument(
        "--out", type=given_path, default=Path("figures"), help="folder for the figures (default figures/)"
    )
    plot.add_argument("--format", choices=figures.FORMATS, default="png", help="the figures' format (default png)")
    plot.add_argument(
        "--figure",
        action="append",
        choices=figures.FIGURES,
        help="draw only this figure (repeatable); default: every figure the profiles allow",
    )
    plot.add_argument("--no-reference", action="store_true", help="leave the paper's rows out of the comparison figure")
    plot.set_defaults(run=run)

    energy = commands.add_parser("energy", help="fill power and energy into a finished profile from a meter log")
    energy.add_argument("profile", type=given_path)
    energy.add_argument("--meter", required=True, help="csv:PATH, the external meter's log")
    energy.add_argument("--rail", action="append", default=[])
    energy.add_argument(
        "--out", type=given_path, help="write the completed profile here instead of filling it in place"
    )
    add_meter_options(energy)
    energy.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    return {"profile": _profile, "energy": _energy, "table": _table, "plot": _plot}[args.command](args)


def _profile(args) -> int:
    target = load_target(args.target)
    names = chosen_models(args.model)
    route = remote_route(args)
    # Every input is checked before the first idle window, so that nothing fails after minutes of measuring.
    providers = provider_names(args.providers, here=route is None) if args.providers else ()
    device = runtime_device(args.runtime, providers)
    options = meter_options(args, target.power.total_rails)
    recorded = _recorded_clips(args)
    check_writable(args.out, "--out")
    if args.plot:
        figures.require_matplotlib()
    timing = TimingSettings(
        duration_s=args.duration,
        idle_s=args.idle,
        warmup_queries=args.warmup,
        min_queries=args.min_queries,
        threads=args.threads,
        cpus=args.cpus,
    )
    if route is not None:
        check_options(args.runtime, providers, args.fp16)
    else:
        meter, reason = choose(args.meter, target.power.meters, options, device)
        check_windows(meter, timing)
        # The runtime too, before the missing artifacts are exported: a refusal leaves nothing behind.
        runner = prepare_runner(args.runtime, providers, args.trtexec, args.fp16, print)
    artifacts = args.artifacts or Path(DEFAULT_ARTIFACTS)
    missing = [n for n in names if path_kind(artifact_path(artifacts, n, args.runtime)) != "file"]
    if missing and args.artifacts is not None and not args.export_missing:
        files = ", ".join(artifact_path(artifacts, n, args.runtime).name for n in missing)
        raise UserError(
            f"--artifacts {artifacts} has no {files}: check the folder's name, export there with "
            f"'sg2vec-edge export --out {artifacts}', or give --export-missing to export the default weights there now"
        )
    if missing:
        print(f"no {', '.join(missing)} artifacts in {artifacts}: exporting them first for target {target.name}")
        export_models(tuple(missing), target, artifacts, DEFAULT_MAX_NODES)
    progress = lambda message: print(message, flush=True)  # noqa: E731
    if route is not None:
        work = Work(target, names, args.runtime, providers, device, args.meter, options, artifacts, timing,
                           recorded, args.trtexec, args.fp16)  # fmt: skip
        _write_and_show(profile_boards(route, work, progress), args)
        return 0
    with contextlib.ExitStack() as stack, pinned(timing.cpus):
        # Every model's artifact, inputs and runtime (an engine built) first: a bad one
        # fails before the first is measured.
        prepared = [
            prepare_model(
                name,
                runner,
                artifacts,
                timing,
                Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="sg2vec-edge-inputs-"))),
                progress,
                recorded.get(name),
            )
            for name in names
        ]
        print(reason)
        profiles = [profile_model(p, target, meter, reason, timing, progress) for p in prepared]
    _write_and_show(profiles, args)
    return 0


def _write_and_show(profiles: list[Profile], args) -> None:
    """The profiles written (all or none), summed up, in the table, and drawn if asked."""
    written = write_profiles(profiles, args.out)  # all or none
    for profile, path in zip(profiles, written):
        print(f"{_profile_summary(profile)} -> {path}")
        for warning in profile.warnings:
            print(f"warning: {profile.model}: {warning}", file=sys.stderr, flush=True)
    print()
    print(render([load_profile(p) for p in written + _reference_profiles()]), end="")
    if args.plot:
        _draw(written, args.out, "png", figures.FIGURES, False, False)


def _recorded_clips(args) -> dict:
    """model -> the recorded clip asked for it (``--clip`` for a stream of scene graphs,
    ``--frames`` for windows of frames): a public pickle, or a dataset folder. Each is
    read whether or not its model is profiled, so that a bad file is never ignored."""
    given = {"--clip": args.clip, "--frames": args.frames}
    recorded = {}
    for entry in registry.MODELS:
        path = given[entry.queries.option]
        if path:
            recorded[entry.name] = recorded_clip(path, entry, args.clip_index)
    return recorded


def _profile_summary(profile: Profile) -> str:
    ait = profile.ait
    p90 = f"p90 {ait.p90:.4f}, " if ait.p90 is not None else ""
    line = f"{profile.model}: AIT {ait.mean:.4f} ms ({p90}n {ait.n}), {profile.size_kb:.0f} KB"
    if profile.power_w:
        line += f", {profile.power_w['net']:.3f} W net, {profile.energy_per_frame_mj['net']:.3f} mJ/frame net"
    return line


def _reference_profiles() -> list[Path]:
    return sorted(Path(str(p)) for p in bundled("reference_profiles").iterdir() if p.name.endswith(".json"))


def _unique(paths: list[Path]) -> list[Path]:
    """The same file named twice counts once; messages keep the name given."""
    unique = {}
    for path in paths:
        unique.setdefault(path.resolve(), path)
    return list(unique.values())


def _table(args) -> int:
    paths = list(args.profiles) + ([] if args.no_reference else _reference_profiles())
    profiles = [load_profile(p) for p in _unique(paths)]
    print(render(profiles, args.format), end="")
    return 0


def _plot(args) -> int:
    _draw(
        args.profiles,
        args.out,
        args.format,
        tuple(args.figure or figures.FIGURES),
        bool(args.figure),
        args.no_reference,
    )
    return 0


def _draw(paths: list[Path], out: Path, fmt: str, wanted: tuple, asked: bool, no_reference: bool) -> None:
    """The figures of the profiles at ``paths`` into ``out``: each profile is read
    and every figure planned before one is drawn, and all are written or none."""
    given = _unique(list(paths))
    stems = {}
    for path in given:
        if path.stem in stems:
            raise UserError(
                f"{stems[path.stem]} and {path} are both named {path.stem}: their figures would have one name; rename one"
            )
        stems[path.stem] = path
    named = [(path.stem, load_profile(path)) for path in given]
    resolved = {path.resolve() for path in given}
    references = [] if no_reference else [load_profile(p) for p in _reference_profiles() if p.resolve() not in resolved]
    planned, notes = figures.plan(named, references, wanted, asked)
    if not planned:
        raise UserError(f"{notes[0]}: nothing to draw")
    check_writable(out, "--out")
    figures.require_matplotlib()
    for note in notes:
        print(f"note: {note}")
    for path in figure_files.write_figures(figure_files.rendered(planned, fmt), out):
        print(f"figure -> {path}")


def _energy(args) -> int:
    if not args.meter.startswith("csv:"):
        raise UserError("energy reads an external meter's log: give --meter csv:PATH")
    profile = load_profile(args.profile)
    if profile.quoted:
        raise UserError(f"{args.profile} is a reference profile from the paper, not a measured run")
    if args.out is not None:
        check_new(args.out)
    if profile.power_w is not None and args.out is None:
        raise UserError(f"{args.profile} already has power figures: give --out to write a second version")
    run_windows(args.profile, profile)  # both there, in order
    windows = profile.windows
    destination = args.out or args.profile
    check_writable(destination.parent, "--out")
    device = runtime_device(profile.runtime, profile.providers)
    meter, _ = choose(args.meter, (), meter_options(args), device)
    figures = power_figures(meter, meter.read(), windows, profile.ait.mean)
    choice = f"meter csv: filled in afterwards by 'sg2vec-edge energy' from {meter.path}"
    write_updated(profile.replace(**figures, meter_choice=choice), destination, new=args.out is not None)
    print(
        f"{profile.model}: {figures['power_w']['net']:.3f} W net, "
        f"{figures['energy_per_frame_mj']['net']:.3f} mJ/frame net -> {destination}"
    )
    return 0
