"""The filesystem as an input: folders written into are checked before any work, and
an OS error on a path (no space, read-only, permission) becomes one line naming it."""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

from ..errors import UserError

# Bytes written by the probe: a failed write of this much means a full filesystem.
PROBE_BYTES = 64 * 1024


def file_sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def cannot(action: str, path: Path, exc: OSError, fix: str = "") -> UserError:
    """A one-line user error for an OSError on ``path``."""
    reason = exc.strerror or str(exc)
    return UserError(f"cannot {action} {path}: {reason}" + (f": {fix}" if fix else ""))


def _missing(path: Path) -> list[Path]:
    """``path`` and its parents that do not exist, deepest first."""
    missing, path = [], path.absolute()
    while not path.exists() and path != path.parent:
        missing.append(path)
        path = path.parent
    return missing


def _nearest_existing(path: Path) -> Path:
    missing = _missing(path)
    return missing[-1].parent if missing else path.absolute()


def create_folder(folder: Path) -> list[Path]:
    """Create ``folder`` with its parents; the folders created, deepest first, for
    :func:`remove_empty` to take back after a failure."""
    created = _missing(folder)
    folder.mkdir(parents=True, exist_ok=True)
    return created


def remove_empty(created: list[Path]) -> None:
    """Remove the folders :func:`create_folder` made, while they are empty."""
    for folder in created:
        try:
            folder.rmdir()
        except OSError:
            return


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


def staged(folder: Path, content: str | bytes, prefix: str, action: str = "write into") -> str:
    """``content`` written whole to a new temporary file in ``folder``, with the
    permissions a plain new file gets (not mkstemp's 0600); its path. On an error it
    is removed and the error is one line: cannot ``action`` ``folder``."""
    try:
        handle, temporary = tempfile.mkstemp(dir=folder, prefix=prefix)
    except OSError as exc:
        raise cannot(action, folder, exc) from exc
    try:
        os.chmod(temporary, 0o666 & ~_umask())
        with os.fdopen(handle, "wb") as stream:
            stream.write(content.encode() if isinstance(content, str) else content)
    except OSError as exc:
        os.unlink(temporary)
        raise cannot(action, folder, exc, "free some space and run again") from exc
    except BaseException:
        os.unlink(temporary)
        raise
    return temporary


def write_atomic(path: Path, content: str | bytes) -> None:
    """Write ``content`` to ``path`` through a temporary sibling and a rename, so the
    file is whole or absent."""
    temporary = staged(path.parent, content, f".{path.name}.")
    try:
        os.replace(temporary, path)
    except OSError as exc:
        os.unlink(temporary)
        raise cannot("write", path, exc) from exc
    except BaseException:
        os.unlink(temporary)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
