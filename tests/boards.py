"""Boards for the tests of ``profile --remote``: a real OpenSSH server (Debian's
``openssh-server``) on a free loopback port, with a throwaway host key and user key in
the test's own folder, and a folder of this machine as the board: a Python that has
only NumPy and ONNX Runtime (a venv without sg2vec-edge), and the stand-in tegrastats
on its PATH. Every server started is stopped, with its connections, on leaving."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import sysconfig
import time
from dataclasses import dataclass
from pathlib import Path

SSHD = shutil.which("sshd") or "/usr/sbin/sshd"
SFTP_SERVER = "/usr/lib/openssh/sftp-server"


def have_sshd() -> bool:
    return os.path.isfile(SSHD) and shutil.which("ssh-keygen") is not None and os.geteuid() == 0


def _keygen(path: Path) -> str:
    subprocess.run(["ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-f", str(path)], check=True)
    return (path.with_suffix(".pub")).read_text().strip()


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@dataclass
class Sshd:
    """One sshd: ``alias`` is the Host of ``config``, the client config that reaches it."""

    alias: str
    port: int
    process: subprocess.Popen
    config: Path
    folder: Path

    def stop(self) -> None:
        """The server and every connection it serves."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait()

    def connection_pids(self) -> list[int]:
        """The per-connection sshd processes (children of the listener)."""
        found = subprocess.run(["pgrep", "-P", str(self.process.pid)], capture_output=True, text=True)
        return [int(p) for p in found.stdout.split()]


def start_sshd(folder: Path, alias: str, client_key: Path, cache: Path) -> Sshd:
    """sshd on a free loopback port trusting ``client_key``; its Host ``alias`` in
    ``folder/ssh_config`` (appended), its host key in known_hosts. Its sessions have
    ``cache`` as their XDG_CACHE_HOME, so that each board has a folder of its own."""
    folder.mkdir(parents=True, exist_ok=True)
    Path("/run/sshd").mkdir(exist_ok=True)  # sshd's privilege-separation folder
    host_key = folder / f"{alias}-host"
    host_public = _keygen(host_key)
    authorized = folder / "authorized_keys"
    authorized.write_text(client_key.with_suffix(".pub").read_text())
    port = free_port()
    config = folder / f"{alias}-sshd_config"
    config.write_text(
        f"Port {port}\nListenAddress 127.0.0.1\nHostKey {host_key}\nAuthorizedKeysFile {authorized}\n"
        f"PidFile {folder / alias}.pid\nUsePAM no\nStrictModes no\nPasswordAuthentication no\n"
        "KbdInteractiveAuthentication no\nPermitRootLogin prohibit-password\n"
        f"Subsystem sftp {SFTP_SERVER}\nAcceptEnv XDG_CACHE_HOME\nLogLevel ERROR\n"
    )
    with open(folder / f"{alias}-sshd.log", "wb") as log:
        process = subprocess.Popen(
            [SSHD, "-D", "-e", "-f", str(config)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=log,
            start_new_session=True,
        )
    deadline = time.monotonic() + 10
    while True:
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=1):
            break
        if process.poll() is not None or time.monotonic() > deadline:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
            process.wait()
            raise RuntimeError((folder / f"{alias}-sshd.log").read_text())
        time.sleep(0.02)
    known_hosts = folder / "known_hosts"
    with open(known_hosts, "a") as handle:
        handle.write(f"{alias} {host_public}\n")
    client = folder / "ssh_config"
    with open(client, "a") as handle:
        handle.write(
            f"Host {alias}\n  HostName 127.0.0.1\n  Port {port}\n  User root\n  IdentityFile {client_key}\n"
            f"  IdentitiesOnly yes\n  HostKeyAlias {alias}\n  UserKnownHostsFile {known_hosts}\n"
            f"  StrictHostKeyChecking yes\n  SetEnv XDG_CACHE_HOME={cache}\n  LogLevel ERROR\n"
        )
    return Sshd(alias, port, process, client, folder)


def client_key(folder: Path, name: str = "id_test") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    key = folder / name
    _keygen(key)
    return key


def board_python(folder: Path, packages: tuple[str, ...] = ("numpy", "onnxruntime")) -> Path:
    """A venv of this interpreter's Python holding only ``packages`` (linked from this
    environment's site-packages, with their .libs folders): sg2vec-edge is not importable."""
    subprocess.run([sys._base_executable, "-m", "venv", "--without-pip", str(folder)], check=True)
    here = Path(sysconfig.get_paths()["purelib"])
    there = Path(
        subprocess.run(
            [str(folder / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    )
    for package in packages:
        for entry in here.glob(f"{package}*"):
            if entry.name == package or entry.name.startswith((f"{package}.libs", f"{package}-")):
                (there / entry.name).symlink_to(entry)
    return folder / "bin" / "python"
