"""trtexec as a runtime: its parsers on real outputs of several TensorRT versions
(tests/data/trtexec, each with its source), and ``profile --runtime trtexec``
through a stand-in trtexec on PATH that replays them."""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path

import pytest
from conftest import assert_user_error, profile_cli

from sg2vec_edge.errors import TrtexecError
from sg2vec_edge.profiling.runners.trtexec import failure, parse_averages, parse_times, version_of

DATA = Path(__file__).parent / "data" / "trtexec"


def test_export_times_of_two_runs():
    for name, first in (("trt8-mobilenet-qat.times.json", 0.459041), ("trt8-resnet-a100-fp16.times.json", 0.873472)):
        latencies, computes = parse_times((DATA / name).read_text(), name)
        assert len(latencies) == 40 and latencies[0] == first
        # both were recorded with --noDataTransfers: h2d = d2h = 0, so latency is compute
        assert latencies == computes


def test_export_times_refuses_what_is_no_timing():
    with pytest.raises(TrtexecError, match="not trtexec's --exportTimes JSON"):
        parse_times("[{", "t.json")
    with pytest.raises(TrtexecError, match="without finite latencyMs"):
        parse_times('[{"latencyMs": NaN, "computeMs": 1}]', "t.json")
    with pytest.raises(TrtexecError, match="not positive"):
        parse_times('[{"latencyMs": 0, "computeMs": 0}]', "t.json")
    with pytest.raises(TrtexecError, match="holds no timed query"):
        parse_times("[]", "t.json")


def test_averages_of_tensorrt_5_7_and_8_6():
    assert parse_averages((DATA / "trt5-retinanet-xavier.log").read_text()) == ((55.3944,), 10, "host walltime")
    averages, count, kind = parse_averages((DATA / "trt7-mmaction2.log").read_text())
    assert (len(averages), count, kind) == (9, 10, "host latency") and averages[0] == 3.76644
    averages, count, kind = parse_averages((DATA / "trt86-rtdetr.log").read_text())
    assert (len(averages), count, kind) == (11, 10, "host latency") and averages[-1] == 5.02892
    with pytest.raises(TrtexecError, match="no per-run averages"):
        parse_averages((DATA / "trt86-parse-failure.log").read_text())


def test_versions_from_banners():
    banners = (DATA / "banners.txt").read_text().splitlines()
    assert [version_of(b) for b in banners] == ["8.2.0", "8.2.1", "10.2.0", "10.13.3", None]


def test_failure_line_says_why():
    line = failure((DATA / "trt86-parse-failure.log").read_text())
    assert "importFallbackPluginImporter: [8] Assertion failed: creator" in line


STAND_IN = """#!{python}
# A stand-in trtexec: replays the recorded outputs in $TRTEXEC_FIXTURE.
import os, pathlib, shutil, sys
fixture = pathlib.Path(os.environ["TRTEXEC_FIXTURE"])
arguments = sys.argv[1:]
with open(fixture / "calls", "a") as calls:
    calls.write(" ".join(arguments) + "\\n")
if "--help" in arguments:
    print((fixture / "help.txt").read_text())
    sys.exit(0)
options = dict(a[2:].split("=", 1) for a in arguments if "=" in a)
if "saveEngine" in options:
    if (fixture / "build.log").exists():
        print((fixture / "build.log").read_text())
        sys.exit(1)
    pathlib.Path(options["saveEngine"]).write_bytes(b"engine")
    sys.exit(0)
print((fixture / "run.log").read_text())
if "exportTimes" in options:
    shutil.copy(fixture / "times.json", options["exportTimes"])
"""


@pytest.fixture
def stand_in(tmp_path):
    """(bin folder with a stand-in trtexec, its fixture folder)."""
    bin_dir, fixture = tmp_path / "bin", tmp_path / "fixture"
    bin_dir.mkdir()
    fixture.mkdir()
    program = bin_dir / "trtexec"
    program.write_text(STAND_IN.format(python=sys.executable))
    program.chmod(0o755)
    return bin_dir, fixture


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


def test_profile_with_tensorrt_5_averages(stand_in, default_export, tmp_path):
    replay = {"help.txt": "trt51-help.txt", "run.log": "trt5-retinanet-xavier.log"}
    result = _profile(stand_in, default_export, tmp_path / "out", replay)
    profile = _written(result, tmp_path / "out")
    assert profile["ait_ms"]["mean"] == 55.3944 and profile["ait_ms"]["n"] == 10
    assert profile["ait_ms"]["p90"] is None and profile["latencies_ns"] == []
    assert "per-run averages of 10 queries (host walltime), 1 of them" == profile["trtexec"]["timing"]
    run = _calls(stand_in)[-1]
    assert "--loadEngine=" in run and "--iterations=2" in run and "--avgRuns=10" in run
    assert "AIT 55.3944 ms (n 10)" in result.stdout


def test_model_that_does_not_parse_is_one_line(stand_in, default_export, tmp_path):
    replay = {"help.txt": "trt86-help-options.txt", "build.log": "trt86-parse-failure.log"}
    result = _profile(stand_in, default_export, tmp_path / "out", replay)
    assert_user_error(result, "trtexec could not build an engine from", "Assertion failed: creator")
    assert not (tmp_path / "out").exists()


def test_missing_trtexec_and_misused_options(default_export, tmp_path):
    export, _ = default_export
    result = profile_cli(
        export, tmp_path / "out", "--target", "host", "--runtime", "trtexec", "--trtexec", str(tmp_path / "nowhere")
    )
    assert_user_error(result, f"no trtexec {tmp_path / 'nowhere'}", "--trtexec")
    result = profile_cli(export, tmp_path / "out", "--target", "host", "--fp16")
    assert_user_error(result, "--fp16 builds a TensorRT engine in half precision: it needs --runtime trtexec")
