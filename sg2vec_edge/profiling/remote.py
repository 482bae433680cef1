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

from .. import board as board_side
from ..errors import MeterDataError, RemoteError, telling_line
from ..meters import MeterOptions, choose
from ..meters.base import Meter, NullMeter
from ..meters.energy import Window
from ..models import registry
from ..runtimes.artifacts import read_facts
from ..targets import Target
from ..util.files import file_sha256
from ..util.ssh import Connection, quoted
from ..util.versions import parse_version
from .inputs import model_inputs
from .runners import RUNTIMES
from .runners.plan import BoardRun
from .session import Measured, Prepared, artifact_path, check_windows, profile_of
from .timing import TimingSettings

# The board's folder, unless --remote-dir: under the remote user's cache folder.
CACHE_FOLDER = "sg2vec-edge/board"
SUPERVISOR_PYTHON = (3, 5)  # the DRIVE PX 2's Ubuntu 16.04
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
            self.shell(["mkdir", "-p", "--", *parents], "making its folders")
            for name in stale:  # each whole under a name of its own, then renamed into place
                self.connection.send(files[name], self.folder, name, COPY_LIMIT_S)
        for name, path in files.items():
            before = self.copied.get(name, {}).get("sha256") == local[name] and self.copied[name]["copied"]
            self.copied[name] = {"sha256": local[name], "bytes": path.stat().st_size, "copied": name in stale or before}
        self.transfer_s += time.monotonic() - started

    def shell(self, words: list[str], what: str) -> None:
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
        needed = {*plan.run.files, *(name for name in self.copied if name.startswith(("board/", "cpp/")))}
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
        version = parse_version(said)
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
    """One model's measurement on a board: the model ready (its artifact, facts and
    inputs, made here as a local run makes them) and how its runtime times it there."""

    prepared: Prepared
    run: BoardRun


def plan(board: Board, model: str, work: "Work", folder: Path, tool) -> Plan:
    """What measuring ``model`` on ``board`` needs, its inputs made here (as a local
    run makes them) and written into ``folder``; ``tool``: what the runtime's
    ``ready`` gave (the harness's path on the board, its trtexec)."""
    path = artifact_path(work.artifacts, model, work.runtime)
    facts = read_facts(path, model)
    inputs = model_inputs(registry.get(model), facts, work.recorded.get(model))
    prepared = Prepared(model, work.runtime, path, facts, inputs, None)
    side = RUNTIMES[work.runtime].on_board
    return Plan(prepared, side.plan(board, prepared, f"artifacts/{path.name}", work.timing, folder, work, tool))


def measure(board: Board, plan: Plan, meter: Meter, timing: TimingSettings, progress) -> Measured:
    """``plan``'s windows on the board: the meter, the idle window, the timed run."""
    model, runtime = plan.prepared.model, plan.prepared.runtime
    limit, why = timing.child_limit
    run = plan.run
    job = {"do": "measure", "idle_s": timing.idle_s, "command": run.command, "limit_s": limit, "limit_why": why}
    job.update(stamped=run.stamped, files=list(run.written))
    sampled = meter.on_board()
    if sampled:
        job["meter"] = sampled
    events = {
        "idle": f"{board.destination}: {model}: idle window, {timing.idle_s:g} s",
        "run": f"{board.destination}: {model}: {runtime}, {timing.warmup_queries} warm-up queries, then at least "
        f"{timing.min_queries} queries and {timing.duration_s:g} s",
    }
    board.commands[model] = {"run": quoted(run.command), "before": quoted(run.before) if run.before else None}
    board.commands[model]["meter"] = sampled
    started = time.monotonic()
    record = board.job(job, f"the run of {model}", timing.idle_s + limit + JOB_LIMIT_S, lambda e: progress(events[e]))
    board.run_s[model] = time.monotonic() - started
    timed = run.result(record["child"], record["files"])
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

    target: Target
    names: tuple[str, ...]
    runtime: str
    providers: tuple[str, ...]
    device: str
    meter: str  # --meter
    meter_options: MeterOptions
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
    tool = RUNTIMES[work.runtime].on_board.ready(board, work, progress)
    plans = []
    for name in work.names:
        (scratch / name).mkdir()
        plans.append(plan(board, name, work, scratch / name, tool))
    for each in plans:
        board.sync(each.run.files)
        if each.run.build:  # an engine built from the file just copied, outside the windows
            each.run.build(progress)
    progress(f"{where}: {reason}")
    profiles = []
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
