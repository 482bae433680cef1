"""Errors a user can fix, every class of them. Each message says what is wrong and what
to do.

Only the CLI prints them (one line, exit status 2); anything else that escapes is
a bug and keeps its traceback.
"""

import re


class UserError(Exception):
    """Base class: bad input, a missing file, an unsupported target."""


class GraphError(UserError):
    """A scene graph that does not fit the exported model."""


class CheckpointError(UserError):
    """A checkpoint that cannot be mapped faithfully onto a model."""


class TargetError(UserError):
    """An unknown or malformed target file."""


class ExportError(UserError):
    """An artifact that failed validation; nothing was written."""


class DatasetError(UserError):
    """A dataset folder (``sg2vec-edge.dataset/1``) that cannot be written, or read as one."""


class PublicDatasetError(UserError):
    """A public dataset pickle that is not what it should be, or asks to run code."""


class DetectionsError(UserError):
    """A detections file (``extract``) that does not follow its format."""


class ProfileError(UserError):
    """A profile file that is not one this tool wrote, or that was damaged."""


class MeterError(UserError):
    """A meter that is unknown, or cannot be used here for this runtime."""


class MeterDataError(UserError):
    """Samples that cannot give a window's energy (too few, not covering it, not physical)."""


class RailError(UserError):
    """A power rail to count that the meter does not report, or that double-counts."""


class HarnessError(UserError):
    """The C++ harness cannot be built, or did not run as its protocol says."""


class RemoteError(UserError):
    """A board that cannot be reached over SSH, or lacks what a remote profile needs there."""


class TrtexecError(UserError):
    """trtexec is missing, failed, or wrote something that is not its timing output."""


def telling_line(output: str, markers: tuple[str, ...] = ()) -> str:
    """The line of a failed program's output that says why, for a one-line error: the
    first holding the earliest of ``markers`` that occurs (with the next line when it
    ends in a colon, as compilers and parsers continue), else the last line."""
    lines = [_printable(line) for line in output.splitlines()]
    lines = [line for line in lines if line]
    for marker in markers:
        for i, line in enumerate(lines):
            if marker in line:
                follow = lines[i + 1] if line.endswith(":") and i + 1 < len(lines) else ""
                return f"{line} {follow}".strip()[:300]
    return lines[-1][:300] if lines else "no output"


def _printable(line: str) -> str:
    """``line`` without terminal colour codes or other control characters (a child's
    raw bytes must not reach the user's terminal as commands)."""
    return "".join(c for c in _ANSI.sub("", line) if c.isprintable()).strip()


_ANSI = re.compile(r"\x1b\[[0-9;?]*[ -/]*[@-~]")


def one_line(text: str) -> str:
    """``text`` on one line: each control character (a line break in a file's name)
    written as its escape, as ``repr`` writes it. Unlike ``_printable`` (a child's
    output, whose control characters are dropped), nothing of a user's message is lost."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def first_line(exc: BaseException) -> str:
    """The first line of a foreign exception's message (its type name if it has
    none), short enough for a one-line error."""
    lines = str(exc).strip().splitlines()
    return lines[0][:160] if lines else type(exc).__name__
