"""Energy from samples: hand-computed integrals, counter wraps, idle subtraction."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from sg2vec_edge.meters.energy import (
    MeterDataError,
    Samples,
    Window,
    WindowEnergy,
    counter_energy_j,
    integrate_power_j,
    power_trace,
    summarize,
    unwrap_counter,
    window_energy,
)


def window(start, end, name="run"):
    return Window(name, start, end, start, end)


def test_trapezoid_clipped_to_the_window_by_hand():
    # Power ramps 0 W at t=0 to 10 W at t=10: over [2, 6] the energy is the mean of
    # 2 W and 6 W times 4 s = 16 J.
    times = np.arange(0.0, 11.0)
    assert integrate_power_j(times, times.copy(), 2.0, 6.0) == pytest.approx(16.0)
    # Window edges between samples: [2.5, 3.5] -> mean(2.5, 3.5) * 1 = 3 J.
    assert integrate_power_j(times, times.copy(), 2.5, 3.5) == pytest.approx(3.0)


def test_unwrap_counts_one_range_per_decrease():
    raw = np.array([90, 95, 3, 10, 99, 1])  # two wraps at range 100
    np.testing.assert_array_equal(unwrap_counter(raw, 100), [90, 95, 103, 110, 199, 201])


@settings(max_examples=50, deadline=None)
@given(power=st.floats(0.1, 500), wrap=st.floats(50, 1e4), duration=st.floats(1, 50))
def test_a_wrapping_counter_gives_the_true_energy(power, wrap, duration):
    times = np.linspace(0, duration, 400)
    step_energy = power * (times[1] - times[0])
    assume(step_energy < wrap)  # polled slower than the wrap period: outside the contract
    raw = np.mod(power * times, wrap)
    energy = counter_energy_j(times, unwrap_counter(raw, wrap), 0.0, duration)
    assert energy == pytest.approx(power * duration, rel=1e-9)


def test_window_energy_sums_channels_and_counts_inside_samples():
    times = np.arange(0.0, 10.01, 0.5)
    samples = Samples("power", times, {"A": np.full(times.shape, 2.0), "B": np.full(times.shape, 3.0)})
    result = window_energy(samples, window(1.0, 5.0), ["A", "B"], "test")
    assert result.energy_j == pytest.approx(20.0)
    assert result.power_w == pytest.approx(5.0)
    assert result.samples == 7  # 1.5 ... 4.5 strictly inside


def test_counter_samples_in_microjoules():
    times = np.arange(0.0, 10.01, 0.1)
    raw = np.mod(times * 7.0e6, 2.5e6)  # 7 W, wrapping every 0.36 s
    samples = Samples("counter", times, {"package-0": raw}, counter_scale_j=1e-6, counter_range={"package-0": 2.5e6})
    result = window_energy(samples, window(2.0, 8.0), ["package-0"], "rapl")
    assert result.power_w == pytest.approx(7.0, rel=1e-9)


def test_too_few_samples_says_how_long_to_run():
    times = np.array([0.0, 1.0, 2.0, 3.0])
    samples = Samples("power", times, {"A": np.ones(4)})
    with pytest.raises(MeterDataError, match=r"holds 1 test samples, at least 5 .*\(--idle\)"):
        window_energy(samples, window(0.5, 1.5, "idle"), ["A"], "test")


def test_samples_that_do_not_cover_the_window_are_refused():
    times = np.arange(0.0, 5.0, 0.1)
    samples = Samples("power", times, {"A": np.ones(times.shape)})
    with pytest.raises(MeterDataError, match="do not cover the run window"):
        window_energy(samples, window(1.0, 9.0), ["A"], "test")


def test_net_power_and_energy_per_frame_follow_the_paper():
    # The paper's PX2 sg2vec row: 2.99 W net x 0.4828 ms = 1.44 mJ.
    idle = WindowEnergy(energy_j=50.0, power_w=10.0, samples=50)
    run = WindowEnergy(energy_j=129.9, power_w=12.99, samples=100)
    power, energy = summarize(idle, run, ait_mean_ms=0.4828)
    assert power["net"] == pytest.approx(2.99)
    assert energy["net"] == pytest.approx(1.44, abs=0.005)
    assert energy["gross"] == pytest.approx(12.99 * 0.4828)


@pytest.mark.parametrize(
    "where,bad",
    [("power", np.nan), ("power", np.inf), ("power", -np.inf), ("power", -5.0), ("time", np.nan), ("time", np.inf)],
)
def test_a_sample_that_is_no_physical_reading_is_refused(where, bad):
    times = np.arange(0.0, 10.01, 0.5)
    power = np.full(times.shape, 2.0)
    (power if where == "power" else times)[7] = bad
    with pytest.raises(MeterDataError, match="not a physical reading"):
        window_energy(Samples("power", times, {"A": power}), window(1.0, 9.0), ["A"], "test")


def test_a_falling_counter_is_a_wrap_not_a_bad_sample():
    times = np.arange(0.0, 10.01, 1.0)
    raw = (np.arange(times.size) * 30.0) % 100.0  # 30 units/s, wraps at 100
    samples = Samples("counter", times, {"pkg": raw}, counter_scale_j=1.0, counter_range={"pkg": 100.0})
    assert window_energy(samples, window(1.0, 9.0), ["pkg"], "test").power_w == pytest.approx(30.0)


def test_a_counters_power_trace_by_hand():
    # A RAPL-like counter in uJ wrapping at 5,000,000: 1 W over [0, 1], 1.5 W over [1, 3], then 2 W over
    # [3, 3.5], which takes it to the wrap exactly.
    samples = Samples(
        "counter",
        np.array([0.0, 1.0, 3.0, 3.5]),
        {"package-0": np.array([0, 1_000_000, 4_000_000, 0])},
        counter_scale_j=1e-6,
        counter_range={"package-0": 5_000_000},
    )
    times, watts = power_trace(samples, ["package-0"])
    np.testing.assert_allclose(times, [0.5, 2.0, 3.25])
    np.testing.assert_allclose(watts, [1.0, 1.5, 2.0])
    power = Samples("power", np.array([0.0, 1.0]), {"a": np.array([1.0, 2.0]), "b": np.array([0.5, 0.5])})
    np.testing.assert_array_equal(power_trace(power, ["a", "b"])[1], [1.5, 2.5])


@settings(max_examples=150, deadline=None)
@given(
    steps=st.lists(st.floats(0.01, 2.0), min_size=40, max_size=60),
    watts=st.lists(st.floats(0.0, 500.0), min_size=60, max_size=60),
    counter=st.booleans(),
    first=st.integers(1, 8),
    lengths=st.tuples(st.integers(6, 14), st.integers(6, 14)),
    fractions=st.tuples(st.floats(0, 0.99), st.floats(0, 0.99), st.floats(0, 0.99)),
)
def test_kept_samples_give_every_window_the_same_energy_through_json(steps, watts, counter, first, lengths, fractions):
    """What a profile keeps of a meter's samples (and writes as JSON) gives the idle and
    run windows the energy the whole session's samples give: exactly from power
    readings; from a counter, to rounding (its wraps before the cut are not added)."""
    times = np.cumsum(steps)
    values = np.asarray(watts[: times.size])
    if counter:  # the same power as a uJ counter that wraps
        values = np.mod(np.cumsum(values * 1e6), 7e8).round()
    kind = "counter" if counter else "power"
    samples = Samples(kind, times, {"rail": values, "other": values + 1}, 1e-6 if counter else 1.0,
                      {"rail": 7e8, "other": 7e8} if counter else None)  # fmt: skip
    # Window edges anywhere between samples (or on one), 5 or more samples inside each, samples left over either side.
    at = [first, first + lengths[0], first + lengths[0] + lengths[1]]
    idle_start, idle_end, run_end = (times[i] + f * (times[i + 1] - times[i]) for i, f in zip(at, fractions))
    windows = [window(idle_start, idle_end, "idle"), window(idle_end, run_end)]
    kept = Samples.from_dict(json.loads(json.dumps(samples.kept(windows, ["rail"]).as_dict())))
    assert list(kept.channels) == ["rail"] and kept.times_s.size < times.size
    for w in windows:
        again, whole = window_energy(kept, w, ["rail"], "m"), window_energy(samples, w, ["rail"], "m")
        assert again.samples == whole.samples
        if counter:
            assert again.energy_j == pytest.approx(whole.energy_j, rel=1e-9, abs=1e-9)
        else:
            assert again == whole
