"""SingleStream timing (MLPerf Inference): one query at batch size 1 at a time, the
next issued when the last completes, each one timed on its own so that p90/p99 are
real per-query latencies; the settings of a profile's windows, and what a timed run
gives, wherever it ran (this process, the C++ harness, trtexec)."""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..meters.energy import Window

# MLPerf Inference's 2019 (v0.5) SingleStream minimum of timed queries.
MLPERF_MIN_QUERIES = 1024
# pyperf's stability checks (``pyperf check``, pyperf/_cli.py ``format_checks``): a
# standard deviation of 10% of the mean or more, a minimum or maximum 50% or more away
# from it (pyperf 1.0 raised this from 25%, which warned of most sound runs; a single
# query's maximum is a tail latency, further out still); and, as ``pyperf stats``
# counts them, outliers beyond 1.5 interquartile ranges from the quartiles.
SPREAD_SHARE = 0.10
EXTREME_SHARE = 0.50
OUTLIER_IQRS = 1.5
# A timed child (the C++ harness, trtexec's run) that outlives this many times its
# run window, plus time to load and warm up, has hung: it is stopped.
CHILD_WINDOWS, CHILD_STARTUP_S = 10, 120


@dataclass(frozen=True)
class TimingSettings:
    """A profile's timing protocol; the defaults are the command line's, and the C++
    harness's (``data/cpp/harness.hpp``), which a test holds equal to these."""

    duration_s: float = 10.0
    idle_s: float = 5.0
    warmup_queries: int = 100
    min_queries: int = MLPERF_MIN_QUERIES
    threads: int = 1  # intra-op threads: one query at batch 1 on one core, as on a small board
    cpus: tuple[int, ...] | None = None  # CPU affinity, if set

    @property
    def child_limit(self) -> tuple[float, str]:
        """A timed child's time limit in seconds, and where it comes from."""
        return (
            CHILD_WINDOWS * self.duration_s + CHILD_STARTUP_S,
            f"{CHILD_WINDOWS} times --duration {self.duration_s:g} s, plus {CHILD_STARTUP_S} s to load and warm up: "
            "it hung, or --min-queries takes longer than that; raise --duration or lower --min-queries",
        )

    def as_dict(self) -> dict:
        return {
            "duration_s": self.duration_s,
            "idle_s": self.idle_s,
            "warmup_queries": self.warmup_queries,
            "min_queries": self.min_queries,
            "intra_op_threads": self.threads,
            "cpu_affinity": list(self.cpus) if self.cpus else None,
        }


@dataclass(frozen=True)
class Measurement:
    """Raw per-query latencies (warm-up excluded); statistics are derived."""

    latencies_ns: tuple[int, ...]

    def stats_ms(self) -> dict:
        values = sorted(v / 1e6 for v in self.latencies_ns)
        n = len(values)

        def percentile(percent: int) -> float:
            # Nearest rank, as MLPerf reports: the ceil(percent * n / 100)-th smallest, in
            # integers (0.9 * 10 is 9.000000000000002 in floating point, whose ceil is 10).
            return values[max(0, -(-percent * n // 100) - 1)]

        return {
            "mean": statistics.fmean(values),
            "p50": percentile(50),
            "p90": percentile(90),
            "p99": percentile(99),
            "std": statistics.pstdev(values),
            "min": values[0],
            "max": values[-1],
            "n": n,
        }

    def warnings(self) -> list[str]:
        """Quality notes in the manner of torch.utils.benchmark, by pyperf's checks."""
        notes = []
        stats = self.stats_ms()
        n, mean = stats["n"], stats["mean"]
        if n < MLPERF_MIN_QUERIES:
            notes.append(f"only {n} timed queries (MLPerf's 2019 SingleStream minimum is {MLPERF_MIN_QUERIES})")
        if mean <= 0:
            return notes  # a clock too coarse to see a query: no share of the mean to take
        if stats["std"] >= SPREAD_SHARE * mean:
            notes.append(
                f"latency spread is large: std {stats['std']:.3g} ms is {stats['std'] / mean:.0%} of the mean "
                f"{mean:.3g} ms ({SPREAD_SHARE:.0%} or more): the machine may be busy"
            )
        for name, value in (("fastest", stats["min"]), ("slowest", stats["max"])):
            away = (value - mean) / mean
            if abs(away) >= EXTREME_SHARE:
                notes.append(
                    f"the {name} query took {value:.3g} ms, {abs(away):.0%} {'above' if away > 0 else 'below'} "
                    f"the mean {mean:.3g} ms ({EXTREME_SHARE:.0%} or more away)"
                )
        q1, q3 = np.percentile(np.array(self.latencies_ns) / 1e6, [25, 75])
        low, high = q1 - OUTLIER_IQRS * (q3 - q1), q3 + OUTLIER_IQRS * (q3 - q1)
        outliers = sum(not low <= v / 1e6 <= high for v in self.latencies_ns)
        if outliers:
            notes.append(
                f"{outliers} of {n} queries ({outliers / n:.1%}) are outliers, outside {low:.3g} to {high:.3g} ms "
                f"(the quartiles {q1:.3g} and {q3:.3g} ms, {OUTLIER_IQRS:g} interquartile ranges out)"
            )
        return notes


@dataclass(frozen=True)
class RunAverages:
    """What a benchmark that prints only per-run averages gives (trtexec of TensorRT 4
    and 5): each value the mean of ``runs_per_average`` queries. The mean is exact;
    percentiles and spread of single queries are unknown, so they are None."""

    averages_ms: tuple[float, ...]
    runs_per_average: int
    latencies_ns: tuple = ()

    def stats_ms(self) -> dict:
        unknown = dict.fromkeys(("p50", "p90", "p99", "std", "min", "max"))
        return {
            **unknown,
            "mean": statistics.fmean(self.averages_ms),
            "n": len(self.averages_ms) * self.runs_per_average,
        }

    def warnings(self) -> list[str]:
        return [
            f"only per-run averages ({len(self.averages_ms)} of {self.runs_per_average} queries each): "
            "single-query percentiles and spread are unknown"
        ]


def warm_up(query: Callable[[int], None], count: int, clock: Callable[[], int] = time.perf_counter_ns) -> tuple:
    """Queries 0 .. count-1, timed but kept out of the statistics."""
    latencies = []
    for i in range(count):
        begin = clock()
        query(i)
        latencies.append(clock() - begin)
    return tuple(latencies)


def single_stream(
    query: Callable[[int], None],
    min_queries: int,
    min_duration_s: float,
    first_index: int = 0,
    clock: Callable[[], int] = time.perf_counter_ns,
    progress: Callable[[int, float], None] | None = None,
    progress_every_s: float = 2.0,
) -> Measurement:
    """Run ``query(i)`` from ``first_index`` on until both ``min_queries`` and
    ``min_duration_s`` are reached."""
    latencies = []
    start = clock()
    next_report = start + int(progress_every_s * 1e9)
    i = first_index
    min_duration_ns = int(min_duration_s * 1e9)
    while True:
        begin = clock()
        query(i)
        end = clock()
        latencies.append(end - begin)
        i += 1
        if len(latencies) >= min_queries and end - start >= min_duration_ns:
            break
        if progress and end >= next_report:
            progress(len(latencies), (end - start) / 1e9)
            next_report = end + int(progress_every_s * 1e9)
    return Measurement(tuple(latencies))


@dataclass(frozen=True)
class TimedRun:
    """What a runner's timed run gives: the warm-up, the run and its window, what the
    profile records of how it ran (``facts``), and why the run window's power is not
    the model's, if it is not (``no_power``). ``outputs``: the first output of each
    input, in order, where the runner reports them (the C++ harness)."""

    warmup_ns: tuple[int, ...]
    measurement: Measurement | RunAverages
    window: Window
    facts: dict
    no_power: str = ""
    outputs: np.ndarray | None = None


def timed_window(name: str, action: Callable[[], object]) -> tuple[Window, object]:
    """``action()`` inside a window named ``name``, with its wall-clock and monotonic edges."""
    start, start_mono = time.time(), time.monotonic()
    result = action()
    return Window(name, start, time.time(), start_mono, time.monotonic()), result
