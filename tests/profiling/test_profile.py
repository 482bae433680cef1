"""``sg2vec-edge profile``, ``table`` and ``energy`` as a user runs them."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import REPO, TESTS, WARM_UP, assert_user_error, export, logging_meter, profile_cli, run_cli

DATA = TESTS / "data" / "tegrastats"


@pytest.fixture(scope="session")
def artifacts(default_export) -> Path:
    return default_export[0]


def profiles_in(folder: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))] if folder.exists() else []


def lines_file(tmp_path: Path, board: str, index: int) -> Path:
    lines = [
        text for text in (DATA / f"{board}.txt").read_text().splitlines() if text.strip() and not text.startswith("#")
    ]
    path = tmp_path / f"{board}-{index}.txt"
    path.write_text(lines[index] + "\n")
    return path


def test_host_profile_without_a_meter(artifacts, tmp_path):
    out = tmp_path / "profiles"
    result = profile_cli(artifacts, out, "--target", "host", "--meter", "none")
    assert result.returncode == 0, result.stderr
    written = profiles_in(out)
    assert sorted(p["model"] for p in written) == ["dpm", "sg2vec"]
    for profile in written:
        assert profile["schema"] == "sg2vec-edge.profile/2"
        assert profile["batch_size"] == 1 and profile["runtime"] == "onnxruntime" and profile["target"] == "host"
        ait = profile["ait_ms"]
        assert ait["n"] >= 20 and ait["n"] == len(profile["latencies_ns"])
        assert ait["p50"] <= ait["p90"] <= ait["p99"]
        assert ait["mean"] == pytest.approx(sum(profile["latencies_ns"]) / ait["n"] / 1e6)
        assert profile["warmup"]["queries"] == 5 and len(profile["warmup"]["latencies_ns"]) == 5
        assert profile["windows"]["run"]["end"] - profile["windows"]["run"]["start"] >= 1.0
        assert profile["windows"]["idle"]["end"] <= profile["windows"]["run"]["start"]
        assert profile["power_w"] is None and profile["energy_per_frame_mj"] is None and profile["meter"] is None
        assert profile["meter_samples"] is None
        assert profile["size_kb"] == profile["artifact"]["bytes"] / 1000
        assert profile["host"]["versions"]["onnxruntime"]
        assert profile["timing"]["intra_op_threads"] == 1
        assert "synthetic" in profile["inputs"]["source"]
    assert {p["params"] for p in written} == {73_949, 688_616}
    assert "| sg2vec | measured" in result.stdout and "| sg2vec | paper" in result.stdout
    assert "UNTRAINED" not in result.stdout  # the bundled weights


@pytest.mark.parametrize("runtime", ["torchscript", "eager"])
def test_other_runtimes(artifacts, tmp_path, runtime):
    out = tmp_path / "profiles"
    result = profile_cli(
        artifacts, out, "--target", "host", "--model", "sg2vec", "--runtime", runtime, "--meter", "none"
    )
    assert result.returncode == 0, result.stderr
    (profile,) = profiles_in(out)
    assert profile["runtime"] == runtime and profile["artifact"]["path"].endswith(".torchscript.pt")


def test_profiles_are_never_overwritten(artifacts, tmp_path):
    out = tmp_path / "profiles"
    for _ in range(2):
        result = profile_cli(
            artifacts,
            out,
            "--target",
            "host",
            "--model",
            "sg2vec",
            "--meter",
            "none",
            "--duration",
            "0.2",
            "--idle",
            "0.1",
            "--warmup",
            "1",
            "--min-queries",
            "5",
            quick=False,
        )
        assert result.returncode == 0, result.stderr
    assert len(list(out.glob("*.json"))) == 2


# Enough sg2vec warm-up queries (a few tenths of a second) that the run window starts
# well after a power step made when the idle window ends.
STEP_WARMUP = ("--warmup", "4000")
INTERVAL_S = 0.05  # the stand-in's --tegrastats-interval


@pytest.mark.parametrize(
    "board,idle_line,run_line,target,rail,counted,idle_w,run_w",
    [
        ("XAVIER_NX", 3, 9, "xavier-nx", None, "VDD_IN", 5.542, 13.671),
        ("NANO", 0, 5, "nano", None, "POM_5V_IN", 0.920, 5.143),
        ("ORIN_NANO", 1, 0, "orin-nano", None, "VDD_IN", 4.824, 12.479),
        ("TX1", 0, 0, "px2", "VDD_IN", "VDD_IN", 2.532, 2.532),  # its one line with rails
    ],
)
def test_tegra_profiles_through_a_stand_in_tegrastats(
    artifacts, tmp_path, tegrastats_bin, board, idle_line, run_line, target, rail, counted, idle_w, run_w
):
    """Real lines of each board: its idle ones until the idle window ends, then a load's:
    each window must count the level that was there, on the target's rail."""
    out, step = tmp_path / "profiles", tmp_path / "step"
    rails = ["--rail", rail] if rail else []
    result = profile_cli(
        artifacts,
        out,
        "--target",
        target,
        "--model",
        "sg2vec",
        "--tegrastats-interval",
        str(round(INTERVAL_S * 1000)),
        *STEP_WARMUP,
        *rails,
        bin_dir=tegrastats_bin,
        at={WARM_UP: step.touch},
        FAKE_TEGRASTATS_LINES=str(lines_file(tmp_path, board, idle_line)),
        FAKE_TEGRASTATS_RUN_LINES=str(lines_file(tmp_path, board, run_line)),
        FAKE_TEGRASTATS_STEP=str(step),
    )
    assert result.returncode == 0, result.stderr
    assert "meter tegrastats" in result.stdout
    assert "warning:" in result.stderr  # an aarch64 board profiled from this x86 host
    (profile,) = profiles_in(out)
    assert profile["target_matches_host"] is False
    power = profile["power_w"]
    assert power["run"] == pytest.approx(run_w, rel=1e-9)
    # The idle window's last stretch runs up to the first line after the step, at most
    # one interval of its 1 s: the trapezoid over it counts at most half of the step.
    assert idle_w - 1e-9 <= power["idle"] <= idle_w + 0.5 * INTERVAL_S * (run_w - idle_w) + 1e-9
    assert power["net"] == pytest.approx(power["run"] - power["idle"], rel=1e-9)
    ait = profile["ait_ms"]["mean"]
    assert profile["energy_per_frame_mj"] == pytest.approx({"gross": run_w * ait, "net": power["net"] * ait})
    assert profile["meter"]["rails"] == [counted]  # the target's module-input rail, or the one named


def test_px2_without_rail_asks_for_it_and_writes_nothing(artifacts, tmp_path, tegrastats_bin):
    out = tmp_path / "profiles"
    result = profile_cli(
        artifacts,
        out,
        "--target",
        "px2",
        "--model",
        "sg2vec",
        "--tegrastats-interval",
        "50",
        bin_dir=tegrastats_bin,
        FAKE_TEGRASTATS_LINES=str(lines_file(tmp_path, "TX1", 0)),
    )
    assert result.returncode == 2
    assert "name the rails to count with --rail" in result.stderr.strip().splitlines()[-1]
    assert "Traceback" not in result.stderr
    assert profiles_in(out) == []


def test_a_rail_that_does_not_exist(artifacts, tmp_path, tegrastats_bin):
    out = tmp_path / "profiles"
    result = profile_cli(
        artifacts,
        out,
        "--target",
        "xavier-nx",
        "--model",
        "dpm",
        "--rail",
        "VDD_GPU",
        "--tegrastats-interval",
        "50",
        bin_dir=tegrastats_bin,
        FAKE_TEGRASTATS_LINES=str(lines_file(tmp_path, "XAVIER_NX", 0)),
    )
    assert_user_error(result, "rail VDD_GPU is not in the tegrastats output (rails: VDD_IN, VDD_CPU_GPU_CV, VDD_SOC)")
    assert "idle window" not in result.stdout  # refused at the meter's first line, before measuring
    assert profiles_in(out) == []


def test_a_live_external_meter_log(artifacts, tmp_path):
    """An external meter logging at 20 Hz while the profile runs: 3 W until the idle
    window ends, then 7.5 W; its wall-clock rows placed against the windows."""
    log = tmp_path / "meter.csv"
    with logging_meter(log, INTERVAL_S) as loaded:
        out = tmp_path / "profiles"
        args = ("--target", "host", "--model", "sg2vec", "--meter", f"csv:{log}", *STEP_WARMUP)
        result = profile_cli(artifacts, out, *args, at={WARM_UP: loaded.set})
    assert result.returncode == 0, result.stderr
    (profile,) = profiles_in(out)
    assert profile["meter"]["kind"] == "csv" and profile["meter"]["format"] == "generic"
    power = profile["power_w"]
    assert power["run"] == pytest.approx(7.5, rel=1e-9)
    # As for tegrastats: the idle window's last stretch may reach the first 7.5 W row.
    # (Rows are stamped to the millisecond: their wall-clock placement is that exact.)
    assert 3.0 - 1e-3 <= power["idle"] <= 3.0 + 0.5 * (INTERVAL_S + 0.01) * 4.5
    assert profile["energy_per_frame_mj"]["gross"] == pytest.approx(7.5 * profile["ait_ms"]["mean"], rel=1e-9)


def later_log(path: Path, windows: dict, power_w, clock_offset_s: float = 0.0) -> Path:
    """A generic-format meter log at 50 Hz over a profile's windows (1 s either side):
    ``power_w(t)`` watts at host time t, stamped by a clock ``clock_offset_s`` off."""
    rows, t = ["timestamp,power"], windows["idle"]["start"] - 1.0
    while t < windows["run"]["end"] + 1.0:
        rows.append(f"{t + clock_offset_s:.3f},{power_w(t)}")
        t += 0.02
    path.write_text("\n".join(rows) + "\n")
    return path


def test_energy_fills_a_finished_profile_from_a_later_log(artifacts, tmp_path):
    out = tmp_path / "profiles"
    result = profile_cli(artifacts, out, "--target", "host", "--model", "dpm", "--meter", "none")
    assert result.returncode == 0, result.stderr
    (path,) = out.glob("*.json")
    windows = json.loads(path.read_text())["windows"]
    # A log collected afterwards, its clock 30 s behind: 3 W during idle, 5 W during the run.
    log = later_log(tmp_path / "later.csv", windows, lambda t: 5.0 if t >= windows["run"]["start"] else 3.0, -30.0)
    result = run_cli("energy", str(path), "--meter", f"csv:{log}", "--csv-offset", "30")
    assert result.returncode == 0, result.stderr
    profile = json.loads(path.read_text())
    assert profile["power_w"]["idle"] == pytest.approx(3.0, rel=0.01)
    assert profile["power_w"]["run"] == pytest.approx(5.0, rel=0.01)
    assert profile["power_w"]["net"] == pytest.approx(2.0, rel=0.02)
    assert profile["energy_per_frame_mj"]["net"] == pytest.approx(profile["power_w"]["net"] * profile["ait_ms"]["mean"])
    assert_user_error(run_cli("energy", str(path), "--meter", f"csv:{log}"), "already has power figures")


@pytest.mark.parametrize(
    "log_text,fragment",
    [
        ("", "is empty"),
        ("timestamp,power\n1,abc\n", "row 2 is malformed"),
        ("timestamp,power\n1.0,3\n2.0,3\n", "do not cover the idle window"),
    ],
)
def test_bad_meter_logs_write_no_profile(artifacts, tmp_path, log_text, fragment):
    log = tmp_path / "meter.csv"
    log.write_text(log_text)
    out = tmp_path / "profiles"
    # Nothing writes the log during the run: no need to wait for it to reach past the end.
    args = ("--target", "host", "--model", "sg2vec", "--meter", f"csv:{log}", "--csv-grace", "0")
    assert_user_error(profile_cli(artifacts, out, *args), fragment)
    assert profiles_in(out) == []


@pytest.mark.parametrize(
    "args,fragment",
    [
        (["--meter", "joulemeter"], "unknown meter 'joulemeter'"),
        (["--meter", "rapl", "--rapl-root", "/nonexistent"], "no powercap tree at /nonexistent"),
        (["--meter", "tegrastats"], "'tegrastats' is not on PATH"),
        (["--target", "tx9000"], "unknown target 'tx9000'"),
        (["--duration", "0"], "must be more than 0 and at most 86400 s, got 0"),
        (["--idle", "-1"], "must be more than 0 and at most 86400 s, got -1"),
        (["--duration", "soon"], "'soon' is not a number"),
        (["--min-queries", "0"], "must be at least 1"),
    ],
)
def test_bad_profile_arguments(artifacts, tmp_path, args, fragment):
    out = tmp_path / "profiles"
    path = {"PATH": "/usr/bin:/bin"} if "tegrastats" in args else {}  # no tegrastats there
    result = profile_cli(artifacts, out, "--target", "host", *args, **path)
    assert_user_error(result, fragment)
    assert profiles_in(out) == []


def test_ctrl_c_in_the_last_model_writes_no_profile_and_nothing_partial(artifacts, tmp_path):
    """A run writes all its profiles or none: Ctrl-C in DPM's run leaves no sg2vec one."""
    out = tmp_path / "profiles"
    (out).mkdir()
    (out / "earlier.json").write_text("{}")  # an earlier run's file: left as it was
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sg2vec_edge",
            "profile",
            "--target",
            "host",
            "--meter",
            "none",
            "--artifacts",
            str(artifacts),
            "--out",
            str(out),
            "--duration",
            "1",
            "--idle",
            "0.5",
            "--warmup",
            "1",
            "--min-queries",
            "5",
            "--model",
            "all",
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # A job started in the background by a shell inherits SIGINT ignored, and Python then
        # installs no KeyboardInterrupt handler: give the child the default, as a terminal would.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    for line in process.stdout:  # sg2vec measured, then DPM's idle window: Ctrl-C there
        if line.startswith("dpm: idle window"):
            break
    time.sleep(0.3)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert sorted(p.name for p in out.iterdir()) == ["earlier.json"]
    assert (out / "earlier.json").read_text() == "{}"


def test_profile_exports_first_when_artifacts_are_missing(tmp_path):
    artifacts, out = tmp_path / "export", tmp_path / "profiles"
    result = profile_cli(artifacts, out, "--target", "host", "--model", "sg2vec", "--meter", "none", "--export-missing")
    assert result.returncode == 0, result.stderr
    assert "exporting them first" in result.stdout
    assert (artifacts / "sg2vec.onnx").is_file() and len(profiles_in(out)) == 1


@pytest.mark.parametrize("runtime", ["onnxruntime", "torchscript"])
def test_the_timed_query_is_the_model_stepped_through_the_clip(artifacts, runtime):
    """The profiler's query i (ONNX Runtime's through I/O bindings made beforehand)
    against the PyTorch model stepped frame by frame: the state carried, and reset
    where the cycle starts the clip again."""
    import numpy as np
    import torch

    from sg2vec_edge.models import registry
    from sg2vec_edge.models.weights import bundled_weights
    from sg2vec_edge.profiling.inputs import model_inputs
    from sg2vec_edge.profiling.runners.python import make_query, open_runtime
    from sg2vec_edge.runtimes.artifacts import read_facts

    path = artifacts / ("sg2vec.onnx" if runtime == "onnxruntime" else "sg2vec.torchscript.pt")
    facts = read_facts(path, "sg2vec")
    feeds = model_inputs(registry.SG2VEC, facts).feeds[:6]
    query = make_query(open_runtime(path, runtime, (), facts, 1), facts, feeds)
    module = bundled_weights("sg2vec").build().eval()  # what the default export holds
    for i in range(2 * len(feeds)):
        if i % len(feeds) == 0:
            h = c = torch.zeros(1, 1, module.config.lstm_dim)
        with torch.inference_mode():
            tensors = [
                torch.from_numpy(feeds[i % len(feeds)][name]) for name in ("node_features", "node_mask", "adjacency")
            ]
            log_probs, h, c = module(*tensors, h, c)
        got = query(i)
        for name, want in (("log_probs", log_probs), ("h1", h), ("c1", c)):
            np.testing.assert_allclose(got[name], want.numpy(), atol=2e-6, rtol=0, err_msg=f"query {i}: {name}")


def test_a_dataset_folder_gives_the_recorded_clip(artifacts, tmp_path):
    """``--clip`` and ``--frames`` take a dataset of ``simulate``/``extract``/``convert``:
    the clip at ``--clip-index`` among those of the model's kind (a frames-only clip
    is no sg2vec clip), each frame a query, each stride-1 window a DPM query."""
    import numpy as np

    from sg2vec_edge.datasets.format import Clip, write_dataset
    from sg2vec_edge.scenegraph.synthetic import random_clip
    from sg2vec_edge.scenegraph.vocabulary import SG_COLLISION

    rng = np.random.default_rng(7)
    images = rng.integers(0, 256, (9, 64, 64), dtype=np.uint8)
    clips = [
        Clip("frames-only", 0, None, None, rng.integers(0, 256, (6, 64, 64), dtype=np.uint8)),
        Clip("both", 1, 8, random_clip(rng, 9, 3), images),
    ]
    write_dataset(tmp_path / "ds", clips, SG_COLLISION, 15, {})
    out = tmp_path / "profiles"
    args = ("--target", "host", "--meter", "none", "--clip", str(tmp_path / "ds"), "--frames", str(tmp_path / "ds"))
    result = profile_cli(artifacts, out, *args, "--clip-index", "0")  # sg2vec's first is "both", DPM's "frames-only"
    assert result.returncode == 0, result.stderr
    inputs = {p["model"]: p["inputs"] for p in profiles_in(out)}
    assert inputs["sg2vec"]["source"] == f"recorded clip both (label 1) of {tmp_path / 'ds'}"
    assert inputs["sg2vec"]["frames"] == 9
    assert inputs["dpm"]["source"] == f"recorded clip frames-only (label 0) of {tmp_path / 'ds'}"
    assert inputs["dpm"]["windows"] == 6 - 4
    beyond = profile_cli(artifacts, tmp_path / "none", *args[:-2], "--model", "sg2vec", "--clip-index", "1")
    assert_user_error(beyond, "holds 1 clip:", "--clip-index must be below 1")
    write_dataset(tmp_path / "frames-only", clips[:1], SG_COLLISION, 15, {})
    no_graphs = profile_cli(
        artifacts, tmp_path / "none", *args[:4], "--model", "sg2vec", "--clip", str(tmp_path / "frames-only")
    )
    assert_user_error(no_graphs, "no clip of the dataset", "has scene graphs")
    assert not (tmp_path / "none").exists()


def test_profile_table_and_energy_of_onnx_files_never_import_torch(artifacts, tmp_path):
    """A board that times ONNX files has ONNX Runtime, NumPy and psutil, not PyTorch
    or the onnx package: the commands run with both made unimportable."""
    blocked = "import sys; [sys.modules.__setitem__(m, None) for m in ('torch', 'onnx', 'onnxscript')]; "

    def run(*args: str) -> subprocess.CompletedProcess:
        code = blocked + f"from sg2vec_edge.cli import main; sys.exit(main({list(args)!r}))"
        return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=300)

    out = tmp_path / "profiles"
    quick = ["--duration", "1", "--idle", "1", "--warmup", "5", "--min-queries", "20"]
    result = run(
        "profile", "--target", "host", "--artifacts", str(artifacts), "--out", str(out), "--meter", "none", *quick
    )
    assert result.returncode == 0, result.stderr
    paths = sorted(out.glob("*.json"))
    assert [json.loads(p.read_text())["model"] for p in paths] == ["dpm", "sg2vec"]
    result = run("table", *map(str, paths))
    assert result.returncode == 0 and "| sg2vec | measured" in result.stdout, result.stderr
    log = later_log(tmp_path / "meter.csv", json.loads(paths[0].read_text())["windows"], lambda t: 4.0)
    result = run("energy", str(paths[0]), "--meter", f"csv:{log}")
    assert result.returncode == 0, result.stderr
    assert json.loads(paths[0].read_text())["power_w"]["run"] == pytest.approx(4.0)


@pytest.mark.parametrize(
    "runtime,name,damage",
    [
        ("onnxruntime", "sg2vec.onnx", "truncated"),
        ("onnxruntime", "sg2vec.onnx", "text"),
        ("torchscript", "sg2vec.torchscript.pt", "truncated"),
    ],
)
def test_a_damaged_artifact_is_one_line_and_writes_nothing(artifacts, tmp_path, runtime, name, damage):
    folder = tmp_path / "artifacts"
    folder.mkdir()
    whole = (artifacts / name).read_bytes()
    (folder / name).write_bytes(whole[: len(whole) // 3] if damage == "truncated" else b"not a model\n")
    out = tmp_path / "profiles"
    result = profile_cli(folder, out, "--target", "host", "--model", "sg2vec", "--runtime", runtime, "--meter", "none")
    assert_user_error(result, f"cannot read {folder / name}", "export it again")
    assert profiles_in(out) == []


@pytest.mark.parametrize("watts", ["nan", "inf", "-5.0"])
def test_energy_refuses_a_log_of_impossible_watts_and_writes_nothing(artifacts, tmp_path, watts):
    out = tmp_path / "profiles"
    assert profile_cli(artifacts, out, "--target", "host", "--model", "sg2vec", "--meter", "none").returncode == 0
    (path,) = out.glob("*.json")
    before = path.read_bytes()
    log = later_log(tmp_path / "bad.csv", json.loads(before)["windows"], lambda t: watts)
    result = run_cli("energy", str(path), "--meter", f"csv:{log}", "--out", str(tmp_path / "filled.json"))
    assert_user_error(result, "not a physical reading")
    assert path.read_bytes() == before and not (tmp_path / "filled.json").exists()


def test_an_n_max_below_the_synthetic_skeleton_is_one_line_and_no_profile(tmp_path):
    artifacts, out = export(tmp_path / "export", "--model", "sg2vec", "--max-nodes", "4"), tmp_path / "profiles"
    result = profile_cli(artifacts, out, "--target", "host", "--model", "sg2vec", "--meter", "none")
    assert_user_error(result, "N_max=4 node slots, fewer than the 5 nodes", "--clip", "--max-nodes 5 or more")
    assert profiles_in(out) == []


# --- the timing's quality warnings (pyperf's checks), on latencies known by hand ----------


def ms(value: float, count: int) -> list[int]:
    """``count`` queries of ``value`` ms, in ns as the timing loop records them."""
    return [round(value * 1e6)] * count


@pytest.mark.parametrize(
    "latencies_ns, expected",
    [
        (ms(1.0, 1024), []),  # no spread at all
        # Half at 0.95, half at 1.05: std 0.05 ms, 5% of the mean 1 ms, and no query 50% away.
        (ms(0.95, 512) + ms(1.05, 512), []),
        # Half at 0.85, half at 1.15: std 0.15 ms, 15% of the mean; the quartiles 0.85 and
        # 1.15 keep every query within 0.4 .. 1.6 ms.
        (
            ms(0.85, 512) + ms(1.15, 512),
            ["latency spread is large: std 0.15 ms is 15% of the mean 1 ms (10% or more): the machine may be busy"],
        ),
        # One query of 1.6 ms among 1,023 of 1 ms: the mean is 1 + 0.6 / 1024 = 1.000586 ms,
        # std 0.6 * sqrt(1023) / 1024 = 0.0187 ms (2%); the slowest is 59.9% above the mean,
        # and with both quartiles at 1 ms it is the one outlier.
        (
            ms(1.0, 1023) + ms(1.6, 1),
            [
                "the slowest query took 1.6 ms, 60% above the mean 1 ms (50% or more away)",
                "1 of 1024 queries (0.1%) are outliers, outside 1 to 1 ms "
                "(the quartiles 1 and 1 ms, 1.5 interquartile ranges out)",
            ],
        ),
        # One of 0.4 ms: the mean is 1 - 0.6 / 1024 = 0.999414 ms, the fastest 60.0% below it.
        (
            ms(1.0, 1023) + ms(0.4, 1),
            [
                "the fastest query took 0.4 ms, 60% below the mean 0.999 ms (50% or more away)",
                "1 of 1024 queries (0.1%) are outliers, outside 1 to 1 ms "
                "(the quartiles 1 and 1 ms, 1.5 interquartile ranges out)",
            ],
        ),
        # 400 of 1 ms, 610 of 1.2 ms, 14 of 2 ms: Q1 (rank 255.75) is 1 ms and Q3 (rank
        # 767.25) 1.2 ms, so the bounds are 1 - 0.3 and 1.2 + 0.3 ms and the 14 slow ones
        # are outliers; the mean is 1160 / 1024 = 1.1328 ms, the mean square 1334.4 / 1024,
        # so std = sqrt(1.303125 - 1.1328125^2) = 0.1409 ms (12.4%); the slowest is 76.6% above.
        (
            ms(1.0, 400) + ms(1.2, 610) + ms(2.0, 14),
            [
                "latency spread is large: std 0.141 ms is 12% of the mean 1.13 ms (10% or more): "
                "the machine may be busy",
                "the slowest query took 2 ms, 77% above the mean 1.13 ms (50% or more away)",
                "14 of 1024 queries (1.4%) are outliers, outside 0.7 to 1.5 ms "
                "(the quartiles 1 and 1.2 ms, 1.5 interquartile ranges out)",
            ],
        ),
        (ms(1.0, 10), ["only 10 timed queries (MLPerf's 2019 SingleStream minimum is 1024)"]),
    ],
    ids=["steady", "5% spread", "15% spread", "one slow query", "one fast query", "all three", "too few"],
)
def test_timing_warnings_follow_pyperfs_checks(latencies_ns, expected):
    from sg2vec_edge.profiling.timing import Measurement

    assert Measurement(tuple(latencies_ns)).warnings() == expected


def test_on_a_filesystem_without_hard_links_profiles_are_still_written_whole(artifacts, tmp_path, monkeypatch):
    """vfat and exFAT (a board's SD card) refuse link() with EPERM: the name is then
    taken by an exclusive create and the staged file renamed onto it."""
    linked = []

    def no_links(source, destination, *args, **kwargs):
        linked.append(destination)
        raise PermissionError(errno.EPERM, "Operation not permitted", str(destination))

    monkeypatch.setattr(os, "link", no_links)
    out = tmp_path / "profiles"
    (out).mkdir()
    taken = out / "sg2vec-onnxruntime-host-20000101T000000Z.json"  # no run is stamped so: stays as it is
    taken.write_text("{}")
    result = profile_cli(artifacts, out, "--target", "host", "--meter", "none")
    assert result.returncode == 0, result.stderr
    assert linked and [p["model"] for p in profiles_in(out) if p] == ["dpm", "sg2vec"]
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == [] and taken.read_text() == "{}"


def test_a_failure_placing_the_second_profile_takes_back_the_first(artifacts, tmp_path, monkeypatch):
    real_link, calls = os.link, []

    def second_fails(source, destination, *args, **kwargs):
        calls.append(destination)
        if len(calls) == 2:
            raise OSError(errno.EIO, "Input/output error", str(destination))
        return real_link(source, destination, *args, **kwargs)

    monkeypatch.setattr(os, "link", second_fails)
    out = tmp_path / "profiles"
    result = profile_cli(artifacts, out, "--target", "host", "--meter", "none")
    assert_user_error(result, "cannot write", "Input/output error")
    assert len(calls) == 2 and not out.exists()  # the folder it made, taken back with the first profile


def test_cpus_pin_the_run_and_are_put_back_after_it(artifacts, tmp_path):
    before = os.sched_getaffinity(0)
    result = profile_cli(artifacts, tmp_path / "out", "--target", "host", "--model", "sg2vec", "--meter", "none",
                         "--cpus", str(min(before)))  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert profiles_in(tmp_path / "out")[0]["timing"]["cpu_affinity"] == [min(before)]
    assert os.sched_getaffinity(0) == before
