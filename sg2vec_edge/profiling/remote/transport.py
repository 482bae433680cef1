"""One board over one SSH connection (``ssh``): its jobs, each a JSON line to the
board side's supervisor, kept alive by a heartbeat and ended with the session; its
commands; and its files, each copied only when the board's copy differs (by sha256)."""

from __future__ import annotations

import contextlib
import json
import os
import queue
import shlex
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Callable

from ...errors import RemoteError, telling_line
from ...util.files import file_sha256
from .ssh import Connection, quoted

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
        if process.returncode == 255 and not self._lost_within(1.0):
            # The session ended as a signal ends its command, over a connection still up.
            raise RemoteError(
                f"the board-side supervisor on {self.destination} was killed during {what} (a signal: the "
                "out-of-memory killer, or a kill on the board); what it started there was ended with it"
            )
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

    def _lost_within(self, seconds: float) -> bool:
        """Whether the connection is lost, or is within ``seconds`` (its master ends a moment after its sessions)."""
        deadline = time.monotonic() + seconds
        while not self.connection.lost() and time.monotonic() < deadline:
            time.sleep(0.05)
        return self.connection.lost()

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

    def record(self, model: str, files: dict[str, Path]) -> dict:
        """The ``remote`` block of ``model``'s profile: the ``files`` it needed there (and
        what every model does: the supervisor, runner and harness sources), how it ran."""
        needed = {*files, *(name for name in self.copied if name.startswith(("board/", "cpp/")))}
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
