"""Other programs run as children (trtexec, the C++ harness, cmake, a fetch script):
one way to run them, so that every one has a time limit, is killed with its whole
process group when it passes it or on Ctrl-C, and has its output read whatever its
bytes are (a program's banner or a log is not always UTF-8)."""

from __future__ import annotations

import contextlib
import os
import pty
import signal
import subprocess
import termios
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import UserError


@dataclass(frozen=True)
class Done:
    returncode: int
    stdout: str
    stderr: str

    @property
    def output(self) -> str:
        return self.stdout + self.stderr


def decoded(data: bytes | None) -> str:
    return (data or b"").decode("utf-8", errors="replace")


def run(
    command: list[str],
    timeout_s: float,
    limit: str,
    error: type[UserError] = UserError,
    cwd: Path | None = None,
    merge: bool = False,
) -> Done:
    """``command`` to its end, within ``timeout_s`` seconds (``limit`` says where the
    figure comes from, for the one line that a child past it gives). In a session of
    its own, so that Ctrl-C reaches this process, which then ends the child's whole
    group (a shell script's children too); ``merge`` interleaves stderr into stdout."""
    try:
        process = subprocess.Popen(
            command,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT if merge else subprocess.PIPE,
            cwd=cwd,
            start_new_session=True,
        )
    except OSError as exc:
        raise error(f"cannot run {command[0]}: {exc.strerror or exc}") from exc
    try:
        stdout, stderr = process.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        end_group(process)
        raise error(
            f"{Path(command[0]).name} did not finish within {timeout_s:g} s ({limit}) and was stopped"
        ) from None
    except BaseException:  # Ctrl-C, or anything else: no child outlives the run
        end_group(process)
        raise
    return Done(process.returncode, decoded(stdout), decoded(stderr))


def end_group(process: subprocess.Popen) -> None:
    """Kill ``process`` and every process of its group, and reap it."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(process.pid, signal.SIGKILL)
    process.communicate()


class StampedLines:
    """A child whose every output line is stamped with this process's monotonic clock
    as it arrives (tegrastats' samples, trtexec's report of its timed run). It writes
    to a pseudo-terminal, where C stdio and Python flush each line: into a pipe they
    would buffer, and the stamps would come in bursts."""

    def __init__(self, command: list[str], error: type[UserError] = UserError):
        self.lines: list[tuple[float, str]] = []
        self.started = time.monotonic()
        reader, writer = pty.openpty()
        attributes = termios.tcgetattr(writer)
        attributes[1] &= ~termios.OPOST  # lines end in "\n", not the terminal's "\r\n"
        termios.tcsetattr(writer, termios.TCSANOW, attributes)
        try:
            self.process = subprocess.Popen(
                command, stdin=subprocess.DEVNULL, stdout=writer, stderr=writer, start_new_session=True
            )
        except OSError as exc:
            os.close(reader)
            raise error(f"cannot run {command[0]}: {exc.strerror or exc}") from exc
        finally:
            os.close(writer)
        self._thread = threading.Thread(target=self._read, args=(reader,), daemon=True)
        self._thread.start()

    def _read(self, reader: int) -> None:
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
                *complete, pending = (pending + chunk).split(b"\n")
                self.lines.extend((now, decoded(line).rstrip("\r")) for line in complete)
        finally:
            if pending:
                self.lines.append((time.monotonic(), decoded(pending)))
            os.close(reader)

    def wait(self, timeout_s: float, limit: str, error: type[UserError] = UserError) -> int:
        """The child's exit status once it ends by itself and its output is read; past
        ``timeout_s`` (``limit`` says why that long) or on Ctrl-C its group is ended."""
        try:
            returncode = self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.stop()
            raise error(
                f"{Path(self.process.args[0]).name} did not finish within {timeout_s:g} s ({limit}) and was stopped"
            ) from None
        except BaseException:
            self.stop()
            raise
        self.ended = time.monotonic()
        self._thread.join(timeout=5)
        return returncode

    def stop(self, grace_s: float = 0.0) -> None:
        """End the child's group: SIGTERM first when given ``grace_s`` to exit, then SIGKILL."""
        if grace_s and self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.process.pid, signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.process.wait(timeout=grace_s)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait()
        self.ended = time.monotonic()
        self._thread.join(timeout=5)

    @property
    def output(self) -> str:
        return "\n".join(line for _, line in self.lines)
