"""Power rails of NVIDIA Jetson and DRIVE boards from ``tegrastats``."""

from __future__ import annotations

import re
import shutil

import numpy as np

from ..errors import MeterDataError
from .base import Meter
from .energy import Samples
from .rails import TOTAL_RAILS, select_rails

# How often tegrastats prints a line, unless told otherwise (``--tegrastats-interval``).
DEFAULT_INTERVAL_MS = 100
FIRST_LINE_S = 5.0  # how long tegrastats is given to print its first line, beyond 3 intervals
# ``NAME cur/avg`` (L4T <= 32, mW without unit), ``NAME curmW/avgmW`` (JetPack 5/6),
# ``NAME curmW/avgmW/maxmW`` (JetPack 7). The first number is instantaneous; the
# second a running average since tegrastats started, so it is never used.
_RAIL = re.compile(r"(?<![\w@])([A-Za-z][A-Za-z0-9_]*) (\d+)(mW)?/(\d+)(mW)?(?:/(\d+)(mW)?)?(?=\s|$)")
_NOT_RAILS = {"RAM", "SWAP", "IRAM", "NC"}  # memory counters; NC = unconnected channels (AGX Orin)


def parse_rails(line: str) -> dict[str, float]:
    """Instantaneous power (W) of every rail on one tegrastats line."""
    rails = {}
    for match in _RAIL.finditer(line):
        name = match.group(1)
        if name not in _NOT_RAILS:
            rails[name] = int(match.group(2)) / 1000.0
    return rails


class TegrastatsMeter(Meter):
    """Runs ``tegrastats --interval MS`` (here, or on a board), each line stamped with
    the monotonic clock as it is read (lines before JetPack 5 carry no time; later ones
    only to the second), through a pseudo-terminal, where it writes each line as it is
    made; its first line must name the rails to count, so that a tegrastats that prints
    nothing or no rails fails before the idle window."""

    name = "tegrastats"
    covers = ("cpu", "gpu")  # the module's input rail: CPU, GPU and memory of one SoC
    picks_rails = True

    def __init__(
        self,
        command: str = "tegrastats",
        interval_ms: int = DEFAULT_INTERVAL_MS,
        rails: tuple[str, ...] = (),
        total_rails: tuple[str, ...] = TOTAL_RAILS,
    ):
        self.command = command
        self.interval_ms = interval_ms
        self.rails = tuple(rails)
        self.total_rails = tuple(total_rails)

    def sample_period_s(self) -> float:
        return self.interval_ms / 1000.0

    @property
    def first_line_s(self) -> float:
        """How long its first line may take."""
        return FIRST_LINE_S + 3 * self.interval_ms / 1000.0

    @property
    def tail_s(self) -> float:
        """How long to wait for a line past the end of the last window."""
        return 1.0 + 3 * self.interval_ms / 1000.0

    def sampling(self) -> dict:
        command = [self.command, "--interval", str(self.interval_ms)]
        return {"command": command, "first_line_s": self.first_line_s, "tail_s": self.tail_s}

    def parse(self, record: dict) -> Samples:
        return self.from_lines([(stamp, line) for stamp, line in record["lines"]])

    def silent(self, exc) -> str:
        return f"'{self.command}' printed nothing in {exc.waited_s:.1f} s: check that it runs on this board"

    def check_first_line(self, line: str) -> None:
        """A first line that names the rails to count, so that a tegrastats that shows
        none, or a bad --rail, fails before the idle window."""
        first = parse_rails(line)
        if not first:
            raise MeterDataError(
                f"tegrastats prints no power rails (it shows them only to root; its first line: '{line.strip()[:80]}'): "
                "run the profile as root, e.g. with sudo"
            )
        select_rails(list(first), self.rails, self.total_rails, "tegrastats")

    def from_lines(self, lines: list[tuple[float, str]]) -> Samples:
        """The samples of tegrastats' lines, each dated when it was read; lines read
        together (a busy board) are real readings, dated back one interval each."""
        with_rails = [(t, r) for t, r in ((t, parse_rails(line)) for t, line in lines) if r]
        counted = select_rails(list(with_rails[0][1]), self.rails, self.total_rails, "tegrastats")
        for t, rails in with_rails:
            lacking = [name for name in counted if name not in rails]
            if lacking:
                raise MeterDataError(
                    f"a tegrastats line read at t={t:.3f} lacks the rail {lacking[0]} that its first line has and the "
                    "power counts: a rail that comes and goes cannot be summed"
                )
        names = [n for n in with_rails[0][1] if all(n in r for _, r in with_rails)]
        times = _dated(np.array([t for t, _ in with_rails]), self.sample_period_s())
        return Samples("power", times, {n: np.array([r[n] for _, r in with_rails]) for n in names})

    def unavailable(self) -> str | None:
        if shutil.which(self.command) is None:
            return (
                f"'{self.command}' is not on PATH: it ships with L4T / JetPack on Jetson and DRIVE boards; "
                "elsewhere use --meter rapl or an external meter (--meter csv:PATH)"
            )
        return None

    def channels(self, samples: Samples) -> list[str]:
        return select_rails(list(samples.channels), self.rails, self.total_rails, "tegrastats")

    def describe(self, samples: Samples) -> dict:
        return {
            "kind": self.name,
            "rails": self.channels(samples),
            "available_rails": list(samples.channels),
            "interval_ms": self.interval_ms,
            "value": "instantaneous (first) value of each rail",
        }


def _dated(read_at: np.ndarray, interval_s: float) -> np.ndarray:
    """When each line was printed, from when it was read: of k lines read at once, the
    last at its read and each earlier one an interval before the next, but after the
    read before them (spread evenly between the two reads where the intervals would
    reach back past it)."""
    times = read_at.astype(np.float64)
    start = 0
    while start < len(times):
        end = start + 1
        while end < len(times) and read_at[end] == read_at[start]:
            end += 1
        count = end - start
        if count > 1:
            at = read_at[start]
            back = at - interval_s * np.arange(count - 1, -1, -1)
            before = read_at[start - 1] if start else -np.inf
            if back[0] <= before:
                back = before + (at - before) * np.arange(1, count + 1) / count
            times[start:end] = back
        start = end
    return times
