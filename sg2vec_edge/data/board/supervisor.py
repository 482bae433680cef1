"""sg2vec-edge's board-side supervisor, run over SSH by ``profile --remote``.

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

import glob
import json
import os
import pty
import select
import signal
import subprocess
import sys
import termios
import threading
import time

SCHEMA = "sg2vec-edge.board/1"
STOP_GRACE_S = 2.0  # a meter or runtime asked to stop is killed after this long


def emit(record):
    sys.stdout.write(json.dumps(record) + "\n")
    sys.stdout.flush()


# The workstation writes a line every few seconds while it waits (a heartbeat): the job
# says how long without one means the connection is gone (a pulled cable sends no end
# of file).
LIFELINE = {"s": 20.0}
STARTED = set()  # every child's process group (each child leads one, with what it starts)


def end_children():
    for group in list(STARTED):
        try:
            os.killpg(group, signal.SIGKILL)
        except OSError:
            pass  # ended already


def end_group(*_):
    """Kill every process this started, and this one: the job was abandoned."""
    end_children()
    os.killpg(os.getpgrp(), signal.SIGKILL)


def finish():
    """End what is left of the children's groups (they have ended or been stopped) and exit 0."""
    end_children()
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


def signal_group(process, number):
    try:
        os.killpg(process.pid, number)
    except OSError:
        pass  # ended already


def tracked(process):
    STARTED.add(process.pid)
    return process


class Failed(Exception):
    """A job that cannot be done: its one line goes back to the workstation."""


def decoded(data):
    return data.decode("utf-8", "replace")


class Lines(object):
    """A child whose output lines are stamped with the monotonic clock as they arrive,
    read through a pseudo-terminal, where C stdio writes each line as it is made."""

    def __init__(self, command):
        self.lines = []
        self.command = command
        reader, writer = pty.openpty()
        attributes = termios.tcgetattr(writer)
        attributes[1] &= ~termios.OPOST  # "\n", not "\r\n"
        termios.tcsetattr(writer, termios.TCSANOW, attributes)
        self.started = time.monotonic()
        try:
            self.process = tracked(
                subprocess.Popen(
                    command, stdin=subprocess.DEVNULL, stdout=writer, stderr=writer, start_new_session=True
                )
            )
        except OSError as exc:
            os.close(reader)
            raise Failed(cannot_run(command, exc))
        finally:
            os.close(writer)
        self.thread = threading.Thread(target=self._read, args=(reader,))
        self.thread.daemon = True
        self.thread.start()

    def _read(self, reader):
        pending = b""
        while True:
            try:
                chunk = os.read(reader, 65536)
            except OSError:  # EIO: the child closed the terminal
                break
            if not chunk:
                break
            now = time.monotonic()
            parts = (pending + chunk).split(b"\n")
            pending = parts.pop()
            self.lines.extend([now, decoded(line).rstrip("\r")] for line in parts)
        if pending:
            self.lines.append([time.monotonic(), decoded(pending)])
        os.close(reader)

    def wait(self, limit_s, why=""):
        try:
            returncode = self.process.wait(timeout=limit_s)
        except subprocess.TimeoutExpired:
            self.stop()
            raise Failed(past_limit(self.command, limit_s, why))
        self.ended = time.monotonic()
        self.thread.join(5)
        return returncode

    def alive(self):
        return self.process.poll() is None

    def stop(self):
        """The child's whole group: SIGTERM, then SIGKILL after STOP_GRACE_S."""
        if self.process.poll() is None:
            signal_group(self.process, signal.SIGTERM)
            try:
                self.process.wait(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                pass
        signal_group(self.process, signal.SIGKILL)
        self.process.wait()
        self.ended = time.monotonic()
        self.thread.join(5)


class Poll(object):
    """Files read every ``interval_s`` (sysfs power monitors), each reading a line: the
    files' texts as JSON (null where unreadable), stamped with the monotonic clock."""

    def __init__(self, spec):
        self.lines = []
        self.root, self.interval_s = spec["root"], spec["interval_s"]
        self.files = sorted(set(f for p in spec["files"] for f in glob.glob(os.path.join(self.root, p))))
        self.stopped = threading.Event()
        self.read()
        self.thread = threading.Thread(target=self._loop)
        self.thread.daemon = True
        self.thread.start()

    def read(self):
        texts = dict((os.path.relpath(f, self.root), read_text(f)) for f in self.files)
        self.lines.append([time.monotonic(), json.dumps(texts, sort_keys=True)])

    def _loop(self):
        while not self.stopped.wait(self.interval_s):
            self.read()

    def alive(self):
        return not self.stopped.is_set()

    def stop(self):
        self.stopped.set()
        self.thread.join(5)
        self.read()  # a reading at the very end, so the last window is covered


def run(command, limit_s, why=""):
    """``command`` to its end within ``limit_s`` (``why`` that long): its exit status and output."""
    started = time.monotonic()
    try:
        process = tracked(
            subprocess.Popen(
                command,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                start_new_session=True,
            )
        )
    except OSError as exc:
        raise Failed(cannot_run(command, exc))
    try:
        stdout, stderr = process.communicate(timeout=limit_s)
    except subprocess.TimeoutExpired:
        signal_group(process, signal.SIGKILL)  # its children too, which would hold its pipes open
        process.communicate()
        raise Failed(past_limit(command, limit_s, why))
    return {
        "returncode": process.returncode,
        "stdout": decoded(stdout),
        "stderr": decoded(stderr),
        "started": started,
        "ended": time.monotonic(),
    }


def cannot_run(command, exc):
    return "cannot run {} on the board ({}): install it there, or give its folder with --remote-env PATH=...".format(
        command[0], exc.strerror or exc
    )


def past_limit(command, limit_s, why):
    return "{} did not finish within {:g} s on the board and was stopped{}".format(
        os.path.basename(command[0]), limit_s, " ({})".format(why) if why else ""
    )


def window(sleep_s):
    start, start_monotonic = time.time(), time.monotonic()
    time.sleep(sleep_s)
    return {"start": start, "end": time.time(), "start_monotonic": start_monotonic, "end_monotonic": time.monotonic()}


def start_meter(meter):
    """The meter (a command, or files polled), once it has given its first line (so
    that one that prints nothing fails before the idle window)."""
    lines = Poll(meter["poll"]) if meter.get("poll") else Lines(meter["command"])
    deadline = time.monotonic() + meter["first_line_s"]
    while not lines.lines and time.monotonic() < deadline and lines.alive():
        time.sleep(0.005)
    if not lines.lines and not lines.alive():
        raise Failed(
            "{} exited at once on the board (status {}) without a line: check that it runs there".format(
                meter["command"][0], lines.process.returncode
            )
        )
    if not lines.lines:
        lines.stop()
        raise Failed(
            "{} printed nothing in {:.1f} s on the board: check that it runs there".format(
                meter["command"][0], meter["first_line_s"]
            )
        )
    return lines


def stop_meter(lines, meter, ended):
    """Wait for a line past ``ended`` (so the run window is covered), then stop it."""
    deadline = time.monotonic() + meter["tail_s"]
    while lines.lines[-1][0] <= ended and time.monotonic() < deadline and lines.alive():
        time.sleep(0.005)
    exited = None if lines.alive() else lines.process.returncode  # it ended by itself, before being stopped
    lines.stop()
    return {"lines": lines.lines, "exited": exited}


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
            return decoded(handle.read())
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
            child = Lines(job["command"])
            returncode = child.wait(job["limit_s"], job.get("limit_why", ""))
            ran = {"returncode": returncode, "lines": child.lines, "started": child.started, "ended": child.ended}
            ran["started_wall"] = started_wall
        else:
            ran = run(job["command"], job["limit_s"], job.get("limit_why", ""))
        ended_wall = time.time()
        result = {"schema": SCHEMA, "windows": {"idle": idle}, "child": ran}
        if lines:
            result["meter"] = stop_meter(lines, meter, ran["ended"])
            lines = None
        if meter.get("log"):
            result["meter"] = {"log": read_log(meter["log"], ended_wall, meter["grace_s"])}
        result["files"] = {}
        for name in job.get("files", []):
            if os.path.isfile(name):
                with open(name, "rb") as handle:
                    result["files"][name] = decoded(handle.read())
        return result
    finally:
        if lines:
            lines.stop()


def probe(job):
    """The meter's command's first line; or, for a meter's log, that its folder is there."""
    meter = job["meter"]
    if meter.get("log"):
        folder = os.path.dirname(os.path.abspath(meter["log"]))
        if not os.path.isdir(folder):
            raise Failed("the folder of the meter log {} does not exist on the board".format(meter["log"]))
        return {"schema": SCHEMA, "lines": []}
    lines = start_meter(meter)
    lines.stop()
    return {"schema": SCHEMA, "lines": lines.lines}


def execute(job):
    return dict(run(job["command"], job["limit_s"]), schema=SCHEMA)


def read_text(path):
    try:
        with open(path) as handle:
            return handle.read().strip()
    except (OSError, UnicodeDecodeError):
        return None


def command_output(command):
    try:
        done = run(command, 10)
    except Failed:
        return None
    return (done["stdout"] + done["stderr"]).strip() if done["returncode"] == 0 else None


def pretty_name(os_release):
    for line in os_release.splitlines():
        if line.startswith("PRETTY_NAME="):
            return line.split("=", 1)[1].strip().strip('"')
    return None


def facts(job):
    """What the profile's ``host`` says of the board; each fact None where unreadable."""
    info = os.uname()
    cpu = None
    for line in (read_text("/proc/cpuinfo") or "").splitlines():
        if line.lower().startswith(("model name", "hardware", "cpu model")):
            cpu = line.split(":", 1)[1].strip()
            break
    memory = None
    for line in (read_text("/proc/meminfo") or "").splitlines():
        if line.startswith("MemTotal:"):
            memory = int(line.split()[1]) * 1024
    clocks = {}
    root = "/sys/devices/system/cpu"
    for name in sorted(os.listdir(root)) if os.path.isdir(root) else []:
        value = read_text(os.path.join(root, name, "cpufreq", "scaling_cur_freq"))
        if name.startswith("cpu") and value:
            clocks[name + "_khz"] = value
    tegra = read_text("/etc/nv_tegra_release")
    return {
        "schema": SCHEMA,
        "hostname": info[1],
        "machine_id": read_text("/etc/machine-id"),
        "machine": info[4],
        "kernel": info[2],
        "os": pretty_name(read_text("/etc/os-release") or ""),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "memory_bytes": memory,
        "tegra_release": tegra.splitlines()[0] if tegra else None,
        "cpu_governor": read_text(os.path.join(root, "cpu0", "cpufreq", "scaling_governor")),
        "cpu_clocks": clocks or None,
        "nvpmodel": command_output(["nvpmodel", "-q"]),
        "python": sys.version.split()[0],
    }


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
    line = sys.stdin.buffer.readline()
    try:
        job = json.loads(decoded(line))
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
