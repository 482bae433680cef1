"""NVIDIA's own benchmark, trtexec (on every JetPack and DRIVE OS image), as a
profiling runtime. The engine is built from the ONNX file first, outside the
measured windows; then trtexec runs it while the meter samples. Per-query times
come from its ``--exportTimes`` JSON where the TensorRT version writes one (6 and
later); TensorRT 4 and 5 print only per-run averages, which are recorded as such,
with their count. The parsers are tested on real outputs (tests/data/trtexec)."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from ...errors import TrtexecError, telling_line
from ...util.typed import is_number
from ..timing import Measurement, RunAverages, TimedRun, TimingSettings, timed_window

DEFAULT_PATHS = ("/usr/src/tensorrt/bin/trtexec",)
WARMUP_MS = 500
RUNS_PER_AVERAGE = 10  # TensorRT 4/5 trtexec's --avgRuns default
# "Average over 10 runs is 55.2518 ms (host walltime is 55.3944 ms, 99% percentile time is 59.9569)." (TRT 4/5)
_AVERAGE_OVER = re.compile(r"Average over (\d+) runs is ([0-9.eE+-]+) ms(?: \(host walltime is ([0-9.eE+-]+) ms)?")
# "Average on 10 runs - GPU latency: 3.49 ms - Host latency: 3.58 ms (...)" (TRT 7 and later)
_AVERAGE_ON = re.compile(r"Average on (\d+) runs - GPU latency: ([0-9.eE+-]+) ms - Host latency: ([0-9.eE+-]+) ms")
_VERSION = re.compile(r"\[TensorRT v(\d+)\]")


def version_of(output: str) -> str | None:
    """TensorRT's version from trtexec's banner, where it encodes it as TensorRT's
    NV_TENSORRT_VERSION: "[TensorRT v8601]" (major, minor, two-digit patch) is 8.6.1,
    "[TensorRT v101303]" (two digits each) is 10.13.3; None where the banner has none
    (before TensorRT 8)."""
    found = _VERSION.search(output)
    if not found:
        return None
    digits = found.group(1)
    width = 2 if len(digits) >= 6 else 1
    major, minor, patch = digits[:width], digits[width : 2 * width], digits[2 * width :]
    return f"{int(major)}.{int(minor)}.{int(patch or 0)}"


def failure(output: str) -> str:
    """The line of a failed trtexec run that says why (the parser's error, else the first [E])."""
    return telling_line(output, ("No importer registered", "ERROR:", "[E]"))


def parse_times(text: str, source: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(host latencies, GPU compute times) in ms, one per timed query, from an
    ``--exportTimes`` file: a JSON list of per-query records with ``latencyMs``
    (H2D + compute + D2H) and ``computeMs``."""
    try:
        records = json.loads(text, parse_constant=lambda name: float("nan"))
    except ValueError:
        raise TrtexecError(f"{source} is not trtexec's --exportTimes JSON") from None
    latencies, computes = [], []
    for record in records if isinstance(records, list) else [None]:
        values = [record.get(k) if isinstance(record, dict) else None for k in ("latencyMs", "computeMs")]
        if not all(is_number(v) for v in values):
            raise TrtexecError(f"{source}: a record without finite latencyMs and computeMs: {str(record)[:80]}")
        if not values[0] > 0 or values[1] < 0:
            raise TrtexecError(f"{source}: a record with a latency that is not positive: {str(record)[:80]}")
        latencies.append(float(values[0]))
        computes.append(float(values[1]))
    if not latencies:
        raise TrtexecError(f"{source} holds no timed query")
    return tuple(latencies), tuple(computes)


def parse_averages(output: str) -> tuple[tuple[float, ...], int, str]:
    """(per-run averages in ms, queries per average, what they time) from trtexec's
    printed lines: host walltime where TensorRT 5 prints it, else the GPU time of
    TensorRT 4; "Host latency" of TensorRT 7 and later."""
    averages, counts, kinds = [], set(), set()
    for line in output.splitlines():
        over, on = _AVERAGE_OVER.search(line), _AVERAGE_ON.search(line)
        if over:
            counts.add(int(over.group(1)))
            averages.append(float(over.group(3) or over.group(2)))
            kinds.add("host walltime" if over.group(3) else "GPU time")
        elif on:
            counts.add(int(on.group(1)))
            averages.append(float(on.group(3)))
            kinds.add("host latency")
    if not averages or len(counts) != 1 or len(kinds) != 1:
        raise TrtexecError("trtexec printed no per-run averages to read: run it by hand to see what it says")
    if not all(math.isfinite(a) and a > 0 for a in averages):
        raise TrtexecError("trtexec printed an average that is not a positive number of ms")
    return tuple(averages), counts.pop(), kinds.pop()


@dataclass(frozen=True)
class Trtexec:
    """``--runtime trtexec``: the board's trtexec, driven as its ``--help`` says it can be."""

    name = "trtexec"
    path: Path
    fp16: bool
    export_times: bool  # its --help lists --exportTimes (TensorRT 6 and later)
    load_engine: bool  # it can load a saved engine (TensorRT 5.1 and later)
    skip_inference: bool  # --skipInference (TensorRT 8.4 and later): a build that runs nothing

    def _run(self, arguments: list[str], what: str) -> str:
        """The output of a successful run."""
        try:
            done = subprocess.run([str(self.path), *arguments], capture_output=True, text=True)
        except OSError as exc:
            raise TrtexecError(f"cannot run {self.path}: {exc.strerror or exc}") from exc
        output = done.stdout + done.stderr
        if done.returncode != 0:
            raise TrtexecError(f"trtexec could not {what}: {failure(output)}")
        return output

    def prepare(self, onnx: Path, facts: dict, inputs, timing: TimingSettings, folder: Path, progress):
        """Build the engine now (outside the windows); return the timed run. trtexec
        feeds its own inputs (``inputs`` is not used)."""
        engine = folder / "model.engine"
        precision = ["--fp16"] if self.fp16 else []
        ran = {"path": str(self.path), "fp16": self.fp16}
        if self.load_engine:
            progress(f"building a TensorRT engine from {onnx} with trtexec (not timed)")
            if self.skip_inference:
                quiet = ["--skipInference"]
            elif self.export_times:  # TensorRT 6 to 8.3: the shortest run they allow
                quiet = ["--iterations=1", "--duration=0", "--warmUp=0"]
            else:  # TensorRT 5.1
                quiet = ["--iterations=1", "--avgRuns=1"]
            self._run([f"--onnx={onnx}", f"--saveEngine={engine}", *precision, *quiet], f"build an engine from {onnx}")
            model = [f"--loadEngine={engine}"]
        else:
            model = [f"--onnx={onnx}", *precision]  # TensorRT 4 cannot load a saved engine
        times = folder / "times.json"
        if self.export_times:
            repeat = [f"--warmUp={WARMUP_MS}", f"--duration={math.ceil(timing.duration_s)}", f"--exportTimes={times}"]
            repeat.append(f"--iterations={timing.min_queries}")
        else:  # no duration option: enough runs of RUNS_PER_AVERAGE for --min-queries
            runs = max(1, math.ceil(timing.min_queries / RUNS_PER_AVERAGE))
            repeat = [f"--iterations={runs}", f"--avgRuns={RUNS_PER_AVERAGE}"]

        def timed() -> TimedRun:
            window, output = timed_window("run", lambda: self._run([*model, *repeat], f"run {onnx}"))
            ran["version"] = version_of(output)
            if self.export_times:
                latencies, computes = parse_times(_read(times), str(times))
                measurement = Measurement(tuple(round(ms * 1e6) for ms in latencies))
                ran.update(
                    timing="per query: host latency (H2D + compute + D2H) from --exportTimes",
                    gpu_compute_ms_mean=sum(computes) / len(computes),
                    warmup_ms=WARMUP_MS,
                )
                timed_s = sum(latencies) / 1000
            else:
                averages, count, kind = parse_averages(output)
                measurement = RunAverages(averages, count)
                ran.update(timing=f"per-run averages of {count} queries ({kind}), {len(averages)} of them")
                timed_s = sum(averages) * count / 1000
            ran["window"] = (
                f"the trtexec process ({window.duration_s:.2f} s: engine load, warm-up, timed queries, report), "
                f"of which the timed queries took {timed_s:.2f} s"
            )
            no_power = ""
            if not self.load_engine:
                no_power = (
                    "TensorRT 4's trtexec builds the engine inside its run, so the run window's power is not the "
                    "model's: no power or energy recorded (apply a meter log with 'sg2vec-edge energy' at your risk)"
                )
            described = {"source": "trtexec's own random data (static shapes: the same work for any values)"}
            return TimedRun((), measurement, window, {"trtexec": ran, "inputs": described}, no_power)

        return timed


def _read(path: Path) -> str:
    try:
        return path.read_text()
    except OSError as exc:
        raise TrtexecError(
            f"trtexec wrote no timing file {path} ({exc.strerror}): its version may lack --exportTimes"
        ) from exc


def find(path: Path | None, fp16: bool) -> Trtexec:
    """trtexec: ``--trtexec PATH``, else on PATH, else where JetPack installs it; what
    its ``--help`` lists decides how it is driven."""
    candidates = [str(path)] if path else [shutil.which("trtexec") or "", *DEFAULT_PATHS]
    found = next((Path(c) for c in candidates if c and Path(c).is_file()), None)
    if found is None:
        where = str(path) if path else f"on PATH nor at {', '.join(DEFAULT_PATHS)}"
        raise TrtexecError(
            f"no trtexec {where}: it ships with TensorRT on JetPack and DRIVE OS; give its path with --trtexec"
        )
    try:
        done = subprocess.run([str(found), "--help"], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise TrtexecError(f"cannot run {found} --help: {exc}") from exc
    text = done.stdout + done.stderr
    if "--onnx" not in text:
        raise TrtexecError(f"{found} --help does not list --onnx: it is not a trtexec that reads ONNX files")
    return Trtexec(found, fp16, "--exportTimes" in text, "--loadEngine" in text, "--skipInference" in text)
