"""The filesystem as an input: folders written into are checked before any work, and
an OS error on a path (no space, read-only, permission) becomes one line naming it."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import UserError

# Bytes written by the probe: a failed write of this much means a full filesystem.
PROBE_BYTES = 64 * 1024


def cannot(action: str, path: Path, exc: OSError, fix: str = "") -> UserError:
    """A one-line user error for an OSError on ``path``."""
    reason = exc.strerror or str(exc)
    return UserError(f"cannot {action} {path}: {reason}" + (f": {fix}" if fix else ""))


def _nearest_existing(path: Path) -> Path:
    path = path.absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def check_writable(folder: Path, option: str) -> None:
    """Refuse, before any work, a folder that cannot take a new file: a file in its
    place, a read-only or full filesystem, no permission. Writes nothing (a missing
    folder is probed in its nearest existing parent, and is not created here)."""
    existing = _nearest_existing(folder)
    if not existing.is_dir():
        raise UserError(f"{option} {folder}: {existing} is not a folder: choose another {option}")
    fix = f"free some space or choose another {option}"
    try:
        handle, probe = tempfile.mkstemp(dir=existing, prefix=".sg2vec-edge-probe-")
    except OSError as exc:
        raise cannot("write into", existing, exc, f"choose another {option}") from exc
    try:
        with os.fdopen(handle, "wb") as stream:
            stream.write(b"\0" * PROBE_BYTES)
            stream.flush()
            os.fsync(stream.fileno())
    except OSError as exc:
        raise cannot("write into", existing, exc, fix) from exc
    finally:
        os.unlink(probe)
