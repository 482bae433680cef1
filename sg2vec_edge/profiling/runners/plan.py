"""How a runtime times one model on a board (``profile --remote``): what each runner
that can run there gives, so that the remote profiler plans any runtime alike."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Protocol

from ..timing import TimedRun


@dataclass(frozen=True)
class BoardRun:
    """One model's measurement on a board: the files it needs there (board name ->
    local file), what runs once before its windows (an engine build, outside them), the
    command that times it, the files it writes, and how the supervisor's record of the
    run (and those files' texts) becomes a timed run."""

    files: dict[str, Path]
    command: list[str]
    result: Callable[[dict, dict], TimedRun]
    before: list[str] | None = None
    build: Callable[[Callable[[str], None]], None] | None = None  # runs ``before`` there (given progress)
    stamped: bool = False  # the run's lines stamped as they come (trtexec says when its timed queries ran)
    written: tuple[str, ...] = ()


class Board(Protocol):
    """What a runner uses of a board (``profiling.remote.Board``)."""

    destination: str
    folder: str
    python: str
    env: dict[str, str]

    def run(self, words: list[str], what: str, limit_s: float = ...) -> dict: ...

    def sync(self, files: dict[str, Path]) -> None: ...

    def shell(self, words: list[str], what: str) -> None: ...


class OnBoard(Protocol):
    """A runtime that times models on a board: ``ready`` checks or builds what it needs
    there, once per board, before any model (its tool: a harness's path, trtexec, or
    None); ``plan`` gives one model's BoardRun, its inputs written into ``folder`` here."""

    def ready(self, board: Board, work, progress: Callable[[str], None]): ...

    def plan(self, board: Board, prepared, artifact: str, timing, folder: Path, work, tool) -> BoardRun: ...
