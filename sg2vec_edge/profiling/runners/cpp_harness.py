"""The C++ SingleStream harness (``sg2vec_edge/data/cpp``, linked from ``export/cpp``)
as a profiling runtime: built on first use into a cache keyed by its sources and
the library it links, fed an inputs file, run as a child process while the meter
samples, and its JSON checked before any number of it is used."""

from __future__ import annotations

import glob
import hashlib
import json
import os
import shutil
import signal
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Callable

import numpy as np

from ... import board as board_side
from ...data import bundled
from ...errors import HarnessError, RemoteError, telling_line
from ...meters.energy import Window
from ...models import registry
from ...util import children
from ...util.files import cannot, file_sha256
from ...util.typed import is_number
from ..timing import Measurement, TimedRun, TimingSettings
from .plan import Board, BoardRun

HARNESS_SCHEMA = "sg2vec-edge.harness/1"
INPUTS_HEADER = "sg2vec-edge-inputs 1"
BINARIES = {"cpp-onnxruntime": "harness_onnxruntime", "cpp-libtorch": "harness_libtorch"}
HEADER = "onnxruntime_cxx_api.h"
# What a failed build's output names first: a missing header, a CMake error (with its message line).
BUILD_FAILURE_MARKERS = ("fatal error:", "CMake Error", "error:", "No such file")
TOOL_LIMIT_S = 60
# The harness builds in about 30 s here (2 cores) and in minutes on a Jetson Nano; a
# configure, fetch or build still running after this long has hung.
BUILD_LIMIT_S = 1800
BUILD_LIMIT = "the most a step of the harness's build is given; it takes minutes on a Jetson Nano"


def cache_root() -> Path:
    """``$SG2VEC_EDGE_CACHE``, else ``$XDG_CACHE_HOME/sg2vec-edge`` (``~/.cache``)."""
    if os.environ.get("SG2VEC_EDGE_CACHE"):
        return Path(os.environ["SG2VEC_EDGE_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "sg2vec-edge"


def sources() -> Path:
    return Path(str(bundled("cpp")))


def source_files() -> list[Path]:
    """What the harness is built from (the fetch script is not)."""
    return sorted(p for p in sources().iterdir() if p.suffix in (".hpp", ".cpp") or p.name == "CMakeLists.txt")


def _first_line(command: list[str]) -> str:
    done = children.run(command, TOOL_LIMIT_S, "the most a --version is given", HarnessError)
    return (done.stdout or done.stderr).strip().splitlines()[0] if done.returncode == 0 else ""


def _tools() -> dict:
    """cmake and the C++ compiler, or one line saying which is missing."""
    compiler = os.environ.get("CXX") or shutil.which("c++") or shutil.which("g++") or shutil.which("clang++")
    missing = [name for name, found in (("cmake", shutil.which("cmake")), ("a C++17 compiler", compiler)) if not found]
    if missing:
        raise HarnessError(
            f"the C++ harness needs {' and '.join(missing)}, which this machine lacks: install them "
            "(Debian, Ubuntu, JetPack: apt-get install cmake g++)"
        )
    return {"cmake": _first_line(["cmake", "--version"]), "compiler": _first_line([compiler, "--version"])}


def _onnxruntime_headers(progress: Callable[[str], None]) -> Path:
    """ONNX Runtime's C++ headers: ``$ONNXRUNTIME_ROOT``, the system's, or Debian's
    libonnxruntime-dev fetched into the cache (the pip wheel ships none)."""
    root = os.environ.get("ONNXRUNTIME_ROOT")
    if root:
        for folder in (Path(root) / "include", Path(root) / "include" / "onnxruntime"):
            if (folder / HEADER).is_file():
                return folder
        raise HarnessError(f"ONNXRUNTIME_ROOT={root} has no include/{HEADER}: point it at an ONNX Runtime release")
    fetched = cache_root() / "onnxruntime-headers" / "include"
    for folder in (Path("/usr/include/onnxruntime"), Path("/usr/local/include/onnxruntime"), fetched):
        if (folder / HEADER).is_file():
            return folder
    if not (shutil.which("apt-get") and shutil.which("dpkg-deb")):
        raise HarnessError(
            f"ONNX Runtime's C++ headers ({HEADER}) are not on this machine: set ONNXRUNTIME_ROOT to an "
            "unpacked ONNX Runtime release (github.com/microsoft/onnxruntime/releases) with include/"
        )
    progress(f"fetching ONNX Runtime's C++ headers (Debian's libonnxruntime-dev) into {fetched.parent}")
    done = children.run(
        ["bash", str(sources() / "fetch-onnxruntime-headers.sh"), str(fetched.parent)],
        BUILD_LIMIT_S,
        BUILD_LIMIT,
        HarnessError,
    )
    if done.returncode != 0 or not (fetched / HEADER).is_file():
        reason = telling_line(done.stderr)
        raise HarnessError(
            f"cannot fetch ONNX Runtime's C++ headers from Debian ({reason}): set ONNXRUNTIME_ROOT to an "
            "unpacked ONNX Runtime release with include/"
        )
    return fetched


def _onnxruntime_library() -> Path:
    """The library Python's ONNX Runtime loads (so both harnesses time one build of
    it), or ``$ONNXRUNTIME_ROOT/lib``'s."""
    import onnxruntime

    root = os.environ.get("ONNXRUNTIME_ROOT")
    pattern = (
        os.path.join(root, "lib", "libonnxruntime.so*")
        if root and os.path.isdir(os.path.join(root, "lib"))
        else os.path.join(os.path.dirname(onnxruntime.__file__), "capi", "libonnxruntime.so.*")
    )
    found = sorted(p for p in glob.glob(pattern) if not os.path.islink(p))
    if not found:
        raise HarnessError(f"no ONNX Runtime library matches {pattern}: reinstall onnxruntime or set ONNXRUNTIME_ROOT")
    return Path(found[-1]).resolve()


def _configuration(runtime: str, progress: Callable[[str], None]) -> tuple[list[str], dict]:
    """CMake options for ``runtime`` and what they link (part of the cache key)."""
    if runtime == "cpp-onnxruntime":
        headers, library = _onnxruntime_headers(progress), _onnxruntime_library()
        options = [f"-DONNXRUNTIME_INCLUDE_DIR={headers}", f"-DONNXRUNTIME_LIBRARY={library}"]
        digest = hashlib.sha256((headers / "onnxruntime_c_api.h").read_bytes()).hexdigest()
        return options, {"library": str(library), "library_bytes": library.stat().st_size, "headers": digest}
    prefix = os.environ.get("LIBTORCH")
    if not prefix:
        try:
            import torch.utils

            prefix = torch.utils.cmake_prefix_path
        except ModuleNotFoundError:
            raise HarnessError(
                "cpp-libtorch needs LibTorch: install torch in this environment or set LIBTORCH to an unpacked "
                "libtorch folder (its share/cmake)"
            ) from None
    # torch.utils.cmake_prefix_path holds Torch/; an unpacked libtorch, share/cmake/Torch/.
    configs = [Path(prefix, *sub, "Torch", "TorchConfigVersion.cmake") for sub in ((), ("share", "cmake"))]
    config = next((c for c in configs if c.is_file()), None)
    if not config:
        raise HarnessError(f"no LibTorch CMake config (Torch/TorchConfigVersion.cmake) under {prefix}: set LIBTORCH")
    return [f"-DCMAKE_PREFIX_PATH={config.parent.parent}"], {"libtorch": prefix, "version_file": config.read_text()}


def build(runtime: str, progress: Callable[[str], None]) -> Path:
    """The harness binary for ``runtime``, built once per sources, library and toolchain."""
    tools = _tools()
    options, linked = _configuration(runtime, progress)
    source = sources()
    files = source_files()
    key = hashlib.sha256(
        json.dumps(
            {"runtime": runtime, "tools": tools, "linked": linked, "sources": {p.name: p.read_text() for p in files}},
            sort_keys=True,
        ).encode()
    ).hexdigest()[:16]
    folder = cache_root() / "harness" / f"{runtime}-{key}"
    binary = folder / BINARIES[runtime]
    if binary.is_file():
        return binary
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(dir=folder.parent, prefix=".build-"))
    except OSError as exc:
        raise cannot(
            "build the C++ harness in", folder.parent, exc, "set SG2VEC_EDGE_CACHE to a writable folder"
        ) from exc
    progress(f"building the C++ harness for {runtime} (once; cached in {folder})")
    library = "onnxruntime" if runtime == "cpp-onnxruntime" else "libtorch"
    log = folder.parent / f"{folder.name}.build.log"
    try:
        for command in (
            [
                "cmake",
                "-S",
                str(source),
                "-B",
                str(work),
                "-DCMAKE_BUILD_TYPE=Release",
                f"-DHARNESS={library}",
                *options,
            ],
            ["cmake", "--build", str(work), "-j", str(os.cpu_count() or 1)],
        ):
            done = children.run(command, BUILD_LIMIT_S, BUILD_LIMIT, HarnessError, merge=True)
            if done.returncode != 0:
                try:  # cmake's whole output, for the user to read; the line below says what it is about
                    log.write_text(done.stdout)
                    whole = f"cmake's output is in {log}"
                except OSError:
                    whole = "cmake's output could not be saved"
                raise HarnessError(
                    f"building the C++ harness for {runtime} failed ({whole}): "
                    f"{telling_line(done.stdout, BUILD_FAILURE_MARKERS)}"
                )
        try:
            os.rename(work, folder)
        except OSError as exc:
            if not binary.is_file():  # not another profile that built it meanwhile
                raise cannot("move the built harness into", folder, exc) from exc
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return binary


def _graph_lines(source, folder: Path) -> list[str]:
    """One clip of scene graphs: a ``clip`` line (the state resets), then per frame
    ``graph N E``, N rows of features and E ``src dst relation`` lines."""
    lines = ["clip"]
    for graph in source:
        lines.append(f"graph {graph.num_nodes} {graph.edge_index.shape[1]}")
        lines += [" ".join(repr(float(v)) for v in row) for row in graph.node_features]
        lines += [f"{s} {d} {r}" for (s, d), r in zip(graph.edge_index.T, graph.edge_type)]
    return lines


def _window_lines(source, folder: Path) -> list[str]:
    """Windows [n, 5, 64, 64] as ``window`` lines of five 8-bit PGM frames."""
    windows = np.asarray(source)
    if not (np.array_equal(windows, windows.round()) and windows.min() >= 0 and windows.max() <= 255):
        raise HarnessError("the C++ harness reads 8-bit frames: these DPM windows hold pixels outside whole 0-255")
    frames, lines = {}, []  # identical frames (stride-1 windows share four of five) are written once
    for window in windows.astype(np.uint8):
        names = []
        for frame in window:
            name = frames.setdefault(frame.tobytes(), f"frame{len(frames):05d}.pgm")
            if not (folder / name).exists():
                (folder / name).write_bytes(b"P5\n%d %d\n255\n" % frame.shape[::-1] + frame.tobytes())
            names.append(name)
        lines.append("window " + " ".join(names))
    return lines


# How each kind of query is written, by what of a clip it reads.
_WRITERS = {"graphs": _graph_lines, "images": _window_lines}


def write_inputs(model: str, source, folder: Path) -> Path:
    """The harness's inputs file (format in ``inputs.hpp``) for ``source``: sg2vec's
    scene graphs (one clip) or DPM's windows [n, 5, 64, 64] as 8-bit PGM frames."""
    path = folder / "inputs.txt"
    lines = [f"{INPUTS_HEADER} {model}"] + _WRITERS[registry.get(model).queries.part](source, folder)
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
