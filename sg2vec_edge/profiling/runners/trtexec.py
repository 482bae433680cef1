"""NVIDIA's own benchmark, trtexec (on every JetPack and DRIVE OS image), as a
profiling runtime. The engine is built from the ONNX file first, outside the
measured windows; then trtexec runs it while the meter samples. Per-query times
come from its ``--exportTimes`` JSON where the TensorRT version writes one (6 and
later); TensorRT 4 and 5 print only per-run averages, which are recorded as such,
with their count. The parsers are tested on real outputs (tests/data/trtexec)."""

from __future__ import annotations

import math
import re
import shlex
import shutil
import signal
import time
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Callable

from ...errors import TrtexecError, UserError, telling_line
from ...meters.energy import Window
from ...util import children
from ...util.files import parse_json, path_kind
from ...util.typed import is_number
from ..timing import Measurement, RunAverages, TimedRun, TimingSettings
from .plan import Board, BoardRun

DEFAULT_PATHS = ("/usr/src/tensorrt/bin/trtexec",)
WARMUP_MS = 500
RUNS_PER_AVERAGE = 10  # TensorRT 4/5 trtexec's --avgRuns default
HELP_LIMIT_S = 60
# An engine build of these small models takes seconds on a PC and minutes on a Jetson
# Nano; one still running after this long has hung.
BUILD_LIMIT_S = 1800
BUILD_LIMIT = "the most an engine build of these models is given; they take minutes on a Jetson Nano"
# printProlog (TensorRT 7 and later, samples/common/sampleReporting.cpp), printed as the
# timed run ends: "Warmup completed 6 queries over 200 ms", "Timing trace has 126
# queries over 3.0734 s".
_WARMED = re.compile(r"Warmup completed (\d+) queries over ([0-9.eE+-]+) ms")
_TRACE = re.compile(r"Timing trace has (\d+) queries over ([0-9.eE+-]+) s")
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
    if len(digits) < 3:
        line = next(line for line in output.splitlines() if found.group(0) in line)
        raise TrtexecError(
            f"trtexec's banner gives TensorRT's version as {digits}, not as NV_TENSORRT_VERSION's digits "
            f"(at least three): '{line.strip()[:120]}'"
        )
    width = 2 if len(digits) >= 6 else 1
    major, minor, patch = digits[:width], digits[width : 2 * width], digits[2 * width :]
    return f"{int(major)}.{int(minor)}.{int(patch or 0)}"


def failure(output: str) -> str:
    """The line of a failed trtexec run that says why (the parser's error, else the first [E])."""
    return telling_line(output, ("No importer registered", "ERROR:", "[E]"))


def failure_of(returncode: int, what: str, output: str) -> TrtexecError:
    """The one line of a trtexec that exited with ``returncode`` (negative: killed by that signal)."""
    killed = f" (killed by {signal.Signals(-returncode).name})" if returncode < 0 else ""
    return TrtexecError(f"trtexec could not {what}{killed}: {failure(output)}")


def parse_times(text: str, source: str, most_ms: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(host latencies, GPU compute times) in ms, one per timed query, from an
    ``--exportTimes`` file: a JSON list of per-query records with ``latencyMs``
    (H2D + compute + D2H) and ``computeMs``, none longer than ``most_ms`` (the run
    that timed them)."""
    try:
        records = parse_json(text, source, parse_constant=lambda name: float("nan"))
    except UserError:
        raise TrtexecError(f"{source} is not trtexec's --exportTimes JSON") from None
    latencies, computes = [], []
    for record in records if isinstance(records, list) else [None]:
        values = [record.get(k) if isinstance(record, dict) else None for k in ("latencyMs", "computeMs")]
        if not all(is_number(v) for v in values):
            raise TrtexecError(f"{source}: a record without finite latencyMs and computeMs: {str(record)[:80]}")
        if not values[0] > 0 or values[1] < 0:
            raise TrtexecError(f"{source}: a record with a latency that is not positive: {str(record)[:80]}")
        if max(values) > most_ms:
            raise TrtexecError(
                f"{source}: a record with a latency longer than the {most_ms:.0f} ms run that timed it: {str(record)[:80]}"
            )
        latencies.append(float(values[0]))
        computes.append(float(values[1]))
    if not latencies:
        raise TrtexecError(f"{source} holds no timed query")
    return tuple(latencies), tuple(computes)


def parse_averages(output: str, most_ms: float) -> tuple[tuple[float, ...], int, str]:
    """(per-run averages in ms, queries per average, what they time) from trtexec's
    printed lines: host walltime where TensorRT 5 prints it, else the GPU time of
    TensorRT 4; "Host latency" of TensorRT 7 and later. None may be longer than
    ``most_ms``, the run that timed them."""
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
        if (over or on) and not (math.isfinite(averages[-1]) and 0 < averages[-1] <= most_ms):
            raise TrtexecError(
                f"trtexec printed an average that is not a positive number of ms within its {most_ms:.0f} ms run: "
                f"'{line.strip()[:120]}'"
            )
    if not averages or len(counts) != 1 or len(kinds) != 1:
        raise TrtexecError("trtexec printed no per-run averages to read: run it by hand to see what it says")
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

    def engine_command(self, onnx, engine) -> list[str] | None:
        """The command that builds the engine ``engine`` from ``onnx``, outside the
        windows (None: this TensorRT cannot load a saved engine, so its run builds it)."""
        if not self.load_engine:
            return None
        if self.skip_inference:
            quiet = ["--skipInference"]
        elif self.export_times:  # TensorRT 6 to 8.3: the shortest run they allow
            quiet = ["--iterations=1", "--duration=0", "--warmUp=0"]
        else:  # TensorRT 5.1
            quiet = ["--iterations=1", "--avgRuns=1"]
        return [str(self.path), f"--onnx={onnx}", f"--saveEngine={engine}", *self._precision, *quiet]

    @property
    def _precision(self) -> list[str]:
        return ["--fp16"] if self.fp16 else []

    def run_command(self, onnx, engine, times, timing: TimingSettings) -> list[str]:
        """The timed run's command: of the saved engine, or of ``onnx`` on TensorRT 4;
        per-query times into ``times`` where it can write them."""
        model = [f"--loadEngine={engine}"] if self.load_engine else [f"--onnx={onnx}", *self._precision]
        if self.export_times:
            repeat = [f"--warmUp={WARMUP_MS}", f"--duration={math.ceil(timing.duration_s)}", f"--exportTimes={times}"]
            repeat.append(f"--iterations={timing.min_queries}")
        else:  # no duration option: enough runs of RUNS_PER_AVERAGE for --min-queries
            runs = max(1, math.ceil(timing.min_queries / RUNS_PER_AVERAGE))
            repeat = [f"--iterations={runs}", f"--avgRuns={RUNS_PER_AVERAGE}"]
        return [str(self.path), *model, *repeat]

    def prepare(self, onnx: Path, facts: dict, inputs, timing: TimingSettings, folder: Path, progress):
        """Build the engine now (outside the windows); return the timed run. trtexec
        feeds its own inputs (``inputs`` is not used)."""
        engine, times = folder / "model.engine", folder / "times.json"
        build = self.engine_command(onnx, engine)
        if build:
            progress(f"building a TensorRT engine from {onnx} with trtexec (not timed)")
            done = children.run(build, BUILD_LIMIT_S, BUILD_LIMIT, TrtexecError, merge=True)
            if done.returncode != 0:
                raise failure_of(done.returncode, f"build an engine from {onnx}", done.output)
        command = self.run_command(onnx, engine, times, timing)

        def timed() -> TimedRun:
            wall, started = time.time(), time.monotonic()
            child = children.StampedLines(command, TrtexecError)
            returncode = child.wait(*timing.child_limit, TrtexecError)
            lifetime = (wall, started, child.ended)
            return self.result(onnx, returncode, child.lines, lifetime, lambda: _read(times), str(times))

        return timed

    def result(
        self, onnx, returncode: int, lines: list, lifetime: tuple, times: Callable[[], str], times_name: str
    ) -> TimedRun:
        """The timed run of a trtexec that exited with ``returncode`` having printed
        ``lines`` (each stamped as it came) over ``lifetime`` (its start on the wall
        clock, its start and end on the monotonic clock of the machine it ran on);
        ``times()``: the text of its --exportTimes file ``times_name``."""
        wall, started, ended = lifetime
        output = "\n".join(line for _, line in lines)
        if returncode != 0:
            raise failure_of(returncode, f"run {onnx}", output)
        ran = {"path": str(self.path), "fp16": self.fp16, "version": version_of(output)}
        lifetime_ms = (ended - started) * 1000
        if self.export_times:
            latencies, computes = parse_times(times(), times_name, lifetime_ms)
            measurement = Measurement(tuple(round(ms * 1e6) for ms in latencies))
            ran.update(
                timing="per query: host latency (H2D + compute + D2H) from --exportTimes",
                gpu_compute_ms_mean=sum(computes) / len(computes),
                warmup_ms=WARMUP_MS,
            )
            timed_s = sum(latencies) / 1000
        else:
            averages, count, kind = parse_averages(output, lifetime_ms)
            measurement = RunAverages(averages, count)
            ran.update(timing=f"per-run averages of {count} queries ({kind}), {len(averages)} of them")
            timed_s = sum(averages) * count / 1000
        edges, how = timed_span(lines, started, ended)
        window = Window("run", wall + edges[0] - started, wall + edges[1] - started, *edges)
        ran["window"] = f"{how} ({window.duration_s:.2f} s); the timed queries' latencies add up to {timed_s:.2f} s"
        no_power = ""
        if not self.load_engine:
            no_power = (
                "TensorRT 4's trtexec builds the engine inside its run, so the run window's power is not the "
                "model's: no power or energy recorded (apply a meter log with 'sg2vec-edge energy' at your risk)"
            )
        elif edges == (started, ended):
            no_power = (
                f"trtexec did not say when its timed queries ran ({how}), and its process also loads the engine "
                "and warms up: no power or energy recorded (apply a meter log with 'sg2vec-edge energy' at your "
                "risk)"
            )
        described = {"source": "trtexec's own random data (static shapes: the same work for any values)"}
        return TimedRun((), measurement, window, {"trtexec": ran, "inputs": described}, no_power)


def timed_span(lines: list[tuple[float, str]], started: float, ended: float) -> tuple[tuple[float, float], str]:
    """When trtexec's timed queries ran, on this process's monotonic clock, from the
    lines it printed, each stamped as it came (``started``..``ended``: its process):
    TensorRT 7 and later print the warm-up and the timing trace's length as the timed
    run ends; TensorRT 5 prints each per-run average as it completes. Else, or where
    the span would not lie inside the process, the whole process, and why."""
    for stamp, line in lines:
        trace = _TRACE.search(line)
        if trace:
            span = (stamp - float(trace.group(2)), stamp)
            how = "trtexec's timing trace, ending as it printed its length"
            break
    else:
        averages = [(stamp, _AVERAGE_OVER.search(line)) for stamp, line in lines]
        averages = [(stamp, found) for stamp, found in averages if found]
        if not averages:
            return (started, ended), "the whole trtexec process: it printed no timing trace"
        first_ms = float(averages[0][1].group(3) or averages[0][1].group(2)) * int(averages[0][1].group(1))
        span = (averages[0][0] - first_ms / 1000, averages[-1][0])
        how = "trtexec's per-run averages, each stamped as it printed it"
    if not (math.isfinite(span[0]) and started <= span[0] < span[1] <= ended):
        return (started, ended), "the whole trtexec process: the span it printed does not fit in its run"
    return span, how


def _read(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError as exc:
        raise TrtexecError(
            f"trtexec wrote no timing file {path} ({exc.strerror}): its version may lack --exportTimes"
        ) from exc


def find(path: Path | None, fp16: bool) -> Trtexec:
    """trtexec: ``--trtexec PATH``, else on PATH, else where JetPack installs it; what
    its ``--help`` lists decides how it is driven."""
    candidates = [str(path)] if path else [shutil.which("trtexec") or "", *DEFAULT_PATHS]
    found = next((Path(c) for c in candidates if c and path_kind(Path(c), "--trtexec") == "file"), None)
    if found is None:
        where = str(path) if path else f"on PATH nor at {', '.join(DEFAULT_PATHS)}"
        raise TrtexecError(
            f"no trtexec {where}: it ships with TensorRT on JetPack and DRIVE OS; give its path with --trtexec"
        )
    text = children.run(
        [str(found), "--help"], HELP_LIMIT_S, "the most a --help is given", TrtexecError, merge=True
    ).output
    return driven(found, text, fp16)


def driven(found, text: str, fp16: bool) -> Trtexec:
    """The trtexec at ``found`` (here, or a board's), driven as its ``--help`` text says it can be."""
    if "--onnx" not in text:
        raise TrtexecError(f"{found} --help does not list --onnx: it is not a trtexec that reads ONNX files")
    return Trtexec(found, fp16, "--exportTimes" in text, "--loadEngine" in text, "--skipInference" in text)


class TrtexecOnBoard:
    """``--runtime trtexec`` on a board: the board's trtexec, its engine built there
    before the windows, then run."""

    def ready(self, board: Board, work, progress: Callable[[str], None]) -> Trtexec:
        """The board's trtexec: ``--trtexec PATH`` there, else on its PATH, else where JetPack installs it."""
        path = work.trtexec
        where = [shlex.quote(str(path))] if path else ['"$(command -v trtexec)"', *map(shlex.quote, DEFAULT_PATHS)]
        found = board.run(
            ["sh", "-c", " ".join(f"[ -x {w} ] && echo {w} && exit 0;" for w in where) + " exit 1"], "finding trtexec"
        )
        if found["returncode"] != 0:
            place = str(path) if path else f"on its PATH nor at {', '.join(DEFAULT_PATHS)}"
            raise TrtexecError(
                f"{board.destination} has no trtexec {place}: it ships with TensorRT on JetPack and DRIVE OS; give its "
                "path there with --trtexec, or its folder in --remote-env PATH=..."
            )
        program = found["stdout"].strip().splitlines()[-1]
        helped = board.run([program, "--help"], "asking trtexec what it can do", HELP_LIMIT_S)
        return driven(PurePosixPath(program), helped["stdout"] + helped["stderr"], work.fp16)

    def plan(
        self, board: Board, prepared, artifact: str, timing: TimingSettings, folder: Path, work, trt: Trtexec
    ) -> BoardRun:
        model = prepared.model
        engine, times = f"inputs/{model}/model.engine", f"inputs/{model}/times.json"
        before = trt.engine_command(artifact, engine)

        def build(progress: Callable[[str], None]) -> None:
            progress(
                f"{board.destination}: building a TensorRT engine from {prepared.path.name} with trtexec (not timed)"
            )
            board.shell(["mkdir", "-p", f"inputs/{model}"], "making the engine's folder")
            done = board.run(before, f"building an engine of {model}", BUILD_LIMIT_S)
            if done["returncode"] != 0:
                what = f"build an engine from {prepared.path.name} on {board.destination}"
                raise failure_of(done["returncode"], what, done["stdout"] + done["stderr"])

        def result(child: dict, written: dict) -> TimedRun:
            def text() -> str:
                if times not in written:
                    raise TrtexecError(
                        f"trtexec wrote no timing file {times} on {board.destination}: its version may lack "
                        "--exportTimes"
                    )
                return written[times]

            lifetime = (child["started_wall"], child["started"], child["ended"])
            lines = [(stamp, line) for stamp, line in child["lines"]]
            return trt.result(artifact, child["returncode"], lines, lifetime, text, f"{board.destination}:{times}")

        return BoardRun(
            {artifact: prepared.path},
            trt.run_command(artifact, engine, times, timing),
            result,
            before=before,
            build=build if before else None,
            stamped=True,
            written=(times,) if trt.export_times else (),
        )
