"""Joules from meter samples: pure functions, the same for every meter.

Power samples (W) are integrated with the trapezoid rule over the piecewise-linear
power curve clipped to the window; cumulative energy counters are unwrapped and
interpolated at the window edges. Meters of this host stamp their samples with the
monotonic clock, so a wall-clock step (NTP) during a window changes nothing; an
external meter's log has only wall-clock times, and is placed against the window's
wall-clock start and its monotonic duration. Idle subtraction and energy per
frame follow the sg2vec paper (net power x AIT) and MLPerf Power (gross, never
idle-subtracted), and both are reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MeterDataError

# Fewer samples than this inside a window cannot describe its power.
MIN_SAMPLES = 5
# No board or PC this tool profiles draws this much: a reading above it is a damaged log.
MAX_POWER_W = 100_000.0


CLOCKS = ("monotonic", "wall")


@dataclass(frozen=True)
class Window:
    name: str
    start_s: float  # host wall clock (time.time()), to place external logs
    end_s: float
    start_monotonic_s: float  # time.monotonic(), to measure
    end_monotonic_s: float

    @property
    def duration_s(self) -> float:
        return self.end_monotonic_s - self.start_monotonic_s

    def edges(self, clock: str) -> tuple[float, float]:
        """(start, end) on ``clock``: a wall-clock step inside the window moves neither."""
        if clock == "monotonic":
            return self.start_monotonic_s, self.end_monotonic_s
        return self.start_s, self.start_s + self.duration_s

    def as_dict(self) -> dict:
        return {
            "start": self.start_s,
            "end": self.end_s,
            "start_monotonic": self.start_monotonic_s,
            "end_monotonic": self.end_monotonic_s,
            "duration_s": self.duration_s,
        }

    @classmethod
    def from_dict(cls, name: str, d: dict) -> "Window":
        return cls(name, d["start"], d["end"], d["start_monotonic"], d["end_monotonic"])


@dataclass(frozen=True)
class Samples:
    """What a meter returns: timestamps on ``clock`` (``monotonic`` for meters of this
    host, ``wall`` for external logs) and, per channel, either instantaneous power
    (``kind="power"``, W) or a cumulative counter (``kind="counter"``, raw units
    with ``counter_scale_j`` joules per unit and ``counter_range`` units per wrap)."""

    kind: str
    times_s: np.ndarray
    channels: dict  # name -> np.ndarray
    counter_scale_j: float = 1.0
    counter_range: dict | None = None  # name -> wrap range, counters only
    clock: str = "monotonic"

    def kept(self, windows: list[Window], channels: list[str]) -> "Samples":
        """What a later analysis of ``windows`` needs of these samples: ``channels``
        only, from the last sample at or before the first window's start to the first
        at or after the last one's end. Every window's energy is the same from them."""
        start = min(w.edges(self.clock)[0] for w in windows)
        end = max(w.edges(self.clock)[1] for w in windows)
        times = np.asarray(self.times_s, dtype=np.float64)
        first = max(int(np.searchsorted(times, start, side="right")) - 1, 0)
        last = min(int(np.searchsorted(times, end, side="left")), times.size - 1)
        span = slice(first, last + 1)
        wraps = {name: r for name, r in (self.counter_range or {}).items() if name in channels}
        return Samples(
            self.kind,
            times[span],
            {name: np.asarray(self.channels[name])[span] for name in channels},
            self.counter_scale_j,
            wraps or None,
            self.clock,
        )

    def as_dict(self) -> dict:
        return {
            "kind": self.kind,
            "clock": self.clock,
            "times_s": np.asarray(self.times_s).tolist(),
            "channels": {name: np.asarray(values).tolist() for name, values in self.channels.items()},
            "counter_scale_j": self.counter_scale_j,
            "counter_range": self.counter_range,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Samples":
        return cls(
            d["kind"],
            np.asarray(d["times_s"], dtype=np.float64),
            {name: np.asarray(values, dtype=np.float64) for name, values in d["channels"].items()},
            d["counter_scale_j"],
            d["counter_range"],
            d["clock"],
        )


def unwrap_counter(raw: np.ndarray, wrap_range: float) -> np.ndarray:
    """A monotonic counter from readings that wrap at ``wrap_range`` (RAPL's
    max_energy_range_uj): every decrease is one wrap. Polling faster than the wrap
    period is the caller's job; a double wrap between reads cannot be seen."""
    raw = np.asarray(raw, dtype=np.float64)
    wraps = np.concatenate([[0], np.cumsum(np.diff(raw) < 0)])
    return raw + wraps * float(wrap_range)


def samples_inside(times_s: np.ndarray, start_s: float, end_s: float) -> int:
    times_s = np.asarray(times_s)
    return int(np.count_nonzero((times_s > start_s) & (times_s < end_s)))


def _check_coverage(times_s: np.ndarray, window: Window, clock: str, meter: str) -> None:
    start, end = window.edges(clock)
    if times_s.size == 0 or times_s[0] > start or times_s[-1] < end:
        span = f"{times_s[0]:.3f} to {times_s[-1]:.3f}" if times_s.size else "no samples"
        raise MeterDataError(
            f"the {meter} samples ({span}) do not cover the {window.name} window "
            f"({start:.3f} to {end:.3f}, {'Unix time' if clock == 'wall' else 'monotonic clock'}): "
            "check the meter's clock offset and that it logged during the whole run"
        )
    inside = samples_inside(times_s, start, end)
    if inside < MIN_SAMPLES:
        period = window.duration_s / max(inside + 1, 1)
        needed = MIN_SAMPLES * period * 1.5
        raise MeterDataError(
            f"the {window.name} window holds {inside} {meter} samples, at least {MIN_SAMPLES} are needed: "
            f"make it last at least {needed:.1f} s (--{'idle' if window.name == 'idle' else 'duration'}) "
            "or sample faster"
        )


def integrate_power_j(times_s: np.ndarray, power_w: np.ndarray, start_s: float, end_s: float) -> float:
    """Energy (J) under the piecewise-linear power curve between start and end."""
    times_s = np.asarray(times_s, dtype=np.float64)
    power_w = np.asarray(power_w, dtype=np.float64)
    inner = (times_s > start_s) & (times_s < end_s)
    t = np.concatenate([[start_s], times_s[inner], [end_s]])
    p = np.concatenate([[np.interp(start_s, times_s, power_w)], power_w[inner], [np.interp(end_s, times_s, power_w)]])
    return float(np.sum((p[1:] + p[:-1]) * np.diff(t)) / 2.0)


def counter_energy_j(times_s: np.ndarray, energy_j: np.ndarray, start_s: float, end_s: float) -> float:
    """Energy (J) from an unwrapped cumulative counter, interpolated at the edges."""
    return float(np.interp(end_s, times_s, energy_j) - np.interp(start_s, times_s, energy_j))


@dataclass(frozen=True)
class WindowEnergy:
    energy_j: float
    power_w: float
    samples: int


def _check_values(times_s: np.ndarray, values: np.ndarray, kind: str, wraps: bool, channel: str, meter: str) -> None:
    """Refuse a sample that is no physical reading: NaN or infinite time or value, a
    time not after the one before, negative power or more than MAX_POWER_W, or a
    counter that falls without a wrap range to explain it."""
    bad = ~np.isfinite(times_s) | ~np.isfinite(values)
    bad[1:] |= ~(np.diff(times_s) > 0)
    if kind == "power":
        bad |= (values < 0) | (values > MAX_POWER_W)
    elif not wraps:
        bad[1:] |= np.diff(values) < 0
    if bad.any():
        index = int(np.argmax(bad))
        raise MeterDataError(
            f"the {meter} samples of {channel} hold {int(bad.sum())} values that are not a physical reading "
            f"(the first, sample {index}: {float(values[index])} at t={float(times_s[index]):.3f}); "
            "the meter log is damaged: fix or re-record it"
        )


def check_samples(samples: Samples, channels: list[str], meter: str) -> None:
    """Refuse ``channels`` of ``samples`` where one holds a value that is no physical reading."""
    if samples.clock not in CLOCKS:
        raise ValueError(f"unknown clock {samples.clock!r}")
    times = np.asarray(samples.times_s, dtype=np.float64)
    for name in channels:
        channel = np.asarray(samples.channels[name], dtype=np.float64)
        _check_values(times, channel, samples.kind, name in (samples.counter_range or {}), name, meter)


def _joules(samples: Samples, name: str) -> np.ndarray:
    """A counter channel as cumulative joules, its wraps undone (inf where a damaged
    scale overflows: the callers refuse what is not finite)."""
    wrap_range = (samples.counter_range or {}).get(name)
    raw = np.asarray(samples.channels[name], dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        return (unwrap_counter(raw, wrap_range) if wrap_range else raw) * samples.counter_scale_j


def power_trace(samples: Samples, channels: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """The sum of ``channels`` as power over time (W): power readings at their times,
    or a counter's mean power over each interval between readings, at its middle."""
    times = np.asarray(samples.times_s, dtype=np.float64)
    if samples.kind == "power":
        return times, sum(np.asarray(samples.channels[name], dtype=np.float64) for name in channels)
    with np.errstate(over="ignore", invalid="ignore"):
        joules = sum(_joules(samples, name) for name in channels)
        return (times[1:] + times[:-1]) / 2, np.diff(joules) / np.diff(times)


def window_energy(samples: Samples, window: Window, channels: list[str], meter: str) -> WindowEnergy:
    """Energy and mean power of ``window`` over the sum of ``channels``."""
    check_samples(samples, channels, meter)
    times = np.asarray(samples.times_s, dtype=np.float64)
    start, end = window.edges(samples.clock)
    _check_coverage(times, window, samples.clock, meter)
    total = 0.0
    for name in channels:
        if samples.kind == "power":
            total += integrate_power_j(times, samples.channels[name], start, end)
        else:
            total += counter_energy_j(times, _joules(samples, name), start, end)
    if not np.isfinite(total):  # finite readings whose sum overflows: no physical log holds them
        raise MeterDataError(f"the {meter} samples sum to a non-finite energy over the {window.name} window")
    # Mean power over the span integrated (on a wall clock, start + duration rounds at 1e-7 s).
    return WindowEnergy(total, total / (end - start), samples_inside(times, start, end))


def summarize(idle: WindowEnergy, run: WindowEnergy, ait_mean_ms: float) -> tuple[dict, dict]:
    """``power_w`` and ``energy_per_frame_mj`` of a profile. W x ms = mJ."""
    net_w = run.power_w - idle.power_w
    power = {"idle": idle.power_w, "run": run.power_w, "net": net_w}
    energy = {"gross": run.power_w * ait_mean_ms, "net": net_w * ait_mean_ms}
    return power, energy
