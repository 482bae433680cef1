"""One profile: an idle window, a warm-up, a timed SingleStream run window, the
meter's samples over both, and the profile file (written whole or not at all)."""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..artifacts import artifact_names, file_sha256, read_facts
from ..energy import Window, summarize, window_energy
from ..errors import UserError
from ..meters.base import Meter, NullMeter
from ..runtimes import OnnxRuntime, TorchModuleRuntime, load_torchscript
from ..targets import Target
from . import PROFILE_SCHEMA
from .host import host_metadata
from .inputs import dpm_inputs, sg2vec_inputs
from .timing import single_stream, warm_up

RUNTIMES = ("onnxruntime", "torchscript", "eager")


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
    return artifacts / artifact_names(model)["onnx" if runtime == "onnxruntime" else "torchscript"]


def _open(path: Path, runtime: str, facts: dict, threads: int):
    names = ([i["name"] for i in facts["artifact"]["inputs"]], [o["name"] for o in facts["artifact"]["outputs"]])
    if runtime == "onnxruntime":
        return OnnxRuntime(path, optimize=True, intra_op_threads=threads)
    import torch  # only the torch runtimes need it: a board timing ONNX files has none

    torch.set_num_threads(threads)
    module = load_torchscript(path)
    if runtime == "eager":
        from ..checkpoints import build_model

        # The TorchScript file holds the exported weights; eager runs them in the Python model.
        module = build_model(facts["model"], facts.get("config"), dict(module.state_dict()))
    return TorchModuleRuntime(module, *names)


def _query(runtime, facts: dict, feeds: list) -> Callable[[int], None]:
    if facts["model"] != "sg2vec":
        return lambda i: runtime.run(feeds[i % len(feeds)])
    import numpy as np

    state_shape = (1, 1, facts["config"]["lstm_dim"])
    zeros = np.zeros(state_shape, np.float32)
    state = {"h0": zeros, "c0": zeros}

    def query(i: int) -> None:
        index = i % len(feeds)
        if index == 0:
            state["h0"], state["c0"] = zeros, zeros
        feed = feeds[index]
        feed["h0"], feed["c0"] = state["h0"], state["c0"]
        out = runtime.run(feed)
        state["h0"], state["c0"] = out["h1"], out["c1"]

    return query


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


def profile_model(
    model: str,
    runtime: str,
    artifacts: Path,
    target: Target,
    meter: Meter,
    meter_reason: str,
    timing: TimingSettings,
    progress: Callable[[str], None],
    recorded: tuple = (),
) -> dict:
    """Profile one model; ``recorded`` is (Clip, its file) to time on, else a synthetic clip."""
    path = artifact_path(artifacts, model, runtime)
    facts = read_facts(path)
    if timing.cpus:
        try:
            os.sched_setaffinity(0, set(timing.cpus))
        except (OSError, ValueError) as exc:
            raise UserError(f"cannot pin to CPUs {list(timing.cpus)}: {exc}") from exc
    session = _open(path, runtime, facts, timing.threads)
    inputs = sg2vec_inputs(facts, *recorded) if model == "sg2vec" else dpm_inputs(*recorded)
    query = _query(session, facts, inputs.feeds)
    measured_power = not isinstance(meter, NullMeter)

    meter.start()
    try:
        windows = {}
        # Always measured, so that an external meter's log can still be applied later.
        progress(f"{model}: idle window, {timing.idle_s:g} s")
        windows["idle"], _ = _window("idle", lambda: time.sleep(timing.idle_s))
        progress(
            f"{model}: {runtime}, {timing.warmup_queries} warm-up queries, then at least "
            f"{timing.min_queries} queries and {timing.duration_s:g} s"
        )
        warm = warm_up(query, timing.warmup_queries)
        windows["run"], measurement = _window(
            "run",
            lambda: single_stream(
                query,
                timing.min_queries,
                timing.duration_s,
                first_index=len(warm),
                warmup_latencies_ns=warm,
                progress=lambda n, s: progress(
                    f"{model}: {s:.0f} s, {n} queries (runs to {timing.duration_s:g} s and "
                    f"{timing.min_queries} queries)"
                ),
            ),
        )
    finally:
        samples = meter.stop()
    stats = measurement.stats_ms()

    profile = {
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
        "latencies_ns": list(measurement.latencies_ns),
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
        "meter_choice": meter_reason,
        "windows": {name: window.as_dict() for name, window in windows.items()},
        "timing": timing.as_dict(),
        "inputs": inputs.description,
        "warnings": measurement.warnings(),
    }
    mismatch = host_mismatch(target)
    profile["target_matches_host"] = mismatch is None
    if mismatch:
        profile["warnings"].append(mismatch)
    if facts["target"]["name"] != target.name:
        profile["warnings"].append(f"the artifact was exported for target {facts['target']['name']}, not {target.name}")
    if target.power.note:
        profile["warnings"].append(target.power.note)
    if measured_power:
        profile.update(power_figures(meter, samples, windows, stats["mean"]))
    return profile


def _staged(profile: dict, folder: Path) -> str:
    """``profile`` written whole to a temporary file in ``folder``; its path."""
    handle, temporary = tempfile.mkstemp(dir=folder, prefix=".profile-", suffix=".json")
    try:
        with os.fdopen(handle, "w") as stream:
            # allow_nan=False: NaN is not JSON, and no profile number may be NaN or inf.
            json.dump(profile, stream, indent=1, sort_keys=True, allow_nan=False)
            stream.write("\n")
    except BaseException:
        os.unlink(temporary)
        raise
    return temporary


def write_profile(profile: dict, out_dir: Path) -> Path:
    """Write ``profile`` as a new file in ``out_dir``: whole (a temporary file, then a
    hard link that fails rather than replace), never over an existing profile."""
    out_dir.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(profile["windows"]["run"]["start"]))
    stem = f"{profile['model']}-{profile['runtime']}-{profile['target']}-{stamp}"
    temporary = _staged(profile, out_dir)
    try:
        for attempt in range(1, 1000):
            final = out_dir / (f"{stem}.json" if attempt == 1 else f"{stem}-{attempt}.json")
            try:
                os.link(temporary, final)
                return final
            except FileExistsError:
                continue
        raise UserError(f"too many profiles named {stem}* in {out_dir}")
    finally:
        os.unlink(temporary)


def write_updated(profile: dict, path: Path) -> None:
    """Replace ``path`` with ``profile`` atomically (filling in power afterwards)."""
    temporary = _staged(profile, path.parent)
    try:
        os.replace(temporary, path)
    except BaseException:
        os.unlink(temporary)
        raise
