"""The C++ SingleStream harness (``sg2vec_edge/data/cpp``, linked from ``export/cpp``)
as a profiling runtime: built on first use (``harness_build``), fed an inputs file,
run as a child process while the meter samples, here or on a board, and its JSON
checked before any number of it is used."""

from __future__ import annotations

import hashlib
import json
import signal
import time
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Callable

import numpy as np

from ... import board as board_side
from ...errors import HarnessError, RemoteError, telling_line
from ...meters.energy import Window
from ...models import registry
from ...util import children
from ...util.files import file_sha256
from ...util.typed import is_number
from ..timing import Measurement, TimedRun, TimingSettings
from .harness_build import BUILD_FAILURE_MARKERS, BUILD_LIMIT_S, source_files
from .plan import Board, BoardRun

HARNESS_SCHEMA = "sg2vec-edge.harness/1"
INPUTS_HEADER = "sg2vec-edge-inputs 1"


def write_inputs(model: str, source, folder: Path) -> Path:
    """The harness's inputs file (format in ``inputs.hpp``) for ``source``: sg2vec's
    scene graphs (one clip) or DPM's windows [n, 5, 64, 64] as 8-bit PGM frames."""
    path = folder / "inputs.txt"
    lines = [f"{INPUTS_HEADER} {model}"] + registry.get(model).queries.inputs_lines(source, folder)
    path.write_text("\n".join(lines) + "\n")
    return path


def _whole_list(value) -> bool:
    return isinstance(value, list) and all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in value)


def timing_options(timing: TimingSettings) -> list[str]:
    """The protocol's timing options, as the harness (and the board's ONNX Runtime runner) take them."""
    return [
        "--warmup", str(timing.warmup_queries), "--min-queries", str(timing.min_queries),
        "--duration", repr(timing.duration_s), "--threads", str(timing.threads),
    ]  # fmt: skip


def run(binary: Path, artifact: Path, inputs: Path, count: int, timing: TimingSettings) -> TimedRun:
    """Run the harness on ``artifact`` with ``count`` inputs and the profile's timing settings."""
    command = [str(binary), "--model", str(artifact), "--inputs", str(inputs), *timing_options(timing)]
    before = time.monotonic()
    done = children.run(command, *timing.child_limit, HarnessError)
    after = time.monotonic()
    said = telling_line(done.stderr)
    if done.returncode < 0:
        raise HarnessError(
            f"the C++ harness {binary} was killed by {signal.Signals(-done.returncode).name} ({said}): "
            f"remove {binary.parent} to rebuild it, or report a bug"
        )
    if done.returncode != 0:
        raise HarnessError(f"the C++ harness failed: {said}")
    return parse(done.stdout, binary, count, timing.min_queries, (before, after))


def parse(
    stdout: str,
    binary: Path,
    count: int,
    min_queries: int,
    lifetime: tuple[float, float],
    fix: str = "",
    name: str = "the C++ harness",
) -> TimedRun:
    """The harness's JSON, every field used checked; ``lifetime`` is the child's life
    on the monotonic clock of the machine it ran on, which must hold the run window it
    reports. Its facts are what the harness says of itself: library and its version,
    compiler, threads. ``fix``: what to do about damaged output (default: rebuild it);
    ``name``: what printed it (the board's ONNX Runtime runner speaks the same protocol)."""

    def damaged(what: str) -> HarnessError:
        return HarnessError(
            f"{name} {binary} printed {what}, not its JSON: {fix or f'remove {binary.parent} to rebuild it'}"
        )

    try:
        result = json.loads(stdout, parse_constant=lambda name: float("nan"))
    except (ValueError, RecursionError):
        raise damaged(f"'{stdout.strip()[:60]}'") from None
    if not isinstance(result, dict) or result.get("schema") != HARNESS_SCHEMA:
        raise damaged("JSON of another schema")
    latencies, warm = result.get("latencies_ns"), result.get("warmup_ns")
    if not (_whole_list(latencies) and _whole_list(warm)) or len(latencies) < min_queries:
        raise damaged(f"latencies that are not {min_queries} or more whole numbers of ns")
    window = result.get("window")
    keys = ("start_steady_ns", "end_steady_ns", "start_system_ns", "end_system_ns")
    if not isinstance(window, dict) or not _whole_list([window.get(k) for k in keys]):
        raise damaged("no run window")
    start, end = window["start_steady_ns"] / 1e9, window["end_steady_ns"] / 1e9
    if not lifetime[0] <= start < end <= lifetime[1]:
        raise damaged("a run window outside its own lifetime (its steady clock is not CLOCK_MONOTONIC)")
    outputs = result.get("outputs")
    try:
        values = np.asarray(outputs, dtype=np.float64)
    except (TypeError, ValueError):
        values = np.empty(0)
    if values.ndim != 2 or values.shape[0] != count or not np.isfinite(values).all():
        raise damaged(f"outputs that are not {count} rows of finite numbers")
    facts = {k: v for k, v in result.items() if isinstance(v, str) or is_number(v)}
    facts["binary"] = str(binary)
    duration = end - start
    system_start = window["start_system_ns"] / 1e9
    return TimedRun(
        tuple(warm),
        Measurement(tuple(latencies)),
        Window("run", system_start, system_start + duration, start, end),
        {"harness": facts},
        outputs=values,
    )


@dataclass(frozen=True)
class HarnessRunner:
    """``--runtime cpp-onnxruntime`` or ``cpp-libtorch``: the harness built for it, run
    as a child process on the same inputs as Python's."""

    name: str
    binary: Path

    def prepare(self, artifact: Path, facts: dict, inputs, timing: TimingSettings, folder: Path, progress):
        inputs_file = write_inputs(facts["model"], inputs.source, folder)
        return lambda: run(self.binary, artifact, inputs_file, len(inputs.feeds), timing)


def board_result(
    label: str, count: int, timing: TimingSettings, fix: str, name: str
) -> Callable[[dict, dict], TimedRun]:
    """How the supervisor's record of a run of the harness's protocol on a board (this
    harness, or the board side's ONNX Runtime runner, at ``label``) becomes a timed run."""

    def result(child: dict, written: dict) -> TimedRun:
        returncode = child["returncode"]
        if returncode != 0:
            killed = f" (killed by {signal.Signals(-returncode).name})" if returncode < 0 else ""
            raise HarnessError(f"{label} failed{killed}: {telling_line(child['stderr'])}")
        lifetime = (child["started"], child["ended"])
        return parse(child["stdout"], PurePosixPath(label), count, timing.min_queries, lifetime, fix, name)

    return result


class HarnessOnBoard:
    """``--runtime cpp-onnxruntime`` and ``cpp-libtorch`` on a board: the harness built
    there from the shipped sources, on the inputs file made here."""

    def ready(self, board: Board, work, progress: Callable[[str], None]) -> str:
        """The harness for ``work.runtime`` built on ``board`` (once per sources, runtime
        and --remote-env): its path there."""
        runtime = work.runtime
        sources = source_files()
        build = f"board/{board_side.HARNESS_BUILD}"
        board.sync({f"cpp/{p.name}": p for p in sources} | {build: Path(board_side.FOLDER) / board_side.HARNESS_BUILD})
        key = hashlib.sha256(
            json.dumps(
                {"runtime": runtime, "sources": {p.name: file_sha256(p) for p in sources}, "env": board.env},
                sort_keys=True,
            ).encode()
        ).hexdigest()[:16]
        library = "onnxruntime" if runtime == "cpp-onnxruntime" else "libtorch"
        progress(f"{board.destination}: the C++ harness for {runtime} (built there once, cached by its sources)")
        done = board.run(
            ["sh", build, library, "cpp", f"harness/{runtime}-{key}", board.python],
            f"building the C++ harness for {runtime}",
            BUILD_LIMIT_S,
        )
        if done["returncode"] == 3:
            raise RemoteError(f"{board.destination}: {telling_line(done['stderr'])}")
        if done["returncode"] != 0:
            raise HarnessError(
                f"building the C++ harness for {runtime} on {board.destination} failed: "
                f"{telling_line(done['stderr'], BUILD_FAILURE_MARKERS)}"
            )
        return done["stdout"].strip().splitlines()[-1]

    def plan(self, board: Board, prepared, artifact: str, timing: TimingSettings, folder: Path, work, tool) -> BoardRun:
        model = prepared.model
        write_inputs(model, prepared.inputs.source, folder)
        files = {artifact: prepared.path, **{f"inputs/{model}/{p.name}": p for p in sorted(folder.iterdir())}}
        command = [tool, "--model", artifact, "--inputs", f"inputs/{model}/inputs.txt", *timing_options(timing)]
        label = f"{board.destination}:{board.folder}/{tool}"
        fix = f"remove {PurePosixPath(label).parent} to rebuild it"
        return BoardRun(files, command, board_result(label, len(prepared.inputs.feeds), timing, fix, "the C++ harness"))
