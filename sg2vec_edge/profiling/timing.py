"""SingleStream timing (MLPerf Inference): one query at batch size 1 at a time, the
next issued when the last completes, each one timed on its own so that p90/p99 are
real per-query latencies."""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass
from typing import Callable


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
        """Quality notes in the manner of torch.utils.benchmark."""
        notes = []
        stats = self.stats_ms()
        if stats["n"] < 1024:
            notes.append(f"only {stats['n']} timed queries (MLPerf's 2019 SingleStream minimum is 1024)")
        if stats["std"] > 0.5 * stats["mean"]:
            notes.append(
                f"latency spread is large (std {stats['std']:.3g} ms vs mean {stats['mean']:.3g} ms): "
                "the machine may be busy"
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
