"""trtexec as a runtime: its parsers on real outputs of several TensorRT versions
(tests/data/trtexec, each with its source), and ``profile --runtime trtexec``
through a stand-in trtexec on PATH that replays them."""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import QUICK, TESTS, assert_user_error, gone, profile_cli, stand_in_trtexec, with_path

from sg2vec_edge.errors import TrtexecError
from sg2vec_edge.profiling import timing
from sg2vec_edge.profiling.runners import trtexec
from sg2vec_edge.profiling.runners.trtexec import failure, parse_averages, parse_times, timed_span, version_of

DATA = TESTS / "data" / "trtexec"
RUN_MS = 60_000.0  # the run the recorded outputs came from: long enough for any of their records


def test_export_times_of_two_runs():
    for name, first in (("trt8-mobilenet-qat.times.json", 0.459041), ("trt8-resnet-a100-fp16.times.json", 0.873472)):
        latencies, computes = parse_times((DATA / name).read_text(), name, RUN_MS)
        assert len(latencies) == 40 and latencies[0] == first
        # both were recorded with --noDataTransfers: h2d = d2h = 0, so latency is compute
        assert latencies == computes


def test_export_times_refuses_what_is_no_timing():
    with pytest.raises(TrtexecError, match="not trtexec's --exportTimes JSON"):
        parse_times("[{", "t.json", RUN_MS)
    with pytest.raises(TrtexecError, match="without finite latencyMs"):
        parse_times('[{"latencyMs": NaN, "computeMs": 1}]', "t.json", RUN_MS)
    with pytest.raises(TrtexecError, match="not positive"):
        parse_times('[{"latencyMs": 0, "computeMs": 0}]', "t.json", RUN_MS)
    with pytest.raises(TrtexecError, match="holds no timed query"):
        parse_times("[]", "t.json", RUN_MS)


def test_averages_of_tensorrt_5_7_and_8_6():
    assert parse_averages((DATA / "trt5-retinanet-xavier.log").read_text(), RUN_MS) == ((55.3944,), 10, "host walltime")
    averages, count, kind = parse_averages((DATA / "trt7-mmaction2.log").read_text(), RUN_MS)
    assert (len(averages), count, kind) == (9, 10, "host latency") and averages[0] == 3.76644
    averages, count, kind = parse_averages((DATA / "trt86-rtdetr.log").read_text(), RUN_MS)
    assert (len(averages), count, kind) == (11, 10, "host latency") and averages[-1] == 5.02892
    with pytest.raises(TrtexecError, match="no per-run averages"):
        parse_averages((DATA / "trt86-parse-failure.log").read_text(), RUN_MS)


def test_versions_from_banners():
    banners = (DATA / "banners.txt").read_text().splitlines()
    assert [version_of(b) for b in banners] == ["8.2.0", "8.2.1", "10.2.0", "10.13.3", None]
    one_digit = banners[1].replace("v8201", "v8")
    with pytest.raises(
        TrtexecError, match=r"gives TensorRT's version as 8, .*RUNNING TensorRT.trtexec \[TensorRT v8\]"
    ):
        version_of(f"[I] === Model Options ===\n{one_digit}")


def test_a_latency_longer_than_the_run_that_timed_it_is_refused_with_its_record_or_line():
    with pytest.raises(TrtexecError, match=r"longer than the 3000 ms run that timed it: \{'latencyMs': 1e\+308"):
        parse_times('[{"latencyMs": 0.5, "computeMs": 0.4}, {"latencyMs": 1e308, "computeMs": 1}]', "t.json", 3000.0)
    line = "[I] Average on 10 runs - GPU latency: 4.46604 ms - Host latency: 1e308 ms (enqueue 2.06006 ms)"
    with pytest.raises(TrtexecError, match=r"within its 3000 ms run: '\[I\] Average on 10 runs"):
        parse_averages(line, 3000.0)


# printProlog's two lines (NVIDIA/TensorRT samples/common/sampleReporting.cpp), which
# TensorRT 7 and later print as the timed run ends; values from a TensorRT 8.2 run.
PROLOG = ["[I] Warmup completed 6 queries over 200 ms", "[I] Timing trace has 126 queries over 3.0734 s"]


def test_the_timed_span_comes_from_what_trtexec_printed_as_it_ran():
    lines = [
        (100.5, "[I] Starting inference"),
        (104.0, PROLOG[0]),
        (104.0, PROLOG[1]),
        (104.1, "[I] === Trace details ==="),
    ]
    span, how = timed_span(lines, 100.0, 104.3)
    assert span == pytest.approx((104.0 - 3.0734, 104.0)) and "timing trace" in how
    # TensorRT 5 prints each average of 10 runs as it completes: the first began 10 runs earlier.
    trt5 = (DATA / "trt5-retinanet-xavier.log").read_text().splitlines()[1]
    span, how = timed_span([(101.0, trt5), (101.6, trt5)], 100.0, 102.0)
    assert span == pytest.approx((101.0 - 0.553944, 101.6)) and "per-run averages" in how
    # Nothing to go by, or a span that does not fit in the process: the whole process, said so.
    assert timed_span([(100.2, "[I] Starting inference")], 100.0, 101.0) == (
        (100.0, 101.0),
        ("the whole trtexec process: it printed no timing trace"),
    )
    assert timed_span([(101.0, PROLOG[1])], 100.0, 101.5)[0] == (100.0, 101.5)


def test_failure_line_says_why():
    line = failure((DATA / "trt86-parse-failure.log").read_text())
    assert "importFallbackPluginImporter: [8] Assertion failed: creator" in line
    # A program's colours and raw bytes never reach the user's terminal; a line that
    # ends in a colon still takes its next one.
    coloured = "\x1b[1;31m[E] [TRT] ModelImporter.cpp:\x1b[0m\n  \x02parse error: \x1b[2KNo importer\x07\n"
    assert failure(coloured) == "[E] [TRT] ModelImporter.cpp: parse error: No importer"


@pytest.fixture
def stand_in(tmp_path):
    """(bin folder with a stand-in trtexec, its fixture folder)."""
    fixture = tmp_path / "fixture"
    fixture.mkdir()
    return stand_in_trtexec(tmp_path), fixture


def _profile(stand_in, default_export, out: Path, replay: dict, *args: str):
    """``profile --runtime trtexec`` of the default sg2vec with the stand-in replaying
    ``replay`` (fixture file name -> recorded file in DATA, or text)."""
    bin_dir, fixture = stand_in
    for name, recorded in replay.items():
        (fixture / name).write_text((DATA / recorded).read_text() if (DATA / recorded).is_file() else recorded)
    export, _ = default_export
    return profile_cli(
        export,
        out,
        "--target",
        "host",
        "--runtime",
        "trtexec",
        "--meter",
        "none",
        "--model",
        "sg2vec",
        *args,
        bin_dir=bin_dir,
        TRTEXEC_FIXTURE=str(fixture),
    )


def _written(result, out: Path) -> dict:
    assert result.returncode == 0, result.stderr
    (path,) = out.glob("sg2vec-trtexec-host-*.json")
    return json.loads(path.read_text())


def _calls(stand_in) -> list[str]:
    return (stand_in[1] / "calls").read_text().splitlines()


def test_profile_with_export_times(stand_in, default_export, tmp_path):
    banner = (DATA / "banners.txt").read_text().splitlines()[1]
    replay = {"help.txt": "trt86-help-options.txt", "run.log": banner, "times.json": "trt8-mobilenet-qat.times.json"}
    result = _profile(stand_in, default_export, tmp_path / "out", replay, "--fp16")
    profile = _written(result, tmp_path / "out")
    recorded = [r["latencyMs"] for r in json.loads((DATA / "trt8-mobilenet-qat.times.json").read_text())]
    assert profile["ait_ms"]["n"] == 40
    assert profile["ait_ms"]["mean"] == pytest.approx(statistics.fmean(recorded), rel=1e-6)
    assert profile["ait_ms"]["p90"] == pytest.approx(sorted(recorded)[35], rel=1e-6)  # nearest rank: the 36th of 40
    assert profile["trtexec"]["version"] == "8.2.1" and profile["trtexec"]["fp16"] is True
    assert "exportTimes" in profile["trtexec"]["timing"]
    assert profile["inputs"]["source"].startswith("trtexec's own random data")
    build, run = _calls(stand_in)[1:]
    assert "--saveEngine=" in build and "--skipInference" in build and "--fp16" in build
    assert "--loadEngine=" in run and "--iterations=20" in run and "--exportTimes=" in run
    assert "TensorRT (trtexec) FP16" in result.stdout


def test_the_run_window_is_the_timed_queries_not_the_engine_load_and_warm_up(stand_in, default_export, tmp_path):
    banner = (DATA / "banners.txt").read_text().splitlines()[1]
    run_log = "\n".join([banner, "[I] Starting inference", PROLOG[0], "[I] Timing trace has 40 queries over 0.5 s"])
    replay = {"help.txt": "trt86-help-options.txt", "run.log": run_log, "times.json": "trt8-mobilenet-qat.times.json"}
    replay["run.sleep"] = "1.0"  # a 200 ms warm-up, then 0.5 s of timed queries, and some slack
    result = _profile(stand_in, default_export, tmp_path / "out", replay)
    profile = _written(result, tmp_path / "out")
    window = profile["windows"]["run"]
    assert window["duration_s"] == pytest.approx(0.5, abs=1e-6)
    assert "timing trace" in profile["trtexec"]["window"]
    assert not [w for w in profile["warnings"] if "no power" in w]
    # Without the prolog, the window is the whole process, and its power is refused with the reason.
    replay["run.log"] = f"{banner}\n[I] Starting inference"
    result = _profile(stand_in, default_export, tmp_path / "out2", replay)
    profile = _written(result, tmp_path / "out2")
    assert profile["windows"]["run"]["duration_s"] > 1.0
    assert [w for w in profile["warnings"] if w.startswith("trtexec did not say when its timed queries ran")]


@pytest.mark.parametrize("step", ["build", "run"])
def test_a_trtexec_that_hangs_is_stopped_with_its_children_at_its_limit(
    stand_in, default_export, tmp_path, monkeypatch, step
):
    monkeypatch.setattr(trtexec, "BUILD_LIMIT_S", 2)
    monkeypatch.setattr(timing, "CHILD_STARTUP_S", 1)  # 10 x --duration 1 + 1 s
    replay = {"help.txt": "trt86-help-options.txt", "run.log": "[I] Starting inference", f"hang-{step}": ""}
    started = time.monotonic()
    result = _profile(stand_in, default_export, tmp_path / "out", replay)
    limit = "2 s (the most an engine build" if step == "build" else "11 s (10 times --duration 1 s, plus 1 s"
    assert_user_error(result, f"trtexec did not finish within {limit}")
    assert time.monotonic() - started < 40
    assert all(gone(int(pid)) for pid in (stand_in[1] / "pids").read_text().split())
    assert not (tmp_path / "out").exists()


def test_a_trtexec_killed_by_a_signal_says_so(stand_in, default_export, tmp_path):
    replay = {"help.txt": "trt86-help-options.txt", "run.log": "[I] Starting inference", "kill-run": ""}
    result = _profile(stand_in, default_export, tmp_path / "out", replay)
    assert_user_error(result, "trtexec could not run", "(killed by SIGKILL)")


def test_ctrl_c_stops_trtexec_and_its_children(stand_in, default_export, tmp_path):
    bin_dir, fixture = stand_in
    for name, text in {"help.txt": (DATA / "trt86-help-options.txt").read_text(), "hang-run": ""}.items():
        (fixture / name).write_text(text)
    command = [sys.executable, "-m", "sg2vec_edge", "profile", "--artifacts", str(default_export[0]), "--out"]
    command += [str(tmp_path / "out"), "--target", "host", "--runtime", "trtexec", "--meter", "none", *QUICK]
    environment = {**os.environ, "PATH": with_path(bin_dir), "TRTEXEC_FIXTURE": str(fixture)}
    process = subprocess.Popen(
        command,
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=environment,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # as a terminal gives it, not a background job
    )
    deadline = time.monotonic() + 120
    while not (fixture / "pids").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    pids = [int(p) for p in (fixture / "pids").read_text().split()]
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130 and "Traceback" not in stderr, stderr
    assert all(gone(pid) for pid in pids)
    assert not (tmp_path / "out").exists()


def test_profile_with_tensorrt_5_averages(stand_in, default_export, tmp_path):
    trt5 = (DATA / "trt5-retinanet-xavier.log").read_text()
    # The 10 queries of its average take 0.55 s: printed after them, as TensorRT 5 prints each average.
    replay = {"help.txt": "trt51-help.txt", "run.log": f"[I] Starting inference\n{trt5}", "run.sleep": "0.7"}
    result = _profile(stand_in, default_export, tmp_path / "out", replay)
    profile = _written(result, tmp_path / "out")
    assert profile["ait_ms"]["mean"] == 55.3944 and profile["ait_ms"]["n"] == 10
    assert profile["ait_ms"]["p90"] is None and profile["latencies_ns"] == []
    assert "per-run averages of 10 queries (host walltime), 1 of them" == profile["trtexec"]["timing"]
    assert "per-run averages, each stamped as it printed it" in profile["trtexec"]["window"]
    assert profile["windows"]["run"]["duration_s"] == pytest.approx(0.5539, abs=1e-3)
    run = _calls(stand_in)[-1]
    assert "--loadEngine=" in run and "--iterations=2" in run and "--avgRuns=10" in run
    assert "AIT 55.3944 ms (n 10)" in result.stdout


def test_model_that_does_not_parse_is_one_line(stand_in, default_export, tmp_path):
    replay = {"help.txt": "trt86-help-options.txt", "build.log": "trt86-parse-failure.log"}
    result = _profile(stand_in, default_export, tmp_path / "out", replay)
    assert_user_error(result, "trtexec could not build an engine from", "Assertion failed: creator")
    assert not (tmp_path / "out").exists()


def test_a_model_trtexec_refuses_stops_the_run_before_any_model_is_measured(stand_in, default_export, tmp_path):
    replay = {"help.txt": "trt86-help-options.txt", "build.log": "trt86-parse-failure.log", "refuse": "dpm.onnx"}
    replay["run.log"] = "[I] Starting inference"
    result = _profile(stand_in, default_export, tmp_path / "out", replay, "--model", "all")
    assert_user_error(result, "trtexec could not build an engine from", "dpm.onnx")
    assert "idle window" not in result.stdout and not (tmp_path / "out").exists()
    assert [c.split()[0] for c in _calls(stand_in)[1:]] == [
        "--onnx=" + str(default_export[0] / n) for n in ("sg2vec.onnx", "dpm.onnx")
    ]


def test_output_that_is_not_utf8_is_read_not_a_traceback(stand_in, default_export, tmp_path):
    bin_dir, fixture = stand_in
    (fixture / "help.txt").write_bytes((DATA / "trt86-help-options.txt").read_bytes() + b"\n\xff\xfe caf\xe9\n")
    (fixture / "run.log").write_bytes(b"[I] Starting inference\n\xc3\x28 \xff\n")
    (fixture / "times.json").write_text((DATA / "trt8-mobilenet-qat.times.json").read_text())
    result = _profile(stand_in, default_export, tmp_path / "out", {})
    assert _written(result, tmp_path / "out")["ait_ms"]["n"] == 40
    (fixture / "times.json").write_bytes(b"[\xff\xfe]")
    result = _profile(stand_in, default_export, tmp_path / "out2", {})
    assert_user_error(result, "is not trtexec's --exportTimes JSON")


def test_missing_trtexec_and_misused_options(default_export, tmp_path):
    export, _ = default_export
    result = profile_cli(
        export, tmp_path / "out", "--target", "host", "--runtime", "trtexec", "--trtexec", str(tmp_path / "nowhere")
    )
    assert_user_error(result, f"no trtexec {tmp_path / 'nowhere'}", "--trtexec")
    result = profile_cli(export, tmp_path / "out", "--target", "host", "--fp16")
    assert_user_error(result, "--fp16 builds a TensorRT engine in half precision: it needs --runtime trtexec")
