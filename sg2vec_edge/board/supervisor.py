"""sg2vec-edge's board-side supervisor, run over SSH by ``profile --remote`` as
``python3 board/supervisor.py`` in the board's folder, where this package is copied.

It needs Python 3.5's standard library and nothing else (a DRIVE PX 2 has Python 3.5
and no pip), so it is written without f-strings or annotations. It reads one job, a
JSON line, on standard input, does it, and prints JSON lines on standard output: the
events of a measurement as they happen, then one result. Every time is the board's
own: ``time.monotonic()`` (CLOCK_MONOTONIC, which C++'s steady_clock also reads on
Linux) to measure, ``time.time()`` to place an external meter's log.

Nothing it starts outlives it: each child (the meter, the runtime) leads a process
group of its own, which it ends whole when the job ends, on a time limit, when it is
signalled, when its standard input reaches its end (the SSH session that started it
went away: Ctrl-C on the workstation, a closed connection), and when the workstation's
heartbeat, a line every few seconds, stops (a link that dropped without a word).
"""

import json
import os
import select
import signal
import sys
import threading
import time

if __package__ in (None, ""):  # run as a file (python3 board/supervisor.py): its folder is the package (PEP 366)
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    __package__ = os.path.basename(os.path.dirname(os.path.abspath(__file__)))

from . import children, sampling  # noqa: E402 - after the package is found
from .facts import host_facts  # noqa: E402

SCHEMA = "sg2vec-edge.board/1"
STOP_GRACE_S = 2.0  # a meter or runtime asked to stop is killed after this long


def emit(record):
    sys.stdout.write(json.dumps(record) + "\n")
    sys.stdout.flush()


# The workstation writes a line every few seconds while it waits (a heartbeat): the job
# says how long without one means the connection is gone (a pulled cable sends no end
# of file).
LIFELINE = {"s": 20.0}


def end_children():
    for group in list(children.GROUPS):
        try:
            os.killpg(group, signal.SIGKILL)
        except OSError:
            pass  # ended already


def end_group(*_):
    """Kill every process this started, and this one: the job was abandoned."""
    end_children()  # at once: the reaper, told nothing, ends these groups again (they are gone)
    os.killpg(os.getpgrp(), signal.SIGKILL)


def finish():
    """End what is left of the children's groups (they have ended or been stopped) and exit 0."""
    end_children()
    children.done_reaping()
    os._exit(0)


# Set once the job is done and its children ended: from then on, only the result is left to give.
DONE = threading.Event()


def watch_input():
    """The workstation keeps this standard input open, and writes to it, while it wants the job done."""
    while True:
        try:
            if not select.select([0], [], [], LIFELINE["s"])[0] or not os.read(0, 4096):
                break
        except OSError:
            break
    if not DONE.is_set():
        end_group()


class Failed(Exception):
    """A job that cannot be done: its one line goes back to the workstation."""


def on_board(exc, why=""):
    """A child's failure (children.CannotRun, children.PastLimit) as the board's one line."""
    if isinstance(exc, children.CannotRun):
        return Failed(
            "cannot run {} on the board ({}): install it there, or give its folder with --remote-env PATH=...".format(
                exc.command[0], exc.reason
            )
        )
    return Failed(
        "{} did not finish within {:g} s on the board and was stopped{}".format(
            exc.name, exc.limit_s, " ({})".format(why) if why else ""
        )
    )


def stamped(command):
    try:
        return children.Lines(command)
    except children.CannotRun as exc:
        raise on_board(exc)


def run(command, limit_s, why=""):
    """``command`` to its end within ``limit_s`` (``why`` that long): its exit status and output."""
    try:
        return children.run(command, limit_s)
    except (children.CannotRun, children.PastLimit) as exc:
        raise on_board(exc, why)


def window(sleep_s):
    start, start_monotonic = time.time(), time.monotonic()
    time.sleep(sleep_s)
    return {"start": start, "end": time.time(), "start_monotonic": start_monotonic, "end_monotonic": time.monotonic()}


def start_meter(meter):
    """The meter (a command, or files polled), once it has given its first line (so
    that one that prints nothing fails before the idle window)."""
    try:
        return sampling.start(meter, STOP_GRACE_S)
    except children.CannotRun as exc:
        raise on_board(exc)
    except sampling.Silent as exc:
        if exc.status is not None:
            raise Failed(
                "{} exited at once on the board (status {}) without a line: check that it runs there".format(
                    exc.command[0], exc.status
                )
            )
        raise Failed("{} on the board: check that it runs there".format(exc))


def read_log(path, ended_wall, grace_s):
    """An external meter's log on the board, once written past the run (or after ``grace_s``)."""
    deadline = time.monotonic() + grace_s
    while time.monotonic() < deadline:
        try:
            if os.stat(path).st_mtime > ended_wall:
                break
        except OSError:
            pass
        time.sleep(0.05)
    try:
        with open(path, "rb") as handle:
            return children.decoded(handle.read())
    except OSError as exc:
        raise Failed(
            "cannot read the meter log {} on the board ({}): start the external meter's logging there first".format(
                path, exc.strerror
            )
        )


def measure(job):
    """A profile's windows on the board: the meter started, the idle window, the
    runtime's run (its own warm-up and timed run), the meter stopped."""
    meter = job.get("meter") or {}
    lines = start_meter(meter) if meter.get("command") or meter.get("poll") else None
    try:
        emit({"schema": SCHEMA, "event": "idle"})
        idle = window(job["idle_s"])
        for name in job.get("files", []):  # what the run writes: never an earlier run's
            if os.path.isfile(name):
                os.remove(name)
        emit({"schema": SCHEMA, "event": "run"})
        if job.get("stamped"):
            started_wall = time.time()
            child = stamped(job["command"])
            try:
                returncode = child.wait(job["limit_s"])
            except children.PastLimit as exc:
                raise on_board(exc, job.get("limit_why", ""))
            ran = {"returncode": returncode, "lines": child.lines, "started": child.started, "ended": child.ended}
            ran["started_wall"] = started_wall
        else:
            ran = run(job["command"], job["limit_s"], job.get("limit_why", ""))
        ended_wall = time.time()
        result = {"schema": SCHEMA, "windows": {"idle": idle}, "child": ran}
        if lines:
            result["meter"] = sampling.stop(lines, meter, ran["ended"], STOP_GRACE_S)
            lines = None
        if meter.get("log"):
            result["meter"] = {"log": read_log(meter["log"], ended_wall, meter["grace_s"])}
        result["files"] = {}
        for name in job.get("files", []):
            if os.path.isfile(name):
                with open(name, "rb") as handle:
                    result["files"][name] = children.decoded(handle.read())
        return result
    finally:
        if lines:
            lines.stop(STOP_GRACE_S)


def probe(job):
    """The meter's command's first line; or, for a meter's log, that its folder is there."""
    meter = job["meter"]
    if meter.get("log"):
        folder = os.path.dirname(os.path.abspath(meter["log"]))
        if not os.path.isdir(folder):
            raise Failed("the folder of the meter log {} does not exist on the board".format(meter["log"]))
        return {"schema": SCHEMA, "lines": []}
    lines = start_meter(meter)
    lines.stop(STOP_GRACE_S)
    return {"schema": SCHEMA, "lines": lines.lines}


def execute(job):
    return dict(run(job["command"], job["limit_s"]), schema=SCHEMA)


def facts(job):
    """What the profile's ``host`` says of the board."""
    return dict(host_facts(), schema=SCHEMA)


JOBS = {"measure": measure, "probe": probe, "exec": execute, "facts": facts}


def main():
    if os.getpgrp() != os.getpid():
        try:
            os.setpgid(0, 0)
        except OSError:
            pass  # a session leader already leads its group (sshd starts each command in a session)
    for number in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT):
        signal.signal(number, end_group)
    signal.signal(signal.SIGPIPE, end_group)  # the workstation went away while this wrote
    children.start_reaper()  # should this be killed (out of memory), what it started goes with it
    line = sys.stdin.buffer.readline()
    try:
        job = json.loads(children.decoded(line))
        LIFELINE["s"] = float(job.get("lifeline_s", LIFELINE["s"]))
    except (ValueError, AttributeError, TypeError):
        job = None
    watcher = threading.Thread(target=watch_input)
    watcher.daemon = True
    watcher.start()
    try:
        result = JOBS[job["do"]](job)
    except Failed as exc:
        result = {"schema": SCHEMA, "error": str(exc)}
    except (ValueError, KeyError, TypeError) as exc:
        why = "{}: {}".format(type(exc).__name__, exc)
        result = {"schema": SCHEMA, "error": "a job this supervisor does not understand ({})".format(why)}
    DONE.set()
    emit(result)
    finish()


if __name__ == "__main__":
    main()
