"""Power rails of NVIDIA Jetson and DRIVE boards from ``tegrastats``."""

from __future__ import annotations

import re
import shutil
import subprocess
import threading
import time

import numpy as np

from ..errors import MeterDataError, RailError
from .base import Meter
from .energy import Samples
from .rails import TOTAL_RAILS, select_rails

# How often tegrastats prints a line, unless told otherwise (``--tegrastats-interval``).
DEFAULT_INTERVAL_MS = 100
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
    """Runs ``tegrastats --interval MS`` and stamps each line with the host's monotonic
    clock as it is read (lines before JetPack 5 carry no time; later ones only to the second)."""

    name = "tegrastats"
    covers = ("cpu", "gpu")  # the module's input rail: CPU, GPU and memory of one SoC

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
        self._lines: list[tuple[float, str]] = []

    def sample_period_s(self) -> float:
        return self.interval_ms / 1000.0

    def unavailable(self) -> str | None:
        if shutil.which(self.command) is None:
            return (
                f"'{self.command}' is not on PATH: it ships with L4T / JetPack on Jetson and DRIVE boards; "
                "elsewhere use --meter rapl or an external meter (--meter csv:PATH)"
            )
        return None

    def _read(self) -> None:
        for line in self._process.stdout:
            self._lines.append((time.monotonic(), line))

    def start(self) -> None:
        self._lines = []
        self._process = subprocess.Popen(
            [self.command, "--interval", str(self.interval_ms)],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            bufsize=1,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        deadline = time.monotonic() + 5.0 + 3 * self.interval_ms / 1000.0
        while not self._lines and time.monotonic() < deadline and self._process.poll() is None:
            time.sleep(0.005)  # the windows start once sampling has
        first = parse_rails(self._lines[0][1]) if self._lines else {}
        if first:
            try:  # a bad --rail fails before the idle window, not after the run
                select_rails(list(first), self.rails, self.total_rails, "tegrastats")
            except RailError:
                self._end()
                raise

    def _end(self) -> None:
        self._process.terminate()
        try:
            self._process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()
        self._reader.join(timeout=5)

    def stop(self) -> Samples:
        # Wait for one line past the end, so the last window is covered.
        ended = time.monotonic()
        deadline = time.monotonic() + 1.0 + 3 * self.interval_ms / 1000.0
        while (
            (not self._lines or self._lines[-1][0] <= ended)
            and time.monotonic() < deadline
            and self._process.poll() is None
        ):
            time.sleep(0.005)
        self._end()
        parsed = [(t, parse_rails(line)) for t, line in self._lines]
        with_rails = [(t, r) for t, r in parsed if r]
        if not self._lines:
            raise MeterDataError(f"'{self.command}' printed nothing: check that it runs on this board")
        if not with_rails:
            raise MeterDataError(
                "tegrastats printed no power rails (it shows them only to root): "
                "run the profile as root, e.g. with sudo"
            )
        names = list(with_rails[0][1])
        rows = [(t, r) for t, r in with_rails if all(n in r for n in names)]
        return Samples("power", np.array([t for t, _ in rows]), {n: np.array([r[n] for _, r in rows]) for n in names})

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
