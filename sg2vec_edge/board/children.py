"""Other programs run as children, on a board and on the workstation alike: one way to
run them, so that every one has a time limit, is ended with its whole process group
when it passes it or on Ctrl-C, and has its output read whatever its bytes are (a
banner or a log is not always UTF-8). Python 3.5's standard library, no f-strings or
annotations: a board's copy is this file.

Each child leads a process group of its own (``start_new_session``), so that what it
starts (a shell script's children) ends with it; ``GROUPS`` holds every group started,
for a supervisor that ends them all when its job is abandoned, and a reaper ends them
if the supervisor itself is killed."""

import os
import pty
import signal
import subprocess
import sys
import termios
import threading
import time

GROUPS = set()  # the process group of every child started here (each leads its own)

# A reaper's program: the groups it is told of, each on a line, killed when its standard
# input ends without "done" (its parent was killed: nothing of the parent's ran).
REAPER = (
    "import os, signal, sys\n"
    "groups = []\n"
    "for line in sys.stdin:\n"
    "    if line.strip() == 'done':\n"
    "        sys.exit(0)\n"
    "    groups.append(int(line))\n"
    "for group in groups:\n"
    "    try:\n"
    "        os.killpg(group, signal.SIGKILL)\n"
    "    except OSError:\n"
    "        pass\n"
)
REAPERS = []


class CannotRun(Exception):
    """``command`` could not be started; ``reason``: the operating system's words."""

    def __init__(self, command, exc):
        self.command, self.reason = command, exc.strerror or str(exc)
        Exception.__init__(self, "cannot run {}: {}".format(command[0], self.reason))


class PastLimit(Exception):
    """``command`` ran past ``limit_s`` and was stopped with its group."""

    def __init__(self, command, limit_s):
        self.command, self.limit_s, self.name = command, limit_s, os.path.basename(command[0])
        Exception.__init__(self, "{} did not finish within {:g} s and was stopped".format(self.name, limit_s))


def decoded(data):
    return (data or b"").decode("utf-8", "replace")


def signal_group(process, number):
    try:
        os.killpg(process.pid, number)
    except OSError:
        pass  # ended already, or never ours


def start_reaper():
    """A process, in a session of its own, that ends the group of every child started
    from now on if this process dies without saying it is done (``done_reaping``): a
    SIGKILL or the out-of-memory killer runs none of this process's code, and a child
    that leads a session of its own would outlive it."""
    REAPERS.append(subprocess.Popen([sys.executable, "-c", REAPER], stdin=subprocess.PIPE, start_new_session=True))


def done_reaping():
    """Tell the reapers that this process ends its children itself: they exit."""
    for reaper in REAPERS:
        try:
            reaper.stdin.write(b"done\n")
            reaper.stdin.close()
        except OSError:
            pass  # ended already


def start(command, **streams):
    """``command`` started in a session of its own, with ``streams`` (Popen's keywords)."""
    try:
        process = subprocess.Popen(command, stdin=subprocess.DEVNULL, start_new_session=True, **streams)
    except OSError as exc:
        raise CannotRun(command, exc)
    GROUPS.add(process.pid)
    for reaper in REAPERS:
        try:
            reaper.stdin.write("{}\n".format(process.pid).encode())
            reaper.stdin.flush()
        except OSError:
            pass  # a reaper gone ends nothing: the run goes on
    return process


def run(command, limit_s, cwd=None, merge=False):
    """``command`` to its end within ``limit_s`` seconds: its exit status, its output
    (``merge``: stderr interleaved into stdout) and when it started and ended on the
    monotonic clock. Past the limit, or on Ctrl-C, its whole group is killed."""
    started = time.monotonic()
    err = subprocess.STDOUT if merge else subprocess.PIPE
    process = start(command, stdout=subprocess.PIPE, stderr=err, cwd=cwd)
    try:
        stdout, stderr = process.communicate(timeout=limit_s)
    except subprocess.TimeoutExpired:
        signal_group(process, signal.SIGKILL)  # its children too, which would hold its pipes open
        process.communicate()
        raise PastLimit(command, limit_s)
    except BaseException:  # Ctrl-C, or anything else: no child outlives the run
        signal_group(process, signal.SIGKILL)
        process.communicate()
        raise
    return {
        "returncode": process.returncode,
        "stdout": decoded(stdout),
        "stderr": decoded(stderr),
        "started": started,
        "ended": time.monotonic(),
    }


class Lines(object):
    """A child whose every output line is stamped with the monotonic clock as it arrives
    (tegrastats' samples, trtexec's report of its timed run): ``lines``, a list of
    (stamp, text). It writes to a pseudo-terminal, where C stdio and Python flush each
    line: into a pipe they would buffer, and the stamps would come in bursts."""

    def __init__(self, command):
        self.lines = []
        self.command = command
        reader, writer = pty.openpty()
        attributes = termios.tcgetattr(writer)
        attributes[1] &= ~termios.OPOST  # lines end in "\n", not the terminal's "\r\n"
        termios.tcsetattr(writer, termios.TCSANOW, attributes)
        self.started = time.monotonic()
        try:
            self.process = start(command, stdout=writer, stderr=writer)
        except CannotRun:
            os.close(reader)
            raise
        finally:
            os.close(writer)
        self.thread = threading.Thread(target=self._read, args=(reader,))
        self.thread.daemon = True
        self.thread.start()

    def _read(self, reader):
        pending = b""
        try:
            while True:
                try:
                    chunk = os.read(reader, 65536)
                except OSError:  # EIO: every writer of the terminal has closed it
                    break
                if not chunk:
                    break
                now = time.monotonic()
                parts = (pending + chunk).split(b"\n")
                pending = parts.pop()
                self.lines.extend((now, decoded(line).rstrip("\r")) for line in parts)
        finally:
            if pending:
                self.lines.append((time.monotonic(), decoded(pending)))
            os.close(reader)

    def alive(self):
        return self.process.poll() is None

    def wait(self, limit_s):
        """The child's exit status once it ends by itself and its output is read; past
        ``limit_s`` (PastLimit) or on Ctrl-C its group is ended."""
        try:
            returncode = self.process.wait(timeout=limit_s)
        except subprocess.TimeoutExpired:
            self.stop()
            raise PastLimit(self.command, limit_s)
        except BaseException:
            self.stop()
            raise
        self.ended = time.monotonic()
        self.thread.join(5)
        return returncode

    def stop(self, grace_s=0.0):
        """End the child's group: SIGTERM first when given ``grace_s`` to exit, then SIGKILL."""
        if grace_s and self.process.poll() is None:
            signal_group(self.process, signal.SIGTERM)
            try:
                self.process.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                pass
        signal_group(self.process, signal.SIGKILL)
        self.process.wait()
        self.ended = time.monotonic()
        self.thread.join(5)

    @property
    def output(self):
        return "\n".join(line for _, line in self.lines)


def first_line(child, limit_s):
    """Whether ``child`` (Lines, or a poller's) printed a line within ``limit_s``, or before it ended."""
    deadline = time.monotonic() + limit_s
    while not child.lines and time.monotonic() < deadline and child.alive():
        time.sleep(0.005)
    return bool(child.lines)


def line_past(child, moment, limit_s):
    """Wait, up to ``limit_s``, for a line of ``child`` stamped after ``moment`` (so
    that a window ending then is covered) or for its end."""
    deadline = time.monotonic() + limit_s
    while child.lines[-1][0] <= moment and time.monotonic() < deadline and child.alive():
        time.sleep(0.005)
