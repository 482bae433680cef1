"""The shape every meter has, and the polling loop the RAPL and NVML meters share.

A meter says whether it can be used here (``unavailable()`` returns None, or the
reason and what to do), ``start()``s a sampling session, and ``stop()``s it,
returning raw :class:`~sg2vec_edge.meters.energy.Samples` stamped with the host's
monotonic clock (an external log: its own wall clock). ``channels()`` picks which of
the sampled channels count (rails, zones).

A meter that a board can run declares how it is sampled (``sampling()``: a command,
files polled, a log) and parses what that produced from text (``parse()``), its first
line checked (``check_first_line()``): here, ``start()`` and ``stop()`` run that
declaration with the board side's ``sampling``, as a board's supervisor runs it, and
the same parser reads both. Joules are computed from samples by
:mod:`sg2vec_edge.meters.energy`, never here.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from ..board import children, poller, sampling
from ..errors import MeterDataError, first_line
from .energy import Samples

STOP_GRACE_S = 5.0  # a declared meter asked to stop is killed after this long


class Meter:
    name = "meter"
    covers: tuple[str, ...] = ()  # the devices ("cpu", "gpu") whose power its channels include
    picks_rails = False  # whether --rail chooses among its channels (Tegra's rails)

    def unavailable(self) -> str | None:
        return None

    def sample_period_s(self) -> float | None:
        """Seconds between the samples this meter takes (None: it takes none, or an
        external meter logs at its own rate)."""
        return getattr(self, "interval_s", None)

    def sampling(self) -> dict | None:
        """How this meter is sampled, here and by a board's supervisor (``profile
        --remote``), or None where it samples only in this process: ``{"command":
        [...]}``, a program that prints a line per sample, or ``{"poll": {"root", "files",
        "interval_s"}}``, files read as text every interval (each with ``first_line_s``,
        how long its first line may take, awaited before the idle window, and
        ``tail_s``, how long a line past the run's end is awaited after it); or ``{"log":
        PATH, "grace_s": S}``, an external meter's log."""
        return None

    def check_first_line(self, line: str) -> None:
        """Raise when the first line of a declared command or poll shows it cannot measure."""

    def parse(self, record: dict) -> Samples:
        """The samples of what the declared sampling produced (``{"lines": [[stamp,
        text], ...]}``, or ``{"log": TEXT}``), here or on a board."""
        raise NotImplementedError

    def silent(self, exc: sampling.Silent) -> str:
        """The line for a declared meter that gave no first line here."""
        return f"{exc}: check that it runs on this machine"

    def start(self) -> None:
        spec = self.sampling()
        try:
            self._lines = sampling.start(spec, STOP_GRACE_S)
        except children.CannotRun as exc:
            raise MeterDataError(str(exc)) from None
        except sampling.Silent as exc:
            raise MeterDataError(self.silent(exc)) from None
        try:
            self.check_first_line(self._lines.lines[0][1])
        except BaseException:
            self._lines.stop(STOP_GRACE_S)
            raise

    def stop(self) -> Samples:
        return self.parse(sampling.stop(self._lines, self.sampling(), time.monotonic(), STOP_GRACE_S))

    def channels(self, samples: Samples) -> list[str]:
        """The channels whose sum is the measured power; raises when none fit."""
        return list(samples.channels)

    def describe(self, samples: Samples) -> dict:
        return {"kind": self.name, "rails": self.channels(samples)}


class NullMeter(Meter):
    """``--meter none``: nothing is measured, power and energy stay null."""

    name = "none"

    def start(self) -> None:
        pass

    def stop(self) -> Samples:
        return Samples("power", np.zeros(0), {})


class Poller(poller.Poller):
    """The board side's poller (``board.poller``), its readings as arrays, and a read
    error as a one-line MeterDataError naming ``source``, never a 0."""

    def __init__(
        self,
        read: Callable[[], dict],
        interval_s: float,
        source: str,
        clock: Callable[[], float] = time.monotonic,
    ):
        super().__init__(read, interval_s, clock)
        self.source = source

    def _failed(self, exc: BaseException) -> MeterDataError:
        return MeterDataError(
            f"reading the {self.source} meter failed while sampling ({type(exc).__name__}: {first_line(exc)}): "
            "check the device, or measure with another meter"
        )

    def start(self) -> None:
        try:
            super().start()  # a reading at the very start, so the first window is covered
        except Exception as exc:  # noqa: BLE001 - sysfs, NVML: whatever the reader raises
            raise self._failed(exc) from exc

    def stop(self) -> tuple[np.ndarray, dict]:  # type: ignore[override]
        try:
            times, readings = super().stop()
        except Exception as exc:  # noqa: BLE001 - as in start()
            raise self._failed(exc) from exc
        names = list(readings[0])
        return np.array(times), {n: np.array([r[n] for r in readings], dtype=np.float64) for n in names}
