"""One profile: an idle window, a warm-up, a timed SingleStream run window, the
meter's samples over both, and the profile (written whole or not at all by
``store``). The warm-up and the run happen in this process (the Python runtimes) or
in a child process that reports them (the C++ harness, trtexec): ``runners`` prepares
each; the idle window is always here."""

from __future__ import annotations

import contextlib
import dataclasses
import os
import platform
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..errors import UserError
from ..meters.base import Meter, NullMeter
from ..meters.energy import MIN_SAMPLES, Samples, check_samples, summarize, window_energy
from ..models import registry
from ..runtimes.artifacts import artifact_names, read_facts
from ..targets import Target
from ..util.files import file_sha256
from .host import host_metadata
from .inputs import Inputs, RecordedClip, model_inputs
from .runners import RUNTIMES, Runner
from .store import PROFILE_SCHEMA, Profile
from .timing import TimedRun, TimingSettings, timed_window


def artifact_path(artifacts: Path, model: str, runtime: str) -> Path:
    return artifacts / artifact_names(model)[RUNTIMES[runtime].artifact]


def host_mismatch(target: Target, machine: str | None = None) -> str | None:
    """Why the numbers of a host of architecture ``machine`` (default: this one) do not describe ``target``."""
    machine = machine or platform.machine()
    if target.arch not in ("any", machine):
        return (
            f"profiling target {target.name} ({target.arch}) on a {machine} host: these numbers describe "
            f"that machine, not a {target.name}"
        )
    return None


def power_figures(meter: Meter, samples, windows: dict, ait_mean_ms: float) -> dict:
    """power_w, energy_per_frame_mj, meter and meter_samples of a profile from a meter's
    samples: the raw samples of the channels counted, over the windows, are kept (as
    MLPerf Power keeps its log), so that a plot or a re-analysis needs no second run."""
    channels = meter.channels(samples)
    info = meter.describe(samples)
    separate = info.get("reported_separately", [])
    check_samples(samples, channels + separate, meter.name)  # all of them, before the cut (it needs them in order)
    # The figures come from the samples the profile keeps: computed again from the file, they are the same.
    samples = samples.kept([windows["idle"], windows["run"]], channels + separate)
    idle = window_energy(samples, windows["idle"], channels, meter.name)
    run = window_energy(samples, windows["run"], channels, meter.name)
    power, energy = summarize(idle, run, ait_mean_ms)
    info["clock"] = samples.clock
    info["samples"] = {"idle": idle.samples, "run": run.samples}
    info["window_energy_j"] = {"idle": idle.energy_j, "run": run.energy_j}
    if separate:
        info["separate_power_w"] = {
            channel: {w: window_energy(samples, windows[w], [channel], meter.name).power_w for w in ("idle", "run")}
            for channel in separate
        }
    return {"power_w": power, "energy_per_frame_mj": energy, "meter": info, "meter_samples": samples.as_dict()}


def check_windows(meter: Meter, timing: TimingSettings) -> None:
    """Refuse, before measuring, windows too short for the meter to sample them."""
    period = meter.sample_period_s()
    if not period:
        return
    needed = (MIN_SAMPLES + 1) * period
    for option, seconds in (("--idle", timing.idle_s), ("--duration", timing.duration_s)):
        if seconds < needed:
            raise UserError(
                f"{option} {seconds:g} s is too short for meter {meter.name}, which samples every {period:g} s: "
                f"give at least {needed:g} s ({MIN_SAMPLES} samples a window)"
            )


@contextlib.contextmanager
def pinned(cpus: tuple[int, ...] | None):
    """This process on ``cpus`` while inside, and as it was afterwards. Threads
    started inside (ONNX Runtime's pools, made with a session) keep the pinning."""
    if not cpus:
        yield
        return
    before = os.sched_getaffinity(0)
    try:
        os.sched_setaffinity(0, set(cpus))
    except (OSError, ValueError) as exc:
        raise UserError(f"cannot pin to CPUs {list(cpus)}: {exc}") from exc
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)


@dataclass(frozen=True)
class Measured:
    windows: dict  # name -> Window
    timed: TimedRun
    samples: Samples  # the meter's


def _measure(model: str, runtime: str, timed: Callable[[], TimedRun], meter: Meter, timing: TimingSettings, progress):
    """The idle window, then the runtime's warm-up and timed run, with ``meter`` sampling throughout."""
    meter.start()
    try:
        # Always measured, so that an external meter's log can still be applied later.
        progress(f"{model}: idle window, {timing.idle_s:g} s")
        idle, _ = timed_window("idle", lambda: time.sleep(timing.idle_s))
        progress(
            f"{model}: {runtime}, {timing.warmup_queries} warm-up queries, then at least "
            f"{timing.min_queries} queries and {timing.duration_s:g} s"
        )
        run = timed()
    finally:
        samples = meter.stop()
    return Measured({"idle": idle, "run": run.window}, run, samples)


def _warnings(measured: Measured, target: Target, facts: dict, machine: str) -> list[str]:
    warnings = measured.timed.measurement.warnings()
    mismatch = host_mismatch(target, machine)
    if mismatch:
        warnings.append(mismatch)
    if facts["target"]["name"] != target.name:
        warnings.append(f"the artifact was exported for target {facts['target']['name']}, not {target.name}")
    if target.power.note:
        warnings.append(target.power.note)
    return warnings


def _record(model: str, runtime: str, path: Path, facts: dict, target: Target, measured: Measured, host: dict) -> dict:
    """The profile's timing part (power is added when a meter sampled), on ``host``."""
    stats = measured.timed.measurement.stats_ms()
    warm = measured.timed.warmup_ns
    return {
        "schema": PROFILE_SCHEMA,
        "model": model,
        "runtime": runtime,
        "target": target.name,
        "target_settings": target.as_dict(),
        "host": host,
        "artifact": {
            "path": str(path),
            "sha256": file_sha256(path),
            "bytes": path.stat().st_size,
            "exported_for": facts["target"]["name"],
            "weights": facts["weights"],
        },
        "batch_size": 1,
        "ait_ms": {k: stats[k] for k in ("mean", "p50", "p90", "p99", "std", "n")},
        "latency_ms": {"min": stats["min"], "max": stats["max"]},
        "latencies_ns": list(measured.timed.measurement.latencies_ns),
        "warmup": {
            "queries": len(warm),
            "duration_s": sum(warm) / 1e9,
            "latencies_ns": list(warm),
            "excluded": "kept out of every statistic, as MLPerf has no warm-up",
        },
        "size_kb": path.stat().st_size / 1000,
        "params": facts["params"],
        "power_w": None,
        "energy_per_frame_mj": None,
        "meter": None,
        "meter_samples": None,
        "windows": {name: window.as_dict() for name, window in measured.windows.items()},
        "target_matches_host": host_mismatch(target, host["machine"]) is None,
        "warnings": _warnings(measured, target, facts, host["machine"]),
    }


@dataclass(frozen=True)
class Prepared:
    """A model ready to be measured: its artifact, facts and inputs, and the runtime's
    timed run here (an engine built, a harness's inputs written in ``folder``; None
    when a board runs it, ``remote``)."""

    model: str
    runtime: str
    path: Path
    facts: dict
    inputs: Inputs
    timed: Callable[[], TimedRun] | None


def prepare_model(
    model: str,
    runner: Runner,
    artifacts: Path,
    timing: TimingSettings,
    folder: Path,
    progress: Callable[[str], None],
    recorded: RecordedClip | None = None,
) -> Prepared:
    """Everything a model's profile needs before its windows, on ``recorded`` if
    given, else on a synthetic clip: run for every model first, so that a bad input of
    the last one fails before the first is measured."""
    read = model_to_time(model, runner.name, artifacts, recorded)
    return dataclasses.replace(read, timed=runner.prepare(read.path, read.facts, read.inputs, timing, folder, progress))


def model_to_time(model: str, runtime: str, artifacts: Path, recorded: RecordedClip | None = None) -> Prepared:
    """``model``'s artifact for ``runtime``, its facts and its inputs (``recorded``, or a
    synthetic clip), as a local and a board run both time it; no timed run yet."""
    path = artifact_path(artifacts, model, runtime)
    facts = read_facts(path, model)
    return Prepared(model, runtime, path, facts, model_inputs(registry.get(model), facts, recorded), None)


def profile_model(
    prepared: Prepared,
    target: Target,
    meter: Meter,
    meter_reason: str,
    timing: TimingSettings,
    progress: Callable[[str], None],
) -> Profile:
    """Measure a prepared model on this machine: its profile."""
    measured = _measure(prepared.model, prepared.runtime, prepared.timed, meter, timing, progress)
    return profile_of(prepared, measured, target, meter, meter_reason, timing, host_metadata())


def profile_of(
    prepared: Prepared,
    measured: Measured,
    target: Target,
    meter: Meter,
    meter_reason: str,
    timing,
    host: dict,
    board: dict | None = None,
) -> Profile:
    """The profile of a model measured on ``host``: this machine, or a board over SSH
    (``board``: the profile's ``remote`` block and ``target_label``)."""
    model, path, facts, inputs = prepared.model, prepared.path, prepared.facts, prepared.inputs
    profile = _record(model, prepared.runtime, path, facts, target, measured, host)
    profile.update(meter_choice=meter_reason, timing=timing.as_dict(), inputs=inputs.description)
    profile.update(measured.timed.facts)
    if measured.timed.no_power:
        profile["warnings"].append(measured.timed.no_power)
    elif not isinstance(meter, NullMeter):
        profile.update(power_figures(meter, measured.samples, measured.windows, profile["ait_ms"]["mean"]))
    return Profile({**profile, **(board or {})})
