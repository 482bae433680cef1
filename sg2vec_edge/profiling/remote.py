"""Profiles measured on a board from the workstation (``profile --remote DEST``).

The board needs no sg2vec-edge: the package's board side (``sg2vec_edge/board/``,
copied there) has a supervisor (Python 3.5's standard library) that runs each model's
windows there, the board's meter sampling on the board's monotonic clock as the
runtime runs; the runtime is the board's own (a small ONNX Runtime runner,
``board/runner.py``, for Python 3.6+ with NumPy and ONNX Runtime; the C++ harness
built there; its trtexec). The raw data comes back, and the
workstation computes statistics, power and energy with the code of a local run, into
the same profile, with a ``remote`` block saying how it got there. Files are copied
only when the board's copy differs (by sha256).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import queue
import re
import shlex
import shutil
import signal
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Callable

import numpy as np

from .. import board as board_side
from ..board.runner import providers_missing
from ..errors import HarnessError, MeterDataError, RemoteError, TrtexecError, telling_line
from ..meters import choose
from ..meters.base import Meter, NullMeter
from ..meters.energy import Window
from ..models import registry
from ..runtimes.artifacts import read_facts
from ..util.files import file_sha256
from ..util.ssh import Connection, quoted
from .inputs import RecordedClip, model_inputs
from .runners import cpp_harness, trtexec
from .session import Measured, Prepared, artifact_path, check_windows, profile_of
from .timing import TimedRun, TimingSettings

# The board's folder, unless --remote-dir: under the remote user's cache folder.
CACHE_FOLDER = "sg2vec-edge/board"
# What a board can time (PyTorch runs only on the workstation).
BOARD_RUNTIMES = ("onnxruntime", "cpp-onnxruntime", "cpp-libtorch", "trtexec")
SUPERVISOR_PYTHON = (3, 5)  # the DRIVE PX 2's Ubuntu 16.04
RUNNER_PYTHON = (3, 6)  # JetPack 4
_ENV_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
COPY_LIMIT_S = 1800  # an artifact of a few MB over a slow link
JOB_LIMIT_S = 120  # a job that is not a measurement or a build (facts, a probe)
# A line to each supervisor this often; it gives up on this end after LIFELINE_S
# without one, as a dropped link sends no end of file.
HEARTBEAT_S, LIFELINE_S = 5.0, 20.0
BOARD_SCHEMA = "sg2vec-edge.board/1"  # what the supervisor's lines say they are

# Each file's sha256 on the board, or null: Python 3.5's standard library only.
_HASHES = """
import hashlib, json, sys
found = {}
for name in sys.argv[1:]:
    try:
        digest = hashlib.sha256()
        with open(name, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
        found[name] = digest.hexdigest()
    except (IOError, OSError):
        found[name] = None
print(json.dumps(found))
"""


def board_files() -> Path:
    return Path(board_side.__file__).parent


def parse_env(values: list[str]) -> dict[str, str]:
    """``--remote-env NAME=VALUE`` options, checked."""
    env = {}
    for value in values:
        name, sign, text = value.partition("=")
        if not sign or not _ENV_NAME.match(name):
            raise RemoteError(f"--remote-env takes NAME=VALUE, e.g. LD_LIBRARY_PATH=/usr/local/lib, not '{value}'")
        env[name] = text
    return env


@dataclass
class Board:
    """One board over one SSH connection: where its files are, with what environment
    and Python its commands run, what it is, and what was done there."""

    destination: str
    connection: Connection
    folder: str
    env: dict[str, str]
    python: str
    ssh_config: str | None = None
    host: dict = field(default_factory=dict)
    copied: dict = field(default_factory=dict)  # name -> sha256, bytes, whether this run copied it
    commands: dict = field(default_factory=dict)  # model -> the board-side command lines of its measurement
    transfer_s: float = 0.0  # copying to it, this run
    run_s: dict = field(default_factory=dict)  # model -> its measurement's time, the SSH session's whole

    def line(self, words: list[str]) -> str:
        """A shell command line that runs ``words`` in the board's folder, with ``--remote-env``."""
        env = ["env", *(f"{k}={v}" for k, v in self.env.items())] if self.env else []
        return f"cd -- {shlex.quote(self.folder)} && exec {quoted([*env, *words])}"

    def job(self, job: dict, what: str, limit_s: float, on_event: Callable[[str], None] = lambda event: None) -> dict:
        """``job`` done by the board's supervisor: its result. Its standard input stays
        open while this waits; closing it (here, or a lost connection) ends the job and
        everything it started on the board."""
        with tempfile.TemporaryFile() as stderr:
            process = self.connection.start(self.line([self.python, "board/supervisor.py"]), stderr)
            records: queue.Queue = queue.Queue()
            threading.Thread(target=_read_lines, args=(process.stdout, records), daemon=True).start()
            beating = threading.Event()
            try:
                with contextlib.suppress(BrokenPipeError):
                    process.stdin.write((json.dumps({**job, "lifeline_s": LIFELINE_S}) + "\n").encode())
                    process.stdin.flush()
                threading.Thread(target=_heartbeat, args=(process.stdin, beating), daemon=True).start()
                deadline = time.monotonic() + limit_s
                while True:
                    try:
                        raw = records.get(timeout=max(0.0, deadline - time.monotonic()))
                    except queue.Empty:
                        raise RemoteError(
                            f"{what} on {self.destination} did not finish within {limit_s:g} s and was stopped"
                        ) from None
                    if raw is None:
                        break
                    record = _record(raw)
                    if record is None:
                        continue  # not the supervisor's: a line the login shell printed
                    if "event" in record:
                        on_event(record["event"])
                    elif "error" in record:
                        raise RemoteError(f"{self.destination}: {record['error']}")
                    else:
                        return record
            finally:
                beating.set()
                with contextlib.suppress(OSError):
                    process.stdin.close()
                _end(process)
            stderr.seek(0)
            said = stderr.read().decode("utf-8", errors="replace")
        if process.returncode == 255 or self.connection.lost():
            raise RemoteError(
                f"the connection to {self.destination} was lost during {what} ({telling_line(said)}); "
                "what ran on the board was stopped with it"
            )
        hint = ": check --remote-python and --remote-env PATH" if process.returncode == 127 else ": report a bug"
        raise RemoteError(
            f"the board-side supervisor on {self.destination} ended during {what} without a result "
            f"({telling_line(said)}){hint}"
        )

    def run(self, words: list[str], what: str, limit_s: float = JOB_LIMIT_S) -> dict:
        """``words`` run to their end on the board, under the supervisor: exit status and output."""
        return self.job({"do": "exec", "command": words, "limit_s": limit_s}, what, limit_s + 30)

    def sync(self, files: dict[str, Path]) -> None:
        """``files`` (board name, relative to its folder -> local file of the same
        name) onto the board, each only where the board's copy differs."""
        started = time.monotonic()
        local = {name: file_sha256(path) for name, path in files.items()}
        done = self.connection.run(self.line([self.python, "-c", _HASHES, *sorted(files)]))
        try:
            there = json.loads(done.stdout.strip().splitlines()[-1])
        except (ValueError, IndexError):
            raise RemoteError(
                f"{self.python} on {self.destination} could not hash its files ({telling_line(done.stderr)}): "
                "check --remote-python and --remote-dir"
            ) from None
        stale = sorted(name for name in files if there.get(name) != local[name])
        if stale:
            parents = sorted({str(PurePosixPath(name).parent) for name in stale})
            self._shell(["mkdir", "-p", "--", *parents], "making its folders")
            for name in stale:  # each whole under a name of its own, then renamed into place
                self.connection.send(files[name], self.folder, name, COPY_LIMIT_S)
        for name, path in files.items():
            before = self.copied.get(name, {}).get("sha256") == local[name] and self.copied[name]["copied"]
            self.copied[name] = {"sha256": local[name], "bytes": path.stat().st_size, "copied": name in stale or before}
        self.transfer_s += time.monotonic() - started

    def _shell(self, words: list[str], what: str) -> None:
        self._shell_line(quoted(words), what)

    def _shell_line(self, line: str, what: str) -> None:
        done = self.connection.run(f"cd -- {shlex.quote(self.folder)} && {line}")
        if done.returncode != 0:
            raise RemoteError(
                f"{self.destination}: {what} in {self.folder} failed ({telling_line(done.stderr)}): give another "
                "--remote-dir"
            )

    def record(self, plan: "Plan") -> dict:
        """The ``remote`` block of ``plan``'s profile: what its model needed there (and what
        every model does: the supervisor, runner and harness sources), how it ran."""
        model = plan.prepared.model
        needed = {*plan.files, *(name for name in self.copied if name.startswith(("board/", "cpp/")))}
        return {
            "destination": self.destination,
            "ssh_config": self.ssh_config,
            "folder": self.folder,
            "python": self.python,
            "env": dict(self.env),
            "copied": {name: self.copied[name] for name in sorted(needed)},
            "commands": self.commands[model],
            "transfer_s": self.transfer_s,
            "run_s": self.run_s[model],
        }


def _heartbeat(stdin, stop: threading.Event) -> None:
    """A line to the supervisor every HEARTBEAT_S: its sign that this end is still there."""
    while not stop.wait(HEARTBEAT_S):
        try:
            stdin.write(b"\n")
            stdin.flush()
        except (OSError, ValueError):  # the session ended, or its pipe was closed here
            return


def _read_lines(stream, records: queue.Queue) -> None:
    for raw in stream:
        records.put(raw)
    records.put(None)


def _record(raw: bytes) -> dict | None:
    try:
        record = json.loads(raw.decode("utf-8", errors="replace"))
    except ValueError:
        return None
    return record if isinstance(record, dict) and record.get("schema") == BOARD_SCHEMA else None


def _end(process) -> None:
    """The local ssh of a job ended (its session on the board goes with it)."""
    if process.poll() is None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(process.pid, 9)
    process.wait()


def _version(text: str) -> tuple[int, ...] | None:
    found = re.fullmatch(r"(\d+)\.(\d+)\.(\d+)\S*", text.strip())
    return tuple(int(v) for v in found.groups()) if found else None


# What the first command on a board prints, each line marked so that what its login
# shell prints too is left aside: its login folder, its cache folder, its Python's version.
_MARK = "sg2vec-edge:"
_WHERE = f'printf "{_MARK}%s\\n" "$PWD" "${{XDG_CACHE_HOME:-$HOME/.cache}}"'
_VERSION = f'printf "{_MARK}"; exec "$@" -c "import sys; print(sys.version.split()[0])"'


def _marked(done, count: int, destination: str) -> list[str]:
    """The ``count`` marked lines of what a first command printed."""
    marked = [line[len(_MARK) :] for line in done.stdout.splitlines() if line.startswith(_MARK)]
    if len(marked) != count:
        raise RemoteError(
            f"{destination} did not run a POSIX shell command ({telling_line(done.stderr)}): check its login shell"
        )
    return marked


def _on_board_path(path: str, login: str) -> str:
    """``path`` as the board's commands see it from its folder: relative ones (``venv/bin/python3``,
    ``~/x``) taken from the login folder, as a user typing them there means them."""
    if path.startswith("~/"):
        return f"{login}/{path[2:]}"
    if "/" in path and not path.startswith("/"):
        return f"{login}/{path}"
    return path


def open_board(connection: Connection, route: "Route", progress) -> Board:
    """Connect, find the board's folder and Python, put the supervisor there and read
    what the board is."""
    destination, env = connection.destination, route.env
    try:
        progress(f"{destination}: connecting over SSH")
        connection.open()
        where = _marked(connection.run(f"sh -c {shlex.quote(_WHERE)}"), 2, destination)
        login, cache = where
        python = _on_board_path(route.python, login)
        env_words = ["env", *(f"{k}={v}" for k, v in env.items())]
        done = connection.run(f"sh -c {shlex.quote(_VERSION)} sh {quoted([*env_words, python])}")
        (said,) = _marked(done, 1, destination)
        version = _version(said)
        if version is None:
            raise RemoteError(
                f"{destination} has no Python '{route.python}' ({telling_line(done.stderr)}): install python3 on the "
                "board (apt-get install python3), or name its Python with --remote-python"
            )
        if version[:2] < SUPERVISOR_PYTHON:
            raise RemoteError(
                f"{route.python} on {destination} is Python {said}: the board side needs Python 3.5 or later; "
                "name another with --remote-python"
            )
        wanted = _on_board_path(route.folder, login) if route.folder else f"{cache}/{CACHE_FOLDER}"
        made = connection.run(f"mkdir -p -- {shlex.quote(wanted)} && cd -- {shlex.quote(wanted)} && pwd -P")
        if made.returncode != 0 or not made.stdout.strip():
            raise RemoteError(
                f"{destination}: cannot make the folder {wanted} ({telling_line(made.stderr)}): give another --remote-dir"
            )
        folder = made.stdout.strip().splitlines()[-1]
        board = Board(destination, connection, folder, env, python, str(route.ssh_config) if route.ssh_config else None)
        board.sync({f"board/{name}": board_files() / name for name in board_side.SUPERVISOR})
        board.host = _host(board.job({"do": "facts"}, "reading what the board is", JOB_LIMIT_S), said)
        return board
    except BaseException:
        connection.close()
        raise


def _host(facts: dict, python: str) -> dict:
    """The profile's ``host`` of a board: what its supervisor read (each fact may be missing)."""
    host = {k: v for k, v in facts.items() if k != "schema"}
    host["versions"] = {"python": python}
    return host


def meter_reason(board: Board, meter: Meter) -> str | None:
    """Why ``meter`` cannot sample on ``board`` (None: it can): it must be one that
    runs there, and its first line must say what it samples."""
    if isinstance(meter, NullMeter):
        return None
    sampled = meter.on_board()
    if sampled is None:
        return f"it samples only on the machine that runs sg2vec-edge, not on {board.destination}"
    if sampled.get("log") and not sampled["log"].startswith("/"):
        return f"give the log's path on {board.destination} from its root, not '{sampled['log']}'"
    try:
        probe = board.job(
            {"do": "probe", "meter": sampled}, f"starting {meter.name}", sampled.get("first_line_s", 0) + JOB_LIMIT_S
        )
        if probe["lines"]:
            meter.check_first_line(probe["lines"][0][1])
    except (RemoteError, MeterDataError) as exc:
        if board.connection.lost():
            raise
        return str(exc).removeprefix(f"{board.destination}: ")
    return None


@dataclass(frozen=True)
class Plan:
    """One model's measurement on a board: the files it needs there, what runs once
    before its windows (an engine build), the command that times it, the files it
    writes, and how its result becomes a timed run."""

    prepared: Prepared
    files: dict[str, Path]
    command: list[str]
    result: Callable[[dict, dict], TimedRun]  # (the supervisor's record of the run, the files it wrote)
    before: list[str] | None = None
    stamped: bool = False  # the run's lines stamped as they come (trtexec says when its timed queries ran)
    written: tuple[str, ...] = ()


def harness_on_board(board: Board, runtime: str, progress) -> str:
    """The C++ harness for ``runtime`` built on ``board`` from the shipped sources (once
    per sources, runtime and --remote-env): its path there."""
    sources = cpp_harness.source_files()
    build = f"board/{board_side.HARNESS_BUILD}"
    board.sync({f"cpp/{p.name}": p for p in sources} | {build: board_files() / board_side.HARNESS_BUILD})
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
        cpp_harness.BUILD_LIMIT_S,
    )
    if done["returncode"] == 3:
        raise RemoteError(f"{board.destination}: {telling_line(done['stderr'])}")
    if done["returncode"] != 0:
        raise HarnessError(
            f"building the C++ harness for {runtime} on {board.destination} failed: "
            f"{telling_line(done['stderr'], cpp_harness.BUILD_FAILURE_MARKERS)}"
        )
    return done["stdout"].strip().splitlines()[-1]


def check_runner(board: Board, version: str, providers: tuple[str, ...]) -> None:
    """The board's Python runs the ONNX Runtime runner: 3.6 or later, with NumPy and ONNX
    Runtime, which has ``providers``."""
    if _version(version)[:2] < RUNNER_PYTHON:
        raise RemoteError(
            f"{board.python} on {board.destination} is Python {version}: the ONNX Runtime runner needs 3.6 or later "
            "(JetPack 4's); give --remote-python, or time the board with --runtime trtexec"
        )
    providers_there = "import json, numpy, onnxruntime; print(json.dumps(onnxruntime.get_available_providers()))"
    done = board.run([board.python, "-c", providers_there], "importing ONNX Runtime")
    if done["returncode"] != 0:
        missing = re.search(r"No module named '?([\w.]+)", done["stderr"])
        name = missing.group(1) if missing else "numpy or onnxruntime"
        raise RemoteError(
            f"{board.python} on {board.destination} cannot import {name}: install it there (pip3 install numpy "
            "onnxruntime, or NVIDIA's onnxruntime-gpu wheel for JetPack), or give --remote-python"
        )
    available = json.loads(done["stdout"].strip().splitlines()[-1])
    missing = providers_missing(providers, available, f"ONNX Runtime on {board.destination}")
    if missing:
        raise RemoteError(missing)


def plan(
    board: Board,
    model: str,
    runtime: str,
    artifacts: Path,
    timing: TimingSettings,
    folder: Path,
    recorded: RecordedClip | None,
    providers: tuple[str, ...],
    tool,
) -> Plan:
    """What measuring ``model`` on ``board`` needs, its inputs made here (as a local
    run makes them) and written into ``folder``; ``tool``: the harness's path on the
    board, or its trtexec."""
    path = artifact_path(artifacts, model, runtime)
    facts = read_facts(path, model)
    inputs = model_inputs(registry.get(model), facts, recorded)
    prepared = Prepared(model, runtime, path, facts, inputs, None)
    artifact = f"artifacts/{path.name}"
    if runtime == "trtexec":
        return _trtexec_plan(board, prepared, artifact, timing, tool)
    if runtime == "onnxruntime":
        queries = registry.get(model).queries
        start = queries.start_state(facts)
        feeds = folder / "feeds.npz"
        np.savez(
            feeds, **{f"{i}/{name}": a for i, feed in enumerate(inputs.feeds) for name, a in {**feed, **start}.items()}
        )
        runner = f"board/{board_side.RUNNER}"
        files = {runner: board_files() / board_side.RUNNER, artifact: path, f"inputs/{model}/feeds.npz": feeds}
        command = [board.python, runner, "--model", artifact, "--feeds", f"inputs/{model}/feeds.npz"]
        command += ["--carried", json.dumps(queries.carried)]
        command += ["--providers", ",".join(providers or ("CPUExecutionProvider",))]
        label = f"{board.destination}:{board.folder}/{runner}"
    else:
        cpp_harness.write_inputs(model, inputs.source, folder)
        files = {artifact: path, **{f"inputs/{model}/{p.name}": p for p in sorted(folder.iterdir())}}
        command = [tool, "--model", artifact, "--inputs", f"inputs/{model}/inputs.txt"]
        label = f"{board.destination}:{board.folder}/{tool}"

    def result(child: dict, written: dict) -> TimedRun:
        returncode = child["returncode"]
        if returncode != 0:
            killed = f" (killed by {signal.Signals(-returncode).name})" if returncode < 0 else ""
            raise HarnessError(f"{label} failed{killed}: {telling_line(child['stderr'])}")
        lifetime = (child["started"], child["ended"])
        if runtime == "onnxruntime":
            fix, name = "report a bug", "the ONNX Runtime runner"
        else:
            fix, name = f"remove {PurePosixPath(label).parent} to rebuild it", "the C++ harness"
        timed = cpp_harness.parse(
            child["stdout"], PurePosixPath(label), len(inputs.feeds), timing.min_queries, lifetime, fix, name
        )
        ran = timed.facts["harness"]
        if runtime != "onnxruntime":
            return timed
        return dataclasses.replace(timed, facts={"providers": str(ran.pop("providers")).split(","), "runner": ran})

    return Plan(prepared, files, command + cpp_harness.timing_options(timing), result)


def _trtexec_plan(board: Board, prepared: Prepared, artifact: str, timing: TimingSettings, trt) -> Plan:
    """trtexec on the board: its engine built there before the windows, then run."""
    engine, times = f"inputs/{prepared.model}/model.engine", f"inputs/{prepared.model}/times.json"

    def result(child: dict, written: dict) -> TimedRun:
        def text() -> str:
            if times not in written:
                raise TrtexecError(
                    f"trtexec wrote no timing file {times} on {board.destination}: its version may lack --exportTimes"
                )
            return written[times]

        lifetime = (child["started_wall"], child["started"], child["ended"])
        lines = [(stamp, line) for stamp, line in child["lines"]]
        return trt.result(artifact, child["returncode"], lines, lifetime, text, f"{board.destination}:{times}")

    return Plan(
        prepared,
        {artifact: prepared.path},
        trt.run_command(artifact, engine, times, timing),
        result,
        before=trt.engine_command(artifact, engine),
        stamped=True,
        written=(times,) if trt.export_times else (),
    )


def _built(board: Board, plan: Plan) -> None:
    """``plan.before`` run on the board (the folder of what it writes made first)."""
    board._shell(["mkdir", "-p", f"inputs/{plan.prepared.model}"], "making the engine's folder")
    done = board.run(plan.before, f"building an engine of {plan.prepared.model}", trtexec.BUILD_LIMIT_S)
    if done["returncode"] != 0:
        what = f"build an engine from {plan.prepared.path.name} on {board.destination}"
        raise trtexec.failure_of(done["returncode"], what, done["stdout"] + done["stderr"])


def trtexec_on_board(board: Board, path: Path | None, fp16: bool) -> trtexec.Trtexec:
    """The board's trtexec: ``--trtexec PATH`` there, else on its PATH, else where JetPack installs it."""
    where = [shlex.quote(str(path))] if path else ['"$(command -v trtexec)"', *map(shlex.quote, trtexec.DEFAULT_PATHS)]
    found = board.run(
        ["sh", "-c", " ".join(f"[ -x {w} ] && echo {w} && exit 0;" for w in where) + " exit 1"], "finding trtexec"
    )
    if found["returncode"] != 0:
        place = str(path) if path else f"on its PATH nor at {', '.join(trtexec.DEFAULT_PATHS)}"
        raise TrtexecError(
            f"{board.destination} has no trtexec {place}: it ships with TensorRT on JetPack and DRIVE OS; give its "
            "path there with --trtexec, or its folder in --remote-env PATH=..."
        )
    program = found["stdout"].strip().splitlines()[-1]
    helped = board.run([program, "--help"], "asking trtexec what it can do", trtexec.HELP_LIMIT_S)
    return trtexec.driven(PurePosixPath(program), helped["stdout"] + helped["stderr"], fp16)


def measure(board: Board, plan: Plan, meter: Meter, timing: TimingSettings, progress) -> Measured:
    """``plan``'s windows on the board: the meter, the idle window, the timed run."""
    model, runtime = plan.prepared.model, plan.prepared.runtime
    limit, why = timing.child_limit
    job = {"do": "measure", "idle_s": timing.idle_s, "command": plan.command, "limit_s": limit, "limit_why": why}
    job.update(stamped=plan.stamped, files=list(plan.written))
    sampled = meter.on_board()
    if sampled:
        job["meter"] = sampled
    events = {
        "idle": f"{board.destination}: {model}: idle window, {timing.idle_s:g} s",
        "run": f"{board.destination}: {model}: {runtime}, {timing.warmup_queries} warm-up queries, then at least "
        f"{timing.min_queries} queries and {timing.duration_s:g} s",
    }
    board.commands[model] = {"run": quoted(plan.command), "before": quoted(plan.before) if plan.before else None}
    board.commands[model]["meter"] = sampled
    started = time.monotonic()
    record = board.job(job, f"the run of {model}", timing.idle_s + limit + JOB_LIMIT_S, lambda e: progress(events[e]))
    board.run_s[model] = time.monotonic() - started
    timed = plan.result(record["child"], record["files"])
    idle = Window.from_dict("idle", record["windows"]["idle"])
    exited = (record.get("meter") or {}).get("exited")
    if exited is not None:
        last = record["meter"]["lines"][-1][1][:80] if record["meter"]["lines"] else ""
        raise MeterDataError(
            f"{meter.name} on {board.destination} exited during the windows (status {exited}; its last line: "
            f"'{last}'): check that it runs there"
        )
    samples = meter.from_board(record["meter"]) if sampled else NullMeter().stop()
    return Measured({"idle": idle, "run": timed.window}, timed, samples)


@dataclass(frozen=True)
class Route:
    """How to reach the boards: ``--remote`` (each an ssh destination), ``--ssh-config``,
    ``--remote-dir``, ``--remote-env``, ``--remote-python``."""

    destinations: tuple[str, ...]
    ssh_config: Path | None
    folder: str | None
    env: dict
    python: str


@dataclass(frozen=True)
class Work:
    """What every board measures, and how (the command line's, checked)."""

    target: object  # targets.Target
    names: tuple[str, ...]
    runtime: str
    providers: tuple[str, ...]
    device: str
    meter: str  # --meter
    meter_options: object  # meters.MeterOptions
    artifacts: Path
    timing: TimingSettings
    recorded: dict  # model -> RecordedClip
    trtexec: Path | None = None  # --trtexec, a path on the board
    fp16: bool = False


def _profile_board(connection: Connection, route: Route, work: Work, progress, claim, scratch: Path) -> list[dict]:
    """Every model of ``work`` measured on one board, in order: their profiles, its
    inputs made in ``scratch``. ``claim(board)`` refuses a board that another destination
    of the run also reaches."""
    board = open_board(connection, route, progress)
    claim(board)
    where = connection.destination
    meter, reason = choose(
        work.meter, work.target.power.meters, work.meter_options, work.device, lambda m: meter_reason(board, m), where
    )
    check_windows(meter, work.timing)
    if work.runtime == "onnxruntime":
        check_runner(board, board.host["versions"]["python"], work.providers)
    if work.runtime in cpp_harness.BINARIES:
        tool = harness_on_board(board, work.runtime, progress)
    elif work.runtime == "trtexec":
        tool = trtexec_on_board(board, work.trtexec, work.fp16)
    else:
        tool = None
    profiles = []
    plans = []
    for name in work.names:
        (scratch / name).mkdir()
        plans.append(
            plan(
                board, name, work.runtime, work.artifacts, work.timing, scratch / name,
                work.recorded.get(name), work.providers, tool,
            )
        )  # fmt: skip
    for each in plans:
        board.sync(each.files)
        if each.before:  # an engine built from the file just copied, outside the windows
            progress(f"{where}: building a TensorRT engine from {each.prepared.path.name} with trtexec (not timed)")
            _built(board, each)
    progress(f"{where}: {reason}")
    for each in plans:
        measured = measure(board, each, meter, work.timing, progress)
        host = dict(board.host, versions=dict(board.host["versions"], **_versions(measured.timed.facts)))
        profiles.append(profile_of(each.prepared, measured, work.target, meter, reason, work.timing, host))
    for profile, each in zip(profiles, plans):
        profile["remote"] = board.record(each)
        profile["target_label"] = f"{work.target.name} ({where})"
    return profiles


def _versions(facts: dict) -> dict:
    """The library versions a board's runtime reported of itself."""
    ran = facts.get("runner") or facts.get("harness") or {}
    versions = {ran["library"]: ran.get("library_version")} if ran.get("library") else {}
    if ran.get("numpy_version"):
        versions["numpy"] = ran["numpy_version"]
    if (facts.get("trtexec") or {}).get("version"):
        versions["tensorrt"] = facts["trtexec"]["version"]
    return versions


def _ended_as_ctrl_c():
    """SIGTERM and SIGHUP (a kill, a closed terminal) as Ctrl-C while the boards run, so that
    their sessions are ended in order; as they were afterwards (``close()``)."""
    stack = contextlib.ExitStack()
    if threading.current_thread() is not threading.main_thread():
        return stack

    def interrupt(number, frame):
        raise KeyboardInterrupt

    for number in (signal.SIGTERM, signal.SIGHUP):
        stack.callback(signal.signal, number, signal.signal(number, interrupt))
    return stack


def profile_boards(route: Route, work: Work, progress) -> list[dict]:
    """``work`` on every board of ``route`` at once, each board's models one after
    another: every profile, boards in the order given, or the first error. An error on
    one board, or Ctrl-C, ends every board's run (closing a connection ends what ran
    on that board)."""
    connections = [Connection(d, route.ssh_config) for d in route.destinations]
    results: dict[int, list] = {}
    errors: list[BaseException] = []
    lock = threading.Lock()
    claimed: dict[tuple, str] = {}

    def claim(board: Board) -> None:
        """One board's folder under two names would be measured twice at once, each run the other's load."""
        key = (board.host.get("machine_id") or board.host.get("hostname"), board.folder)
        with lock:
            other = claimed.setdefault(key, board.destination)
        if other != board.destination:
            raise RemoteError(
                f"{other} and {board.destination} are one board (machine id {key[0]}, folder {key[1]}): give it once"
            )

    def close_all() -> None:
        for connection in connections:
            connection.close()

    def work_on(index: int) -> None:
        try:
            scratch = Path(folder) / str(index)
            scratch.mkdir()
            results[index] = _profile_board(connections[index], route, work, progress, claim, scratch)
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread
            with lock:
                errors.append(exc)
            close_all()

    threads = [threading.Thread(target=work_on, args=(i,), daemon=True) for i in range(len(connections))]
    ended = _ended_as_ctrl_c()
    # The inputs made here, in a folder this thread removes whatever happens to the boards' threads.
    folder = tempfile.mkdtemp(prefix="sg2vec-edge-board-")
    try:
        for thread in threads:
            thread.start()
        for thread in threads:
            while thread.is_alive():
                thread.join(0.1)  # a join with a timeout lets Ctrl-C reach this thread
    except BaseException:
        close_all()
        for thread in threads:
            thread.join(timeout=30)  # their sessions ended: they end at once (and are daemons if not)
        raise
    finally:
        close_all()
        ended.close()
        shutil.rmtree(folder, ignore_errors=True)
    if errors:
        raise errors[0]
    return [profile for i in range(len(connections)) for profile in results[i]]
