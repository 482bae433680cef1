"""What a profile file must hold to be read: every field the commands use, checked
for its type and range; the numbers derived from others (net power, energy per frame,
size, the AIT and percentiles of its latencies, the power its kept meter samples give
over its windows) as the profile computed them, so that an edited file is refused,
naming the field."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..errors import MeterDataError, ProfileError
from ..meters.energy import CLOCKS, MAX_POWER_W, Samples, Window, check_samples, power_trace, window_energy
from ..models import registry
from ..util.typed import is_number
from .timing import Measurement

_WINDOW_KEYS = ("start", "end", "start_monotonic", "end_monotonic")


def _check(path: Path, profile: dict, key: str, test, wanted: str, nullable: bool = False):
    """profile[key] (``key`` dotted through nested tables) if ``test`` holds for it."""
    value = profile
    for part in key.split("."):
        if not isinstance(value, Mapping) or part not in value:
            if nullable and value is None:
                return None
            raise ProfileError(f"{path}: no {key}: give a profile file written by 'sg2vec-edge profile'")
        value = value[part]
    if value is None and nullable:
        return None
    if not test(value):
        raise ProfileError(f"{path}: {key} must be {wanted}, not {json.dumps(value)[:40]}: the file is damaged")
    return value


def validate(path: Path, profile) -> dict:
    """``profile`` (a current one, or one ``store`` upgraded), read from ``path``, if it
    holds what a profile must."""
    _check(path, profile, "model", lambda v: v in registry.NAMES, f"one of {', '.join(registry.NAMES)}")
    for key in ("runtime", "target"):
        _check(path, profile, key, lambda v: _line(v) and v != "", "a name")
    _check(path, profile, "ait_ms.mean", lambda v: is_number(v) and v > 0, "a positive number of ms")
    for key in ("p50", "p90", "p99", "std"):  # null where unknown (the paper's, per-run averages)
        if profile["ait_ms"].get(key) is not None:
            _check(path, profile, f"ait_ms.{key}", lambda v: is_number(v) and v >= 0, "a number of ms, 0 or more")
    if profile.get("latencies_ns") is not None:
        _check(path, profile, "latencies_ns", _whole_ns, "a list of whole numbers of ns")
        _agrees_with_its_latencies(path, profile)
    if profile.get("warmup") is not None:
        _check(path, profile, "warmup", lambda v: isinstance(v, dict), "a table")
        if profile["warmup"].get("latencies_ns") is not None:
            _check(path, profile, "warmup.latencies_ns", _whole_ns, "a list of whole numbers of ns")
    _check(path, profile, "size_kb", lambda v: is_number(v) and v > 0, "a positive number", nullable=True)
    if _check(path, profile, "power_w", lambda v: isinstance(v, dict), "a table", nullable=True) is not None:
        for key in ("idle", "run"):
            _check(path, profile, f"power_w.{key}", lambda v: is_number(v) and v >= 0, "watts, 0 or more", True)
        _check(path, profile, "power_w.net", is_number, "a number of watts")
        _check(path, profile, "energy_per_frame_mj", lambda v: isinstance(v, dict), "a table")
        for key in ("gross", "net"):
            _check(path, profile, f"energy_per_frame_mj.{key}", is_number, "a number of mJ", nullable=True)
    if "reference" in profile:
        _quotes_only(path, profile)
    else:
        _agrees_with_itself(path, profile)
    if _check(path, profile, "meter_samples", lambda v: isinstance(v, dict), "a table", nullable=True) is not None:
        _agrees_with_its_samples(path, profile)  # its windows too
    elif profile.get("windows") is not None:
        run_windows(path, profile)
    if "reference" in profile:
        _check(path, profile, "reference.label", _line, "one line of text")
    else:
        _check(path, profile, "host.cpu", _line, "one line of text")
        _check(path, profile, "timing.intra_op_threads", lambda v: isinstance(v, int) and v > 0, "a whole number")
    if profile.get("providers") is not None:
        _check(
            path,
            profile,
            "providers",
            lambda v: isinstance(v, list) and all(_line(p) for p in v),
            "a list of names",
        )
    if profile.get("trtexec") is not None:
        _check(
            path,
            profile,
            "trtexec",
            lambda v: isinstance(v, dict) and isinstance(v.get("fp16"), bool),
            "a table with fp16",
        )
    if profile.get("remote") is not None:  # the table reads it: measured on a board over SSH
        _check(path, profile, "remote", lambda v: isinstance(v, dict), "a table")
        _check(path, profile, "remote.destination", _line, "one line of text")
    for key in ("target_label", "meter.kind"):  # optional: checked where present
        if profile.get(key.split(".")[0]) is not None:
            _check(path, profile, key, _line, "one line of text")
    return profile


# What only a measurement has: a reference profile holds the paper's rounded figures
# (mean AIT, size, net power and energy) and null or nothing in these.
_MEASURED = ("latencies_ns", "warmup", "timing", "windows", "meter_samples", "artifact")
_MEASURED_PARTS = {
    "ait_ms": ("p50", "p90", "p99", "std", "n"),
    "power_w": ("idle", "run"),
    "energy_per_frame_mj": ("gross",),
}


def _quotes_only(path: Path, profile: dict) -> None:
    """Refuse a profile that claims to be the paper's (a ``reference`` block) and holds
    a measurement: its checks would be skipped, and the table would print its figures as
    the paper's."""
    measured = [key for key in _MEASURED if profile.get(key) is not None]
    measured += [
        f"{key}.{part}"
        for key, parts in _MEASURED_PARTS.items()
        for part in parts
        if isinstance(profile.get(key), dict) and profile[key].get(part) is not None
    ]
    if measured:
        raise ProfileError(
            f"{path} has a reference block (the paper's figures) and measured {', '.join(measured[:4])}: a reference "
            "profile holds the paper's figures only; give the profile as 'sg2vec-edge profile' wrote it"
        )


def _agrees_with_itself(path: Path, profile: dict) -> None:
    """A measured profile's derived numbers follow from the others as the profile
    computed them: net power is run minus idle, energy per frame is power x AIT, size is
    the artifact's bytes / 1000 (the paper's rounded figures are not held to this)."""
    stated = []
    if profile.get("power_w") is not None and None not in (profile["power_w"]["idle"], profile["power_w"]["run"]):
        power, energy, mean = profile["power_w"], profile["energy_per_frame_mj"], profile["ait_ms"]["mean"]
        stated += [
            ("power_w.net", power["net"], power["run"] - power["idle"]),
            ("energy_per_frame_mj.gross", energy["gross"], power["run"] * mean),
            ("energy_per_frame_mj.net", energy["net"], power["net"] * mean),
        ]
    if is_number((profile.get("artifact") or {}).get("bytes")) and profile.get("size_kb") is not None:
        stated.append(("size_kb", profile["size_kb"], profile["artifact"]["bytes"] / 1000))
    for key, value, follows in stated:
        if value is None or not math.isclose(value, follows, rel_tol=1e-9, abs_tol=1e-12):
            raise ProfileError(
                f"{path}: {key} is {value}, but the profile's other numbers give {follows:g}: the file was altered; "
                "give the profile as 'sg2vec-edge profile' wrote it"
            )


def _agrees_with_its_samples(path: Path, profile: dict) -> None:
    """The kept meter samples: equal-length lists of numbers on a known clock, each a
    physical reading, the counted channels among them, and giving the windows (checked
    here) the power the profile states (an edited power, window or clock is refused)."""
    numbers = lambda v: isinstance(v, list) and all(is_number(x) for x in v)  # noqa: E731
    _check(path, profile, "meter_samples.kind", lambda v: v in ("power", "counter"), "power or counter")
    _check(path, profile, "meter_samples.clock", lambda v: v in CLOCKS, " or ".join(CLOCKS))
    times = _check(path, profile, "meter_samples.times_s", lambda v: numbers(v) and len(v) >= 2, "2 or more times")
    channels = _check(
        path,
        profile,
        "meter_samples.channels",
        lambda v: isinstance(v, dict) and v and all(numbers(c) and len(c) == len(times) for c in v.values()),
        "a table of lists as long as times_s",
    )
    _check(path, profile, "meter_samples.counter_scale_j", lambda v: is_number(v) and v > 0, "a positive number")
    _check(
        path,
        profile,
        "meter_samples.counter_range",
        lambda v: isinstance(v, dict) and all(is_number(r) and r > 0 for r in v.values()),
        "a table of positive numbers",
        nullable=True,
    )
    rails = _check(
        path,
        profile,
        "meter.rails",
        lambda v: isinstance(v, list) and v and len(set(v)) == len(v) and set(v) <= set(channels),
        "channels of meter_samples, each once",
    )
    meter = _check(path, profile, "meter.kind", _line, "one line of text")
    _check(path, profile, "power_w", lambda v: isinstance(v, dict), "a table")  # its keys: checked above
    windows = {name: Window.from_dict(name, w) for name, w in run_windows(path, profile).items()}
    samples = Samples.from_dict(profile["meter_samples"])
    try:
        check_samples(samples, list(channels), meter)
        _, watts = power_trace(samples, rails)
        if not np.all(np.isfinite(watts) & (watts >= 0) & (watts <= MAX_POWER_W)):
            raise MeterDataError(f"they give a power outside 0 to {MAX_POWER_W:g} W")
        for name, window in windows.items():
            stated = profile["power_w"][name]
            again = window_energy(samples, window, rails, meter).power_w
            if not math.isclose(again, stated, rel_tol=1e-9, abs_tol=1e-12):
                raise MeterDataError(f"they give the {name} window {again:g} W, the profile states {stated:g} W")
    except MeterDataError as exc:
        raise ProfileError(f"{path}: meter_samples: {exc}: the file is damaged or was altered") from exc


# No query of a profile takes a day.
MAX_LATENCY_NS = 86_400 * 10**9


def _whole_ns(value) -> bool:
    return isinstance(value, list) and all(
        isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= MAX_LATENCY_NS for v in value
    )


def _agrees_with_its_latencies(path: Path, profile: dict) -> None:
    """A profile that keeps its per-query latencies (a measured one) has the AIT and
    percentiles they give; an edited statistic is refused."""
    latencies = profile["latencies_ns"]
    if not latencies:
        return
    stats = Measurement(tuple(latencies)).stats_ms()
    for key in ("mean", "p50", "p90", "p99"):
        stated = profile["ait_ms"].get(key)
        if not (stated is not None and math.isclose(stated, stats[key], rel_tol=1e-9)):
            raise ProfileError(
                f"{path}: ait_ms.{key} is {stated if stated is None else format(stated, 'g')} ms, but its "
                f"latencies_ns give {stats[key]:g} ms: the file was altered; give the profile as "
                "'sg2vec-edge profile' wrote it"
            )


def _line(value) -> bool:
    """Text that a table can hold: a string without control characters (a CR or LF
    would break a CSV or Markdown row)."""
    return isinstance(value, str) and value.isprintable()


def run_windows(path: Path, profile: dict) -> dict:
    """The profile's idle and run windows (what ``energy`` places a meter log against)."""
    windows = {}
    for name in ("idle", "run"):
        for key in _WINDOW_KEYS:
            _check(path, profile, f"windows.{name}.{key}", is_number, "a number of seconds")
        window = profile["windows"][name]
        if not window["end_monotonic"] > window["start_monotonic"]:
            raise ProfileError(f"{path}: windows.{name} does not end after it starts: the file is damaged")
        windows[name] = window
    if windows["run"]["start_monotonic"] < windows["idle"]["end_monotonic"]:
        raise ProfileError(f"{path}: windows.run starts before windows.idle ends: the file is damaged")
    return windows
