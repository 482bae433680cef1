"""Other programs run as children (trtexec, the C++ harness, cmake, a fetch script,
tegrastats), through the board side's ``children`` (the same code runs them on a
board): each with a time limit, ended with its whole process group when it passes it
or on Ctrl-C, its output read whatever its bytes are. Here their failures are the
caller's one-line error."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..board import children
from ..errors import UserError


@dataclass(frozen=True)
class Done:
    returncode: int
    stdout: str
    stderr: str

    @property
    def output(self) -> str:
        return self.stdout + self.stderr


def _error(exc: children.CannotRun | children.PastLimit, limit: str, error: type[UserError]) -> UserError:
    if isinstance(exc, children.CannotRun):
        return error(str(exc))
    return error(f"{exc.name} did not finish within {exc.limit_s:g} s ({limit}) and was stopped")


def run(
    command: list[str],
    timeout_s: float,
    limit: str,
    error: type[UserError] = UserError,
    cwd: Path | None = None,
    merge: bool = False,
) -> Done:
    """``command`` to its end, within ``timeout_s`` seconds (``limit`` says where the
    figure comes from, for the one line that a child past it gives); ``merge``
    interleaves stderr into stdout."""
    try:
        done = children.run(command, timeout_s, cwd=cwd, merge=merge)
    except (children.CannotRun, children.PastLimit) as exc:
        raise _error(exc, limit, error) from None
    return Done(done["returncode"], done["stdout"], done["stderr"])


class StampedLines(children.Lines):
    """A child whose every output line is stamped with this process's monotonic clock
    as it arrives (``board.children.Lines``); its failures are ``error``s."""

    def __init__(self, command: list[str], error: type[UserError] = UserError):
        try:
            super().__init__(command)
        except children.CannotRun as exc:
            raise error(str(exc)) from None

    def wait(self, timeout_s: float, limit: str, error: type[UserError] = UserError) -> int:  # type: ignore[override]
        """The child's exit status once it ends by itself; past ``timeout_s`` (``limit``
        says why that long) or on Ctrl-C its group is ended."""
        try:
            return super().wait(timeout_s)
        except children.PastLimit as exc:
            raise _error(exc, limit, error) from None
