"""``sg2vec-edge plot`` and ``profile --plot``: each figure's drawn values read back from
its matplotlib objects and held to the profile's numbers, the table's, and the
tegrastats lines the stand-in printed."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import (
    RAPL_IDLE_W,
    RAPL_LOADED_W,
    REPO,
    TESTS,
    WARM_UP,
    assert_user_error,
    profile_cli,
    run_cli,
    run_in_new_interpreter,
    running_rapl,
    stand_in_tegrastats,
)
from matplotlib.colors import to_rgba

from sg2vec_edge.meters.energy import Samples, Window, window_energy
from sg2vec_edge.profiling.store import load_profile
from sg2vec_edge.report import figures
from sg2vec_edge.report.table import render

TEGRASTATS = TESTS / "data" / "tegrastats" / "XAVIER_NX.txt"
OLD = sorted((TESTS / "data" / "profiles").glob("*.json"))  # profile/1, see its SOURCES.md
REFERENCE = sorted((REPO / "profiles" / "reference").glob("*.json"))
IDLE_LINE, RUN_LINE = 3, 9  # Xavier NX lines at VDD_IN 5542 mW and 13671 mW


def board_lines() -> list[str]:
    return [line for line in TEGRASTATS.read_text().splitlines() if line.strip() and not line.startswith("#")]


def vdd_in_w(line: str) -> float:
    return int(re.search(r"VDD_IN (\d+)mW", line).group(1)) / 1000


@pytest.fixture(scope="module")
def metered(default_export, tmp_path_factory) -> Path:
    """An sg2vec profile on the Xavier NX target through the stand-in tegrastats: the
    idle line's power until the warm-up, the loaded line's after."""
    folder = tmp_path_factory.mktemp("metered")
    lines = board_lines()
    for name, index in (("idle.txt", IDLE_LINE), ("run.txt", RUN_LINE)):
        (folder / name).write_text(lines[index] + "\n")
    out, step = folder / "profiles", folder / "step"
    result = profile_cli(
        default_export[0],
        out,
        "--target",
        "xavier-nx",
        "--model",
        "sg2vec",
        "--tegrastats-interval",
        "50",
        "--warmup",
        "4000",
        bin_dir=stand_in_tegrastats(folder),
        at={WARM_UP: step.touch},
        FAKE_TEGRASTATS_LINES=str(folder / "idle.txt"),
        FAKE_TEGRASTATS_RUN_LINES=str(folder / "run.txt"),
        FAKE_TEGRASTATS_STEP=str(step),
    )
    assert result.returncode == 0, result.stderr
    (path,) = out.glob("*.json")
    return path


@pytest.fixture(scope="module")
def unmetered(default_export, tmp_path_factory) -> tuple[Path, list[Path], str]:
    """``profile --plot`` of both models on this host without a meter: the folder, the
    two profiles (sg2vec's first) and what it printed."""
    out = tmp_path_factory.mktemp("unmetered") / "profiles"
    result = profile_cli(default_export[0], out, "--target", "host", "--meter", "none", "--plot")
    assert result.returncode == 0, result.stderr
    paths = sorted(out.glob("*.json"), key=lambda p: not p.name.startswith("sg2vec"))
    return out, paths, result.stdout


def drawn(profiles: list[Path], figure: str, references: bool = False):
    """The figure ``plot`` would draw of ``profiles``, as matplotlib's Figure."""
    named = [(p.stem, load_profile(p)) for p in profiles]
    refs = [load_profile(p) for p in REFERENCE] if references else []
    planned, _ = figures.plan(named, refs, (figure,), asked=True)
    (item,) = planned
    return item.draw()


def by_gid(figure, gid: str):
    found = [a for axes in figure.axes for a in axes.get_children() if a.get_gid() == gid]
    assert len(found) == 1, (gid, found)
    return found[0]


def x_extent(span) -> tuple[float, float]:
    """Where an axvspan begins and ends in data coordinates."""
    return span.get_x(), span.get_x() + span.get_width()


def test_a_profile_keeps_its_meter_samples_and_they_give_its_power(metered):
    profile = json.loads(metered.read_text())
    kept = profile["meter_samples"]
    assert profile["schema"] == "sg2vec-edge.profile/2"
    assert list(kept["channels"]) == ["VDD_IN"] and kept["clock"] == "monotonic" and kept["kind"] == "power"
    lines = board_lines()
    # Every sample is a line the stand-in printed, both levels are there, in order.
    levels = [vdd_in_w(lines[IDLE_LINE]), vdd_in_w(lines[RUN_LINE])]
    watts = kept["channels"]["VDD_IN"]
    assert set(watts) == set(levels) and watts == sorted(watts, key=levels.index)
    # Kept from the last sample before the idle window to the first after the run window.
    windows = {n: Window.from_dict(n, profile["windows"][n]) for n in ("idle", "run")}
    times = kept["times_s"]
    assert times[0] <= windows["idle"].start_monotonic_s < times[1]
    assert times[-2] < windows["run"].end_monotonic_s <= times[-1]
    # A re-analysis from the file alone gives the profile's figures exactly.
    samples = Samples.from_dict(kept)
    for name in ("idle", "run"):
        again = window_energy(samples, windows[name], ["VDD_IN"], "tegrastats")
        assert again.power_w == profile["power_w"][name]
        assert again.energy_j == profile["meter"]["window_energy_j"][name]
        assert again.samples == profile["meter"]["samples"][name]


def test_the_latency_figure_draws_every_query_in_order_with_the_warm_up_marked(unmetered):
    _, (path, _), _ = unmetered
    profile = json.loads(path.read_text())
    figure = drawn([path], "latency")
    warmup, timed = by_gid(figure, "warmup"), by_gid(figure, "timed")
    count = profile["warmup"]["queries"]
    assert list(warmup.get_ydata()) == [v / 1e6 for v in profile["warmup"]["latencies_ns"]]
    assert list(timed.get_ydata()) == [v / 1e6 for v in profile["latencies_ns"]]
    assert list(timed.get_xdata()) == list(range(count + 1, count + 1 + profile["ait_ms"]["n"]))
    assert list(by_gid(figure, "mean").get_ydata()) == [profile["ait_ms"]["mean"]] * 2
    assert x_extent(by_gid(figure, "warmup-span")) == (0.5, count + 0.5)
    axes = figure.axes[0]
    assert "ms" in axes.get_ylabel() and axes.get_yscale() == "log"


def test_the_distribution_overlays_profiles_and_marks_their_own_statistics(unmetered):
    _, paths, _ = unmetered
    paths = [*paths, OLD[0]]  # an old-schema profile among them
    figure = drawn(paths, "distribution")
    assert figure.axes[0].get_xscale() == "log"
    for path in paths:
        profile = json.loads(path.read_text())
        cdf = by_gid(figure, f"cdf:{path.stem}")
        assert list(cdf.get_xdata()) == sorted(v / 1e6 for v in profile["latencies_ns"])
        assert cdf.get_ydata()[-1] == 1.0
        for statistic in ("mean", "p50", "p90", "p99"):
            value = profile["ait_ms"][statistic]
            assert list(by_gid(figure, f"{statistic}:{path.stem}").get_xdata()) == [value]
            assert by_gid(figure, f"{statistic}-text:{path.stem}").get_text() == f"{statistic} {value:,.4f}"


def test_the_power_trace_draws_the_samples_and_the_profiles_window_powers(metered):
    profile = json.loads(metered.read_text())
    figure = drawn([metered], "power")
    kept, windows = profile["meter_samples"], profile["windows"]
    begin = windows["idle"]["start_monotonic"]
    trace = by_gid(figure, "trace")
    assert list(trace.get_ydata()) == kept["channels"]["VDD_IN"]
    assert np.allclose(trace.get_xdata(), np.array(kept["times_s"]) - begin, rtol=0, atol=1e-12)
    for name in ("idle", "run"):
        segment = by_gid(figure, f"{name}-mean").get_segments()[0]
        assert list(segment[:, 1]) == [profile["power_w"][name]] * 2
        edges = windows[name]["start_monotonic"] - begin, windows[name]["end_monotonic"] - begin
        assert x_extent(by_gid(figure, f"{name}-span")) == pytest.approx(edges, abs=1e-9)
    text = by_gid(figure, "window-powers").get_text()
    power, energy = profile["power_w"], profile["energy_per_frame_mj"]
    assert f"idle {power['idle']:.3f} W, run (gross) {power['run']:.3f} W, net {power['net']:.3f} W" in text
    assert f"gross {energy['gross']:.3f} mJ, net {energy['net']:.3f} mJ" in text
    assert figure.axes[0].get_ylabel() == "power (W)"


def table_cells(text: str) -> dict[tuple[str, str, str], str]:
    """(model label, source, target) -> AIT cell, and (model, source, "energy") -> the
    energy cell, from the Markdown table."""
    lines = [line for line in text.splitlines() if line.startswith("| ")]
    header = [h.strip() for h in lines[0].strip("|").split(" | ")]
    cells = {}
    for line in lines[1:]:
        row = dict(zip(header, (c.strip() for c in line.strip("|").split(" | "))))
        for column, value in row.items():
            if column.endswith(" AIT (ms)") and value != "-":
                cells[row["Model"], row["Source"], column.removesuffix(" AIT (ms)")] = value
        cells[row["Model"], row["Source"], "energy"] = row["Energy/frame (mJ)"]
    return cells


def test_the_comparison_figure_shows_the_tables_numbers_and_ratios(unmetered, metered):
    _, paths, _ = unmetered
    paths = [*paths, metered]
    figure = drawn(paths, "comparison", references=True)
    profiles = [load_profile(p) for p in [*paths, *REFERENCE]]
    table = render(profiles)
    cells = table_cells(table)
    ait_axes, energy_axes = figure.axes
    checked = {"ait": 0, "energy": 0, "ratio": 0, "alone": 0}
    for number in range(len(ait_axes.patches)):
        try:
            setting = by_gid(figure, f"setting:{number}").get_text().replace("\n", " ")
        except AssertionError:
            break
        source, target, meter = re.fullmatch(r"(.*), on (\S+?)(?:, meter (\S+))?", setting).groups()
        assert (meter is None) == source.startswith("paper")  # a measured setting names its meter
        for model, label in (("sg2vec", "sg2vec"), ("dpm", "DPM")):
            bars = [b for b in ait_axes.patches if b.get_gid() == f"{number}:{model}"]
            if not bars:
                continue
            quoted = source.startswith("paper")
            assert bars[0].get_facecolor() == to_rgba(figures.QUOTED if quoted else figures.MEASURED)
            assert f"{bars[0].get_height():,.4f}" == cells[label, source, target]
            checked["ait"] += 1
            energy = [b for b in energy_axes.patches if b.get_gid() == f"{number}:{model}"]
            if energy:
                assert f"{energy[0].get_height():,.2f}" == cells[label, source, "energy"]
                checked["energy"] += 1
        for kind in ("speed", "energy"):
            found = [t for t in figure.axes[0 if kind == "speed" else 1].texts if t.get_gid() == f"{kind}:{number}"]
            if found and found[0].get_text().startswith("no ratio"):
                assert found[0].get_text() == "no ratio:\nno DPM of this setting"
                assert f"no ratio for sg2vec of {source} on {target} (runtime onnxruntime, meter {meter})" in table
                checked["alone"] += 1
            elif found:
                assert found[0].get_text().replace("\n(", " (") in table
                checked["ratio"] += 1
    # The paper's pc and px2 pairs, the measured pair and the metered sg2vec; the energies of the paper's
    # px2 pair and of the metered one; the speed-ups of three pairs and the px2 energy saving; the
    # metered sg2vec without a DPM.
    assert checked == {"ait": 7, "energy": 3, "ratio": 4, "alone": 1}
    assert "92.8% less energy per frame" in [t.get_text() for t in energy_axes.texts]


def test_profile_plot_writes_the_figures_beside_the_profiles(unmetered):
    out, (sg2vec, dpm), stdout = unmetered
    names = sorted(p.name for p in out.glob("*.png"))
    assert names == sorted(
        [f"{sg2vec.stem}-latency.png", f"{dpm.stem}-latency.png"]
        + [f"{sg2vec.stem}+1-distribution.png", f"{sg2vec.stem}+1-comparison.png"]
    )
    assert all((out / n).read_bytes().startswith(b"\x89PNG\r\n\x1a\n") for n in names)
    assert f"note: no power figure of {sg2vec.stem}: it has no meter samples" in stdout


@pytest.mark.parametrize("fmt,magic", [("png", b"\x89PNG"), ("svg", b"<?xml"), ("pdf", b"%PDF-")])
def test_each_format_and_the_same_bytes_from_the_same_profile(metered, tmp_path, fmt, magic):
    runs = []
    for attempt in ("first", "second"):
        result = run_cli("plot", str(metered), "--figure", "power", "--format", fmt, "--out", str(tmp_path / attempt))
        assert result.returncode == 0, result.stderr
        (written,) = (tmp_path / attempt).iterdir()
        assert written.name == f"{metered.stem}-power.{fmt}"
        runs.append(written.read_bytes())
    assert runs[0].startswith(magic) and runs[0] == runs[1]


def test_old_schema_profiles_are_read_and_drawn_as_far_as_they_go(tmp_path):
    copies = [shutil.copy(p, tmp_path) for p in OLD]
    result = run_cli("plot", *map(str, copies), "--out", str(tmp_path / "figures"))
    assert result.returncode == 0, result.stderr
    assert "which kept no meter samples" in result.stdout
    kinds = sorted(p.name.rsplit("-", 1)[1] for p in (tmp_path / "figures").iterdir())
    assert kinds == ["comparison.png", "distribution.png", "latency.png", "latency.png"]
    # Its power figures are in the table as they were: 1.97 W net.
    assert "| 1.97 |" in run_cli("table", *map(str, copies)).stdout
    sg2vec = next(p for p in copies if "sg2vec" in Path(p).name)
    assert_user_error(
        run_cli("plot", sg2vec, "--figure", "power", "--out", str(tmp_path / "power")),
        "it was written as sg2vec-edge.profile/1, which kept no meter samples",
    )
    assert not (tmp_path / "power").exists()


def test_energy_on_an_old_profile_writes_the_new_schema_with_its_samples(tmp_path):
    old = next(p for p in OLD if p.name.startswith("dpm"))
    windows = json.loads(old.read_text())["windows"]
    rows, t = ["timestamp,power"], windows["idle"]["start"] - 1
    while t < windows["run"]["end"] + 1:
        rows.append(f"{t:.3f},{4.0 if t >= windows['run']['start'] else 2.5}")
        t += 0.01
    (tmp_path / "log.csv").write_text("\n".join(rows) + "\n")
    new = tmp_path / "new.json"
    result = run_cli("energy", str(old), "--meter", f"csv:{tmp_path / 'log.csv'}", "--out", str(new))
    assert result.returncode == 0, result.stderr
    profile = json.loads(new.read_text())
    assert profile["schema"] == "sg2vec-edge.profile/2" and profile["meter_samples"]["clock"] == "wall"
    assert set(profile["meter_samples"]["channels"]["power"]) == {2.5, 4.0}
    # The log runs 1 s either side of the windows: kept are the rows inside them and one either side.
    start = Window.from_dict("idle", windows["idle"]).edges("wall")[0]
    end = Window.from_dict("run", windows["run"]).edges("wall")[1]
    inside = sum(start < float(row.split(",")[0]) < end for row in rows[1:])
    assert len(profile["meter_samples"]["times_s"]) == inside + 2
    result = run_cli("plot", str(new), "--figure", "power", "--out", str(tmp_path / "figures"))
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "figures" / "new-power.png").is_file()


def test_without_matplotlib_plot_and_profile_plot_say_which_extra(tmp_path, default_export):
    blocker = tmp_path / "blocker"
    blocker.mkdir()
    (blocker / "matplotlib.py").write_text(
        "raise ModuleNotFoundError(\"No module named 'matplotlib'\", name='matplotlib')\n"
    )
    env = {"PYTHONPATH": str(blocker)}
    result = run_in_new_interpreter("plot", str(OLD[0]), "--out", str(tmp_path / "figures"), env=env)
    assert_user_error(result, "plot needs matplotlib", "pip install 'sg2vec-edge[plot]'")
    args = ("--target", "host", "--meter", "none", "--artifacts", str(default_export[0]), "--out", str(tmp_path / "p"))
    result = run_in_new_interpreter("profile", *args, "--plot", env=env)
    assert_user_error(result, "profile needs matplotlib", "pip install 'sg2vec-edge[plot]'")
    assert "idle window" not in result.stdout
    assert not (tmp_path / "figures").exists() and not (tmp_path / "p").exists()


def test_a_rapl_profile_keeps_its_counters_and_draws_their_power(default_export, tmp_path):
    """A counter meter: the raw counters of the package and of psys (reported apart)
    are kept, wraps and all, and the trace is their power between readings."""
    out = tmp_path / "profiles"
    with running_rapl(tmp_path / "powercap", 3_000_000) as loaded:  # wraps every 0.3 s at 10 W
        result = profile_cli(
            default_export[0],
            out,
            "--target",
            "host",
            "--model",
            "sg2vec",
            "--meter",
            "rapl",
            "--rapl-root",
            str(tmp_path / "powercap"),
            "--warmup",
            "4000",
            at={WARM_UP: loaded.set},
        )
    assert result.returncode == 0, result.stderr
    (path,) = out.glob("*.json")
    profile = json.loads(path.read_text())
    kept = profile["meter_samples"]
    assert kept["kind"] == "counter" and kept["counter_scale_j"] == 1e-6
    assert sorted(kept["channels"]) == ["package-0", "psys"] and kept["counter_range"]["package-0"] == 3_000_000
    assert any(b < a for a, b in zip(kept["channels"]["package-0"], kept["channels"]["package-0"][1:]))  # a wrap
    figure = drawn([path], "power")
    trace = by_gid(figure, "trace").get_ydata()
    idle, run = RAPL_IDLE_W["package-0"], RAPL_LOADED_W["package-0"]
    # Between readings of one level, the power is that level (to the counter's whole microjoules and the poll's timing).
    assert np.mean(np.isclose(trace, idle, rtol=0.1) | np.isclose(trace, run, rtol=0.1)) > 0.9
    assert np.isclose(trace, idle, rtol=0.1).sum() >= 5 and np.isclose(trace, run, rtol=0.1).sum() >= 5
    assert list(by_gid(figure, "run-mean").get_segments()[0][:, 1]) == [profile["power_w"]["run"]] * 2


def test_a_rail_at_zero_watts_and_names_of_thousands_of_characters_draw_without_a_warning(metered, tmp_path):
    """matplotlib warns (a stray stderr line) of a flat zero axis or a layout that does
    not fit; pytest fails on a warning from this package's lines."""
    profile = json.loads(metered.read_text())
    zero = {**profile["meter_samples"], "channels": {"VDD_IN": [0.0] * len(profile["meter_samples"]["times_s"])}}
    profile.update(
        meter_samples=zero,
        power_w={"idle": 0.0, "run": 0.0, "net": 0.0},
        energy_per_frame_mj={"gross": 0.0, "net": 0.0},
        target_label="x" * 5000,
        host={**profile["host"], "cpu": "CPU " * 800},
    )
    path = tmp_path / ("long" * 50 + ".json")  # room left for "-distribution.png" in 255 bytes
    path.write_text(json.dumps(profile))
    result = run_cli("plot", str(path), "--out", str(tmp_path / "figures"))
    assert result.returncode == 0 and result.stderr == "", result.stderr
    assert len(list((tmp_path / "figures").iterdir())) == 4
    for figure in ("latency", "distribution", "power", "comparison"):
        drawn([path], figure, references=True).savefig(tmp_path / f"{figure}.png")  # drawn and laid out
