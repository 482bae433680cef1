"""The system's OpenSSH client, so that the user's keys, agent,
known_hosts, jump hosts and ``~/.ssh/config`` apply: one connection per board for a
whole run (a ControlMaster whose socket is in a private folder, removed at the end),
in BatchMode, so that nothing ever waits at a password or host-key prompt, with
keep-alives, so that a board that drops off the network is noticed in seconds.
What goes wrong is one line naming the cause: unreachable, refused key, unknown host key."""

from __future__ import annotations

import contextlib
import os
import shlex
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

from ...errors import RemoteError, telling_line
from ...util import children

CONNECT_TIMEOUT_S = 20
# Keep-alives every 5 s, and the connection given up after 3 unanswered: 15 s.
ALIVE_INTERVAL_S, ALIVE_COUNT = 5, 3
COMMAND_LIMIT_S = 120  # a short command (a hash, a move) still running after this has hung

# What OpenSSH prints, the cause, and what to do (checked in order).
_FAILURES = (
    ("Permission denied", "refused this machine's key", "add your public key to its authorized_keys (ssh-copy-id)"),
    (
        "Host key verification failed",
        "has a host key this machine does not know (or one that changed)",
        "connect once with ssh to check and accept it, or add it with ssh-keyscan to known_hosts",
    ),
    ("Could not resolve hostname", "is unreachable: its name does not resolve", "check the name or your ssh config"),
    ("Connection refused", "is unreachable: nothing accepts SSH there", "check that sshd runs and the port"),
    ("timed out", "is unreachable: the connection timed out", "check that the board is on and on the network"),
    ("No route to host", "is unreachable: no route to it", "check that the board is on and on the network"),
    ("Network is unreachable", "is unreachable: no network to it", "check this machine's network"),
)


def _cause(destination: str, stderr: str, config: Path | None) -> RemoteError:
    for marker, cause, fix in _FAILURES:
        if marker in stderr:
            return RemoteError(f"{destination} {cause}: {fix}")
    said = telling_line(stderr)
    by_hand = quoted(["ssh", *(["-F", str(config)] if config else []), destination, "true"])
    return RemoteError(f"ssh to {destination} failed ({said}): try '{by_hand}' by hand")


def checked_destination(destination: str) -> str:
    """``destination`` if ssh can take it as one (never as an option: no leading '-'; a
    user, if any, and a host)."""
    user, _, host = destination.rpartition("@")
    if (
        not host
        or destination.startswith("-")
        or ("@" in destination and not user)
        or not destination.isprintable()
        or " " in destination
    ):
        raise RemoteError(f"--remote '{destination}' is not an ssh destination: give user@host or a Host alias")
    return destination


def receiving(folder: str, name: str, size: int) -> str:
    """The board's side of a copy: its input into ``name`` in ``folder``, under a name of
    its own until it is whole. A session that ends mid-copy ends cat's input too, so the
    size tells a whole file from a part, which is removed."""
    partial = shlex.quote(f"{name}.partial-{os.getpid()}")
    return (
        f'cd -- {shlex.quote(folder)} && {{ cat > {partial} && [ "$(wc -c < {partial})" -eq {size} ] && '
        f"mv -f -- {partial} {shlex.quote(name)}; }} || {{ rm -f -- {partial}; exit 1; }}"
    )


def quoted(words: list[str]) -> str:
    """A command line for the board's shell, every word quoted."""
    return " ".join(shlex.quote(str(w)) for w in words)


class Connection:
    """``ssh DESTINATION`` for a whole run: ``open()`` starts the master connection,
    ``run``/``start`` run commands over it, ``copy`` sends files, ``close()`` ends it
    (and with it every session of the board)."""

    def __init__(self, destination: str, config: Path | None = None):
        self.destination = checked_destination(destination)
        self.config = config
        # Mode 0700: only this user's sockets; in /tmp where $TMPDIR is too long for a
        # socket's path (about 100 bytes).
        short = None if len(tempfile.gettempdir()) < 40 else "/tmp"
        self.folder = Path(tempfile.mkdtemp(prefix="sg2vec-edge-ssh-", dir=short))
        self.socket = self.folder / "control"
        self.master: subprocess.Popen | None = None
        self.sessions: list[subprocess.Popen] = []  # those of ``start``, ended with the connection

    def options(self) -> list[str]:
        config = ["-F", str(self.config)] if self.config else []
        # A user's config may ask for a terminal, a command of its own or forwardings: not here.
        quiet = ["-o", "RequestTTY=no", "-o", "RemoteCommand=none", "-o", "ClearAllForwardings=yes"]
        return [*config, "-o", "BatchMode=yes", *quiet, "-o", f"ControlPath={self.socket}"]

    def open(self) -> None:
        """Connect, or raise the one line that says why not."""
        if shutil.which("ssh") is None:
            raise RemoteError("profiling over SSH needs OpenSSH's ssh: apt-get install openssh-client")
        log = self.folder / "master.log"
        with open(log, "wb") as stderr:
            self.master = subprocess.Popen(
                [
                    "ssh",
                    *self.options(),
                    "-o",
                    "ControlMaster=yes",
                    "-o",
                    "ControlPersist=no",
                    "-o",
                    f"ConnectTimeout={CONNECT_TIMEOUT_S}",
                    "-o",
                    f"ServerAliveInterval={ALIVE_INTERVAL_S}",
                    "-o",
                    f"ServerAliveCountMax={ALIVE_COUNT}",
                    "-T",
                    self.destination,
                    # Its input is a pipe from this process: when this process ends, however it
                    # ends, cat reads the end of it and the master's own session closes.
                    "cat > /dev/null",
                ],
                stdin=subprocess.PIPE,
                stdout=subprocess.DEVNULL,
                stderr=stderr,
                start_new_session=True,  # Ctrl-C reaches this process, which then closes it in order
            )
        deadline = time.monotonic() + CONNECT_TIMEOUT_S + 10
        while time.monotonic() < deadline:
            if self.master.poll() is not None:
                raise _cause(self.destination, log.read_text(errors="replace"), self.config)
            check = subprocess.run(
                ["ssh", *self.options(), "-O", "check", self.destination],
                stdin=subprocess.DEVNULL,
                capture_output=True,
            )
            if check.returncode == 0:
                return
            time.sleep(0.05)
        raise RemoteError(f"ssh to {self.destination} did not connect in {CONNECT_TIMEOUT_S + 10} s: check the board")

    def command(self, remote: str) -> list[str]:
        """The local command line that runs ``remote`` (a shell command line) on the board."""
        return ["ssh", *self.options(), "-T", "-o", "ControlMaster=no", self.destination, remote]

    def run(self, remote: str, limit_s: float = COMMAND_LIMIT_S) -> children.Done:
        return children.run(
            self.command(remote), limit_s, "the most a short command on the board is given", RemoteError
        )

    def start(self, remote: str, stderr) -> subprocess.Popen:
        """``remote`` running, its standard input and output piped here, its errors into the file ``stderr``."""
        session = subprocess.Popen(
            self.command(remote), stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=stderr, start_new_session=True
        )
        self.sessions = [s for s in self.sessions if s.poll() is None] + [session]
        return session

    def send(self, file: Path, folder: str, name: str, limit_s: float) -> None:
        """``file`` to ``name`` in the board's ``folder``, streamed through the connection
        (no scp: its remote path would go through the board's shell, and old scp
        clients and IPv6 destinations differ), written whole before it takes the name."""
        remote = receiving(folder, name, file.stat().st_size)
        with open(file, "rb") as source:
            try:
                done = subprocess.run(
                    self.command(remote), stdin=source, capture_output=True, timeout=limit_s, start_new_session=True
                )
            except subprocess.TimeoutExpired:
                raise RemoteError(
                    f"copying {file.name} to {self.destination} did not finish within {limit_s:g} s: check the link"
                ) from None
        if done.returncode != 0:
            if done.returncode == 255 or self.lost():
                raise RemoteError(f"the connection to {self.destination} was lost while copying {file.name}: try again")
            said = telling_line(done.stderr.decode("utf-8", errors="replace"))
            raise RemoteError(
                f"copying {file.name} to {self.destination}:{folder} failed ({said}): free space on the board, or give "
                "another --remote-dir"
            )

    def lost(self) -> bool:
        return self.master is None or self.master.poll() is not None

    def close(self) -> None:
        """End the master, and with it every session on the board, and every local ssh of
        a session (whatever waits on its output then sees its end at once); remove the
        socket's folder."""
        for session in self.sessions:
            if session.poll() is None:  # not reaped: its pid is still its own
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(session.pid, 9)
        if self.master and self.master.stdin:
            with contextlib.suppress(OSError):
                self.master.stdin.close()
        if self.master and self.master.poll() is None:
            with contextlib.suppress(OSError, subprocess.SubprocessError):
                subprocess.run(
                    ["ssh", *self.options(), "-O", "exit", self.destination],
                    stdin=subprocess.DEVNULL,
                    capture_output=True,
                    timeout=10,
                )
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.master.pid, 9)
            self.master.wait()
        shutil.rmtree(self.folder, ignore_errors=True)
