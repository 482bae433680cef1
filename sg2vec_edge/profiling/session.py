"""One profile: an idle window, a warm-up, a timed SingleStream run window, the
meter's samples over both, and the profile file (written whole or not at all). The
warm-up and the run happen in this process (the Python runtimes) or in a child
process that reports them (the C++ harness, trtexec); the idle window is always here."""

from __future__ import annotations

import os
import platform
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from .. import cpp_harness
from ..artifacts import artifact_names, file_sha256, read_facts
from ..energy import MIN_SAMPLES, Window, summarize, window_energy
from ..errors import UserError
from ..meters.base import Meter, NullMeter
from ..runtimes import RUNTIMES, OnnxRuntime, TorchModuleRuntime, load_torchscript
from ..targets import Target
from . import PROFILE_SCHEMA
from .host import host_metadata
from .inputs import dpm_inputs, sg2vec_inputs
from .timing import single_stream, warm_up


@dataclass(frozen=True)
class TimingSettings:
    duration_s: float = 10.0
    idle_s: float = 5.0
    warmup_queries: int = 100
    min_queries: int = 1024  # MLPerf Inference v0.5 SingleStream
    threads: int = 1  # intra-op threads: one query at batch 1 on one core, as on a small board
    cpus: tuple[int, ...] | None = None  # CPU affinity, if set

    def as_dict(self) -> dict:
        return {
            "duration_s": self.duration_s,
            "idle_s": self.idle_s,
            "warmup_queries": self.warmup_queries,
            "min_queries": self.min_queries,
            "intra_op_threads": self.threads,
            "cpu_affinity": list(self.cpus) if self.cpus else None,
        }


def artifact_path(artifacts: Path, model: str, runtime: str) -> Path:
    return artifacts / artifact_names(model)[RUNTIMES[runtime].artifact]


@dataclass(frozen=True)
class RuntimeSetup:
    """A runtime ready to time: what ``profile`` found and checked for it before measuring."""

    name: str
    providers: tuple[str, ...] = ()  # ONNX Runtime's execution providers, in order
    binary: Path | None = None  # the C++ harness
    trtexec: object | None = None  # a trtexec.Trtexec


def prepare_runtime(name: str, providers: tuple[str, ...], trtexec_path, fp16: bool, progress) -> RuntimeSetup:
    """Build or find what ``name`` needs, so that nothing is missing after a model was measured."""
    if providers and name != "onnxruntime":
        raise UserError("--providers chooses ONNX Runtime's execution providers: it needs --runtime onnxruntime")
    if fp16 and name != "trtexec":
        raise UserError("--fp16 builds a TensorRT engine in half precision: it needs --runtime trtexec")
    if name in cpp_harness.BINARIES:
        return RuntimeSetup(name, binary=cpp_harness.build(name, progress))
    if name == "trtexec":
        from .. import trtexec

        return RuntimeSetup(name, trtexec=trtexec.find(trtexec_path, fp16))
    return RuntimeSetup(name, providers=providers)


def open_runtime(path: Path, setup: RuntimeSetup, facts: dict, threads: int):
    """The artifact at ``path`` in a Python runtime, as the timed run uses it."""
    names = ([i["name"] for i in facts["artifact"]["inputs"]], [o["name"] for o in facts["artifact"]["outputs"]])
    if setup.name == "onnxruntime":
        providers = setup.providers or ("CPUExecutionProvider",)
        return OnnxRuntime(path, optimize=True, intra_op_threads=threads, providers=providers)
    import torch  # only the torch runtimes need it: a board timing ONNX files has none

    torch.set_num_threads(threads)
    module = load_torchscript(path)
    if setup.name == "eager":
        from ..checkpoints import build_model

        # The TorchScript file holds the exported weights; eager runs them in the Python model.
        module = build_model(facts["model"], facts.get("config"), dict(module.state_dict()))
    return TorchModuleRuntime(module, *names)


def make_query(runtime, facts: dict, feeds: list) -> Callable[[int], object]:
    """Query i of the timed loop: feed i (cycled); for sg2vec one frame with (h, c)
    carried, from zeros at the clip's first frame."""
    if facts["model"] != "sg2vec":
        return runtime.queries(feeds)
    import numpy as np

    zeros = np.zeros((1, 1, facts["config"]["lstm_dim"]), np.float32)
    return runtime.queries([{**feed, "h0": zeros, "c0": zeros} for feed in feeds], {"h0": "h1", "c0": "c1"})


@dataclass(frozen=True)
class Timed:
    """What a runtime's timed run gives: the warm-up, the run and its window, and
    what the profile records of how it ran (``runtime_facts``)."""

    warmup_ns: tuple
    measurement: object  # timing.Measurement or timing.RunAverages
    window: Window
    runtime_facts: dict
    no_power: str = ""  # why the run window's power is not the model's, if it is not


def _python_run(path: Path, setup: RuntimeSetup, facts: dict, inputs, timing: TimingSettings, progress):
    """A timed run of a Python runtime: warm-up and SingleStream in this process."""
    session = open_runtime(path, setup, facts, timing.threads)
    query = make_query(session, facts, inputs.feeds)
    ran = {"providers": list(session.providers)} if setup.name == "onnxruntime" else {}

    def timed() -> Timed:
        warm = warm_up(query, timing.warmup_queries)
        window, measurement = _window(
            "run",
            lambda: single_stream(
                query,
                timing.min_queries,
                timing.duration_s,
                first_index=len(warm),
                progress=lambda n, s: progress(
                    f"{facts['model']}: {s:.0f} s, {n} queries (runs to {timing.duration_s:g} s and "
                    f"{timing.min_queries} queries)"
                ),
            ),
        )
        return Timed(warm, measurement, window, ran)

    return timed


def _harness_run(path: Path, setup: RuntimeSetup, facts: dict, inputs, timing: TimingSettings, folder: Path):
    """A timed run of the C++ harness, as a child process on the same inputs."""
    inputs_file = cpp_harness.write_inputs(facts["model"], inputs.source, folder)

    def timed() -> Timed:
        run = cpp_harness.run(setup.binary, path, inputs_file, len(inputs.feeds), timing)
        return Timed(run.warmup_ns, run.measurement, run.window, {"harness": run.facts})

    return timed


def _window(name: str, action: Callable[[], object]) -> tuple[Window, object]:
    start, start_mono = time.time(), time.monotonic()
    result = action()
    return Window(name, start, time.time(), start_mono, time.monotonic()), result


def host_mismatch(target: Target) -> str | None:
    machine = platform.machine()
    if target.arch not in ("any", machine):
        return (
            f"profiling target {target.name} ({target.arch}) on a {machine} host: these numbers describe "
            f"this machine, not a {target.name}"
        )
    return None


def power_figures(meter: Meter, samples, windows: dict, ait_mean_ms: float) -> dict:
    """power_w, energy_per_frame_mj and meter of a profile from a meter's samples."""
    channels = meter.channels(samples)
    idle = window_energy(samples, windows["idle"], channels, meter.name)
    run = window_energy(samples, windows["run"], channels, meter.name)
    power, energy = summarize(idle, run, ait_mean_ms)
    info = meter.describe(samples)
    info["clock"] = samples.clock
    info["samples"] = {"idle": idle.samples, "run": run.samples}
    info["window_energy_j"] = {"idle": idle.energy_j, "run": run.energy_j}
    separate = {}
    for channel in info.get("reported_separately", []):
        separate[channel] = {
            w: window_energy(samples, windows[w], [channel], meter.name).power_w for w in ("idle", "run")
        }
    if separate:
        info["separate_power_w"] = separate
    return {"power_w": power, "energy_per_frame_mj": energy, "meter": info}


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


def _pin(cpus: tuple[int, ...] | None) -> None:
    if cpus:
        try:
            os.sched_setaffinity(0, set(cpus))
        except (OSError, ValueError) as exc:
            raise UserError(f"cannot pin to CPUs {list(cpus)}: {exc}") from exc


@dataclass(frozen=True)
class Measured:
    windows: dict  # name -> Window
    timed: Timed
    samples: object  # the meter's Samples


def _measure(model: str, runtime: str, timed: Callable[[], Timed], meter: Meter, timing: TimingSettings, progress):
    """The idle window, then the runtime's warm-up and timed run, with ``meter`` sampling throughout."""
    meter.start()
    try:
        # Always measured, so that an external meter's log can still be applied later.
        progress(f"{model}: idle window, {timing.idle_s:g} s")
        idle, _ = _window("idle", lambda: time.sleep(timing.idle_s))
        progress(
            f"{model}: {runtime}, {timing.warmup_queries} warm-up queries, then at least "
            f"{timing.min_queries} queries and {timing.duration_s:g} s"
        )
        run = timed()
    finally:
        samples = meter.stop()
    return Measured({"idle": idle, "run": run.window}, run, samples)


def _warnings(measured: Measured, target: Target, facts: dict) -> list[str]:
    warnings = measured.timed.measurement.warnings()
    mismatch = host_mismatch(target)
    if mismatch:
        warnings.append(mismatch)
    if facts["target"]["name"] != target.name:
        warnings.append(f"the artifact was exported for target {facts['target']['name']}, not {target.name}")
    if target.power.note:
        warnings.append(target.power.note)
    return warnings


def _record(model: str, runtime: str, path: Path, facts: dict, target: Target, measured: Measured) -> dict:
    """The profile's timing part (power is added when a meter sampled)."""
    stats = measured.timed.measurement.stats_ms()
    warm = measured.timed.warmup_ns
    return {
        "schema": PROFILE_SCHEMA,
        "model": model,
        "runtime": runtime,
        "target": target.name,
        "target_settings": target.as_dict(),
        "host": host_metadata(),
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
        "windows": {name: window.as_dict() for name, window in measured.windows.items()},
        "target_matches_host": host_mismatch(target) is None,
        "warnings": _warnings(measured, target, facts),
    }


def profile_model(
    model: str,
    setup: RuntimeSetup,
    artifacts: Path,
    target: Target,
    meter: Meter,
    meter_reason: str,
    timing: TimingSettings,
    progress: Callable[[str], None],
    recorded: tuple = (),
) -> dict:
    """Profile one model; ``recorded`` is (Clip, its file) to time on, else a synthetic clip."""
    path = artifact_path(artifacts, model, setup.name)
    facts = read_facts(path, model)
    _pin(timing.cpus)
    inputs = sg2vec_inputs(facts, *recorded) if model == "sg2vec" else dpm_inputs(*recorded)
    with tempfile.TemporaryDirectory(prefix="sg2vec-edge-inputs-") as folder:
        if setup.binary:
            timed = _harness_run(path, setup, facts, inputs, timing, Path(folder))
        elif setup.trtexec:
            timed = setup.trtexec.prepare(path, timing, Path(folder), progress)
        else:
            timed = _python_run(path, setup, facts, inputs, timing, progress)
        measured = _measure(model, setup.name, timed, meter, timing, progress)
    profile = _record(model, setup.name, path, facts, target, measured)
    profile.update(meter_choice=meter_reason, timing=timing.as_dict(), inputs=inputs.description)
    profile.update(measured.timed.runtime_facts)
    if measured.timed.no_power:
        profile["warnings"].append(measured.timed.no_power)
    elif not isinstance(meter, NullMeter):
        profile.update(power_figures(meter, measured.samples, measured.windows, profile["ait_ms"]["mean"]))
    return profile
