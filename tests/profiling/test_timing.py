"""The SingleStream loop and its statistics, on an injected clock: every latency is
known, so the loop's counts and the percentiles are checked exactly against a
sorted-list oracle (MLPerf's nearest rank)."""

from __future__ import annotations

import statistics
from fractions import Fraction

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sg2vec_edge.profiling.timing import single_stream, warm_up


class ScriptedClock:
    """A perf_counter_ns stand-in: each query takes the next scripted latency (ns)."""

    def __init__(self, latencies_ns: list[int]):
        self.now, self.script, self.queries = 0, list(latencies_ns), []

    def __call__(self) -> int:
        return self.now

    def query(self, i: int) -> None:
        self.queries.append(i)
        self.now += self.script[len(self.queries) - 1]


def nearest_rank(values: list[float], q: str) -> float:
    """The smallest value with at least a fraction ``q`` (exact) of the values at or below it."""
    share = Fraction(q)
    return min(v for v in values if Fraction(sum(x <= v for x in values), len(values)) >= share)


@settings(max_examples=200, deadline=None)
@given(latencies=st.lists(st.integers(1, 10**9), min_size=1, max_size=300), min_queries=st.integers(1, 300))
def test_percentiles_are_the_nearest_ranks_of_the_timed_queries(latencies, min_queries):
    clock = ScriptedClock(latencies + [1] * 300)
    measurement = single_stream(clock.query, min(min_queries, len(latencies)), 0.0, clock=clock)
    timed = latencies[: min(min_queries, len(latencies))]
    assert list(measurement.latencies_ns) == timed
    stats = measurement.stats_ms()
    ms = [v / 1e6 for v in timed]
    assert stats["n"] == len(timed)
    for q, key in (("0.5", "p50"), ("0.9", "p90"), ("0.99", "p99")):
        assert stats[key] == nearest_rank(ms, q)
    assert stats["mean"] == pytest.approx(statistics.fmean(ms))
    assert (stats["min"], stats["max"]) == (min(ms), max(ms))
    assert stats["std"] == pytest.approx(statistics.pstdev(ms), abs=1e-12)


def test_p90_of_ten_queries_is_the_ninth():
    clock = ScriptedClock([i * 10**6 for i in range(1, 11)])
    assert single_stream(clock.query, 10, 0.0, clock=clock).stats_ms()["p90"] == 9.0


def test_the_loop_runs_until_both_the_count_and_the_duration_are_reached():
    # 1 ms per query: 20 queries reach the count first, 2 s needs 2,000 of them.
    clock = ScriptedClock([10**6] * 5000)
    assert len(single_stream(clock.query, 20, 2.0, clock=clock).latencies_ns) == 2000
    clock = ScriptedClock([10**6] * 5000)
    assert len(single_stream(clock.query, 3000, 0.5, clock=clock).latencies_ns) == 3000


def test_warm_up_is_timed_apart_and_the_run_goes_on_from_its_last_index():
    clock = ScriptedClock([7, 8, 9] + [10**6] * 10)
    warm = warm_up(clock.query, 3, clock=clock)
    measurement = single_stream(clock.query, 4, 0.0, first_index=len(warm), clock=clock)
    assert warm == (7, 8, 9) and measurement.latencies_ns == (10**6,) * 4
    assert clock.queries == [0, 1, 2, 3, 4, 5, 6]  # the clip's frames continue where the warm-up stopped


def test_the_cpp_harness_defaults_are_the_profilers():
    """One protocol whichever runtime times it: the harness's own defaults (used when it
    runs on its own) are TimingSettings', which the command line's are too."""
    import re

    from sg2vec_edge.cli import build_parser
    from sg2vec_edge.data import bundled
    from sg2vec_edge.profiling.timing import TimingSettings

    header = (bundled("cpp") / "harness.hpp").read_text()
    found = dict(re.findall(r"\b(warmup|min_queries|threads|duration_s) = ([0-9.]+)", header))
    defaults = TimingSettings()
    assert {k: float(v) for k, v in found.items()} == {
        "warmup": defaults.warmup_queries,
        "min_queries": defaults.min_queries,
        "threads": defaults.threads,
        "duration_s": defaults.duration_s,
    }
    args = build_parser().parse_args(["profile", "--target", "host"])
    assert (args.duration, args.idle, args.warmup, args.min_queries, args.threads) == (
        defaults.duration_s,
        defaults.idle_s,
        defaults.warmup_queries,
        defaults.min_queries,
        defaults.threads,
    )
