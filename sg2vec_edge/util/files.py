"""The filesystem as an input: every path a user gives is looked at through one
helper (:func:`path_kind`), every input file is read through one (:func:`read_input`,
which refuses what is not a regular file, such as a FIFO that would block for ever),
folders written into are checked before any work, and an OS error on a path (no
space, read-only, a name too long) becomes one line naming it."""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
import stat
import tempfile
from pathlib import Path
from typing import Callable

from ..errors import UserError

# Bytes written by the probe: a failed write of this much means a full filesystem.
PROBE_BYTES = 64 * 1024
HASH_CHUNK = 1 << 20  # a DPM pickle of the paper's 1043 clips is several GB: never whole in memory
# What json's recursive parser survives with room to spare; deeper input is refused
# before it is parsed, not met as a RecursionError.
MAX_JSON_DEPTH = 200
_STRINGS = re.compile(r'"(?:[^"\\]|\\.)*"')
_BRACKETS = re.compile(r"[\[\]{}]")


def path_kind(path: Path, option: str = "") -> str:
    """ "missing", "file", "folder" or "other" (a FIFO, a device, a socket). An error
    other than a missing name (a name too long, a loop of links, no permission to look)
    is one line naming ``option`` and the path."""
    try:
        mode = os.stat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):
        return "missing"
    except OSError as exc:
        raise cannot("use", Path(path), exc, f"choose another {option}" if option else "") from exc
    except ValueError as exc:  # a NUL in the name
        raise UserError(f"cannot use {str(path)!r}: {exc}") from None
    return "file" if stat.S_ISREG(mode) else "folder" if stat.S_ISDIR(mode) else "other"


def read_input(path: str | Path, what: str = "file") -> bytes:
    """The bytes of ``path``, a regular file (``what`` says which, in messages);
    anything else (a folder, a FIFO, a device) or an OS error is one line naming it."""
    path = Path(path)
    try:
        handle = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # a FIFO must not block the open
    except OSError as exc:
        fix = f"give an existing {what}" if exc.errno == errno.ENOENT else ""
        raise cannot(f"read {what}", path, exc, fix) from exc
    if not stat.S_ISREG(os.fstat(handle).st_mode):  # before fdopen, which refuses a folder in its own words
        os.close(handle)
        raise UserError(f"cannot read {what} {path}: it is not a regular file (a folder, FIFO or device)")
    with os.fdopen(handle, "rb") as stream:
        try:
            return stream.read()
        except OSError as exc:
            raise cannot(f"read {what}", path, exc) from exc


def strict_numbers(name: str):
    """For ``json.loads``: NaN and Infinity are no number of JSON (Python's json reads them)."""
    raise ValueError(f"{name} is not a number JSON allows")


def parse_json(text: str, source: str, parse_constant=strict_numbers):
    """``text`` as JSON; what is not JSON (NaN and Infinity included, unless
    ``parse_constant`` takes them), or nests deeper than :data:`MAX_JSON_DEPTH`, is one
    line naming ``source``."""
    depth = deepest = 0
    for bracket in _BRACKETS.findall(_STRINGS.sub("", text)):  # as deep as json would recurse
        depth += 1 if bracket in "[{" else -1
        deepest = max(deepest, depth)
    if deepest > MAX_JSON_DEPTH:
        raise UserError(f"{source} nests {deepest} levels deep, more than the {MAX_JSON_DEPTH} any of its files has")
    try:
        return json.loads(text, parse_constant=parse_constant)
    except ValueError as exc:
        raise UserError(f"{source} is not JSON: {exc}") from None


def read_json(path: str | Path, what: str = "file", parse_constant=strict_numbers):
    """A JSON input file read through :func:`read_input`, decoded and parsed in one
    line's worth of errors."""
    data = read_input(path, what)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UserError(f"{path} is not JSON: byte {exc.start} is {data[exc.start]:#04x}, not UTF-8 text") from None
    return parse_json(text, str(path), parse_constant)


def file_sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for chunk in iter(lambda: stream.read(HASH_CHUNK), b""):
            digest.update(chunk)
    return digest.hexdigest()


def cannot(action: str, path: Path, exc: OSError, fix: str = "") -> UserError:
    """A one-line user error for an OSError on ``path``."""
    reason = exc.strerror or str(exc)
    return UserError(f"cannot {action} {path}: {reason}" + (f": {fix}" if fix else ""))


def _missing(path: Path) -> list[Path]:
    """``path`` and its parents that do not exist, deepest first."""
    missing, path = [], path.absolute()
    while path_kind(path) == "missing" and path != path.parent:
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


def staged_folder(parent: Path, prefix: str) -> Path:
    """A new temporary folder in ``parent`` to be renamed into place whole, with the
    permissions a plain new folder gets (not mkdtemp's 0700)."""
    folder = Path(tempfile.mkdtemp(dir=parent, prefix=prefix))
    os.chmod(folder, 0o777 & ~_umask())
    return folder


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


def write_all(
    folder: Path,
    contents: list[str | bytes],
    place: Callable[[str, int], Path],
    created: list[Path],
    prefix: str,
    action: str = "write into",
) -> list[Path]:
    """``contents`` written into ``folder`` all, or none: each staged whole first (see
    :func:`staged`), then each put in place by ``place(temporary, i)``, which gives its
    path. On any failure the files placed and staged are removed, and the folders
    ``created`` for them (:func:`create_folder`)."""
    temporaries, placed, done = [], [], False
    try:
        for content in contents:
            temporaries.append(staged(folder, content, prefix, action))
        for number, temporary in enumerate(temporaries):
            placed.append(place(temporary, number))
        done = True
        return placed
    finally:
        for path in [*temporaries, *([] if done else placed)]:  # a placed temporary is gone, or a second link
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)
        if not done:
            remove_empty(created)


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
    """The process umask, read without setting it (``os.umask`` can only swap it, which
    races any thread creating a file meanwhile): from /proc on Linux 4.7 and later,
    else as it was when this module was imported."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return _UMASK_AT_IMPORT


def _umask_at_import() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK_AT_IMPORT = _umask_at_import()
