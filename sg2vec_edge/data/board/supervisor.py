"""sg2vec-edge's board-side supervisor, run over SSH by ``profile --remote``.

It needs Python 3.5's standard library and nothing else (a DRIVE PX 2 has Python 3.5
and no pip), so it is written without f-strings or annotations. It reads one job, a
JSON line, on standard input, does it, and prints JSON lines on standard output: the
events of a measurement as they happen, then one result. Every time is the board's
own: ``time.monotonic()`` (CLOCK_MONOTONIC, which C++'s steady_clock also reads on
Linux) to measure, ``time.time()`` to place an external meter's log.

Nothing it starts outlives it: it leads a process group holding every child (the
meter, the runtime), and ends that whole group when the job ends, when it is
signalled, and when its standard input reaches its end, which is when the SSH session
that started it goes away (Ctrl-C on the workstation, a dropped connection).
"""

import json
import os
import pty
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


def end_group(*_):
    """Kill every process of this group, this one with them: the job was abandoned."""
    os.killpg(os.getpgrp(), signal.SIGKILL)


def finish():
    """End what is left of this group (its children have ended or been stopped) and exit 0."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    os.killpg(os.getpgrp(), signal.SIGTERM)
    os._exit(0)


# Set once the job is done and its children ended: from then on, only the result is left to give.
DONE = threading.Event()


def watch_input():
    """The workstation keeps this standard input open while it wants the job done."""
    while True:
        try:
            if not os.read(0, 4096):
                break
        except OSError:
            break
    if not DONE.is_set():
        end_group()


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
            self.process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=writer, stderr=writer)
        except OSError as exc:
            os.close(reader)
            raise Failed("cannot run {} on the board: {}".format(command[0], exc.strerror or exc))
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

    def wait(self, limit_s):
        try:
            returncode = self.process.wait(timeout=limit_s)
        except subprocess.TimeoutExpired:
            self.stop()
            raise Failed(
                "{} did not finish within {:g} s on the board and was stopped".format(
                    os.path.basename(self.command[0]), limit_s
                )
            )
        self.ended = time.monotonic()
        self.thread.join(5)
        return returncode

    def stop(self):
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.ended = time.monotonic()
        self.thread.join(5)


def run(command, limit_s):
    """``command`` to its end within ``limit_s``: its exit status and output."""
    started = time.monotonic()
    try:
        process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    except OSError as exc:
        raise Failed("cannot run {} on the board: {}".format(command[0], exc.strerror or exc))
    try:
        stdout, stderr = process.communicate(timeout=limit_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.communicate()
        raise Failed(
            "{} did not finish within {:g} s on the board and was stopped".format(os.path.basename(command[0]), limit_s)
        )
    return {
        "returncode": process.returncode,
        "stdout": decoded(stdout),
        "stderr": decoded(stderr),
        "started": started,
        "ended": time.monotonic(),
    }


def window(sleep_s):
    start, start_monotonic = time.time(), time.monotonic()
    time.sleep(sleep_s)
    return {"start": start, "end": time.time(), "start_monotonic": start_monotonic, "end_monotonic": time.monotonic()}


def start_meter(meter):
    """The meter's command, once it has printed its first line (so that one that
    prints nothing fails before the idle window)."""
    lines = Lines(meter["command"])
    deadline = time.monotonic() + meter["first_line_s"]
    while not lines.lines and time.monotonic() < deadline and lines.process.poll() is None:
        time.sleep(0.005)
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
    while lines.lines[-1][0] <= ended and time.monotonic() < deadline and lines.process.poll() is None:
        time.sleep(0.005)
    lines.stop()
    return {"lines": lines.lines, "returncode": lines.process.returncode}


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
        raise Failed("cannot read the meter log {} on the board: {}".format(path, exc.strerror))


def measure(job):
    """A profile's windows on the board: the meter started, the idle window, the
    runtime's run (its own warm-up and timed run), the meter stopped."""
    meter = job.get("meter") or {}
    lines = start_meter(meter) if meter.get("command") else None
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
            returncode = child.wait(job["limit_s"])
            ran = {"returncode": returncode, "lines": child.lines, "started": child.started, "ended": child.ended}
            ran["started_wall"] = started_wall
        else:
            ran = run(job["command"], job["limit_s"])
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
    """The first line of the meter's command, and its exit status if it ended."""
    lines = start_meter(job["meter"])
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
        "machine": info[4],
        "kernel": info[2],
        "os": pretty_name(read_text("/etc/os-release") or ""),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "memory_bytes": memory,
        "tegra_release": tegra.splitlines()[0] if tegra else None,
        "drive_os_release": read_text("/etc/nvidia/drive-release") or read_text("/etc/drive-release"),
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
    watcher = threading.Thread(target=watch_input)
    watcher.daemon = True
    watcher.start()
    try:
        job = json.loads(decoded(line))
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
