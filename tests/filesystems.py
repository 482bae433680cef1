"""Filesystems for the tests: a tmpfs mounted for a test (read-only, full or small), and
a snapshot of a folder's files to tell that a refused command left it as it was."""

from __future__ import annotations

import contextlib
import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

import pytest


def snapshot(root: Path) -> dict[str, str]:
    """Every file under ``root`` -> its sha256 (folders as 'dir')."""
    found = {}
    for path in sorted(root.rglob("*")):
        key = str(path.relative_to(root))
        found[key] = (
            "dir" if path.is_dir() else "fifo" if path.is_fifo() else hashlib.sha256(path.read_bytes()).hexdigest()
        )
    return found


@contextlib.contextmanager
def tmpfs(size: str, readonly: bool = False):
    """A tmpfs of ``size`` mounted on a fresh folder, unmounted and removed afterwards."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    mountpoint = Path(tempfile.mkdtemp(prefix="sg2vec-edge-tmpfs-"))
    options = f"size={size}" + (",ro" if readonly else "")
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(mountpoint)], capture_output=True)
    if mounted.returncode != 0:
        mountpoint.rmdir()
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        yield mountpoint
    finally:
        subprocess.run(["umount", "-l", str(mountpoint)], check=True)
        mountpoint.rmdir()


def fill(folder: Path) -> None:
    """Write into ``folder`` until its filesystem has no byte left."""
    with open(folder / "filler", "wb") as handle:
        with contextlib.suppress(OSError):
            while True:
                handle.write(b"\0" * 65536)
                handle.flush()
