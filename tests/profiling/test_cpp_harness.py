"""The C++ SingleStream harness (export/cpp): built from the package's sources by the
code profile uses, it matches Python on the same artifacts and inputs, keeps the
protocol, and every way it can fail is one line."""

from __future__ import annotations

import json
import os
import re
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_user_error, profile_cli, run_cli

from sg2vec_edge.models import registry
from sg2vec_edge.profiling import timing
from sg2vec_edge.profiling.runners import cpp_harness, harness_build
from sg2vec_edge.profiling.timing import TimingSettings
from sg2vec_edge.runtimes.clip_runner import ClipRunner
from sg2vec_edge.runtimes.onnx_runtime import OnnxRuntime
from sg2vec_edge.scenegraph.extraction import SKELETON
from sg2vec_edge.scenegraph.padding import DEFAULT_MAX_NODES, scene_graph
from sg2vec_edge.scenegraph.synthetic import random_clip

RUNTIMES = ("cpp-onnxruntime", "cpp-libtorch")
ARTIFACT = {"cpp-onnxruntime": "onnx", "cpp-libtorch": "torchscript.pt"}

pytestmark = [
    pytest.mark.needs_cmake,
    pytest.mark.skipif(not (shutil.which("cmake") and shutil.which("c++")), reason="needs cmake and a C++17 compiler"),
]


@pytest.fixture(scope="module")
def cache(request, tmp_path_factory):
    """A harness cache with both runtimes built, as ``profile`` builds them on first
    use: built into pytest's cache folder, so that later sessions reuse the build while
    the key is the same (sources, library, toolchain), and copied for these tests,
    which damage their copy."""
    pytest_cache = getattr(request.config, "cache", None)  # none under -p no:cacheprovider
    kept = pytest_cache.mkdir("sg2vec-edge-harness") if pytest_cache else tmp_path_factory.mktemp("harness-kept")
    saved = os.environ.get("SG2VEC_EDGE_CACHE")
    os.environ["SG2VEC_EDGE_CACHE"] = str(kept)
    try:
        built = {runtime: harness_build.build(runtime, print) for runtime in RUNTIMES}
    finally:
        if saved is None:
            del os.environ["SG2VEC_EDGE_CACHE"]
        else:
            os.environ["SG2VEC_EDGE_CACHE"] = saved
    root = tmp_path_factory.mktemp("harness-cache")
    shutil.copytree(kept, root, symlinks=True, dirs_exist_ok=True)
    return root, {runtime: root / binary.relative_to(kept) for runtime, binary in built.items()}


def run_harness(binary: Path, model: Path, inputs: Path, *options: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(binary), "--model", str(model), "--inputs", str(inputs), *options],
        capture_output=True,
        text=True,
        timeout=300,
    )


def harness_json(binary: Path, model: Path, inputs: Path, *options: str) -> dict:
    done = run_harness(binary, model, inputs, *options)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    return json.loads(done.stdout)  # stdout holds the JSON and nothing else


QUICK = ("--warmup", "3", "--min-queries", "50", "--duration", "0.001")


@pytest.mark.parametrize("runtime", RUNTIMES)
def test_sg2vec_clip_matches_python_with_state_carried(cache, pyg_exports, tmp_path, runtime):
    _, binaries = cache
    clip = random_clip(np.random.default_rng(21), frames=12, max_users=DEFAULT_MAX_NODES - len(SKELETON))
    inputs = cpp_harness.write_inputs("sg2vec", clip, tmp_path)
    model = pyg_exports[8] / f"sg2vec.{ARTIFACT[runtime]}"
    result = harness_json(binaries[runtime], model, inputs, *QUICK)
    expected = ClipRunner(pyg_exports[8] / "sg2vec.onnx").run_clip(clip)
    np.testing.assert_allclose(np.array(result["outputs"]), expected, atol=1e-5, rtol=0)
    assert len(result["latencies_ns"]) == 50 and len(result["warmup_ns"]) == 3
    assert result["intra_op_threads"] == 1 and result["library_version"]
    window = result["window"]
    assert window["end_steady_ns"] - window["start_steady_ns"] >= sum(result["latencies_ns"])


@pytest.mark.parametrize("runtime", RUNTIMES)
def test_dpm_windows_from_pgm_frames_match_python(cache, default_export, tmp_path, runtime):
    _, binaries = cache
    export, _ = default_export
    windows, _ = registry.DPM.queries.synthetic({})
    windows = windows[:6]
    inputs = cpp_harness.write_inputs("dpm", windows, tmp_path)
    assert len(list(tmp_path.glob("*.pgm"))) == 6 + 4  # stride-1 windows share frames
    result = harness_json(binaries[runtime], export / f"dpm.{ARTIFACT[runtime]}", inputs, *QUICK)
    session = OnnxRuntime(export / "dpm.onnx")
    expected = np.concatenate([session.run({"frames": w[None, :, None].astype(np.float32)})["probs"] for w in windows])
    np.testing.assert_allclose(np.array(result["outputs"]), expected, atol=1e-5, rtol=0)


def test_padding_refuses_what_python_refuses(cache, pyg_exports, tmp_path):
    _, binaries = cache
    graph = scene_graph(np.eye(8, dtype=np.float32)[np.arange(60) % 8], [[0, 1], [1, 2]], [3, 12])
    model = pyg_exports[8] / "sg2vec.onnx"
    too_many = cpp_harness.write_inputs("sg2vec", [graph], tmp_path)
    done = run_harness(binaries["cpp-onnxruntime"], model, too_many, *QUICK)
    assert done.returncode == 2 and done.stdout == ""
    assert "60 nodes but the model was exported for N_max=32: re-export with --max-nodes 60" in done.stderr
    small = scene_graph(np.eye(8, dtype=np.float32)[:3], [[0, 1], [1, 2]], [3, 12])
    bad_relation = cpp_harness.write_inputs("sg2vec", [small], tmp_path)
    done = run_harness(binaries["cpp-onnxruntime"], model, bad_relation, *QUICK)
    assert done.returncode == 2 and "relation id must be a whole number from 0 to 11, not '12'" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "text, message",
    [
        ("not inputs\n", "expected the header 'sg2vec-edge-inputs 1 MODEL'"),
        ("sg2vec-edge-inputs 1 sg2vec\ngraph 1 0\n1 0 0 0 0 0 0 0\n", "the first graph must follow a 'clip' line"),
        ("sg2vec-edge-inputs 1 sg2vec\nclip\ngraph 2 0\n1 0 0 0 0 0 0 0\n", "ends inside a graph's node list"),
        ("sg2vec-edge-inputs 1 sg2vec\nclip\ngraph 1 0\n1 0 nan 0 0 0 0 0\n", "'nan' is not a finite number"),
        ("sg2vec-edge-inputs 1 sg2vec\nclip\ngraph 1 0\n1 0 0\n", "a node has 3 features but the model takes F=8"),
        ("sg2vec-edge-inputs 1 dpm\nwindow a.pgm\n", "these inputs are for dpm, but the model is sg2vec"),
    ],
)
def test_bad_inputs_file_is_one_line(cache, pyg_exports, tmp_path, text, message):
    _, binaries = cache
    inputs = tmp_path / "inputs.txt"
    inputs.write_text(text)
    done = run_harness(binaries["cpp-libtorch"], pyg_exports[8] / "sg2vec.torchscript.pt", inputs, *QUICK)
    assert done.returncode == 2 and done.stdout == ""
    assert len(done.stderr.strip().splitlines()) == 1 and message in done.stderr, done.stderr


def test_bad_pgm_frame_is_one_line(cache, default_export, tmp_path):
    _, binaries = cache
    export, _ = default_export
    (tmp_path / "f.pgm").write_bytes(b"P5\n32 32\n255\n" + bytes(32 * 32))
    inputs = tmp_path / "inputs.txt"
    inputs.write_text("sg2vec-edge-inputs 1 dpm\nwindow f.pgm f.pgm f.pgm f.pgm f.pgm\n")
    done = run_harness(binaries["cpp-onnxruntime"], export / "dpm.onnx", inputs, *QUICK)
    assert done.returncode == 2 and "f.pgm is 32x32, the model takes 64x64 frames" in done.stderr


def test_build_is_cached_by_sources(cache, monkeypatch):
    root, binaries = cache
    monkeypatch.setenv("SG2VEC_EDGE_CACHE", str(root))
    messages = []
    assert harness_build.build("cpp-libtorch", messages.append) == binaries["cpp-libtorch"]
    assert messages == []  # no rebuild, no message


def _profile_cpp(root: Path, export: Path, out: Path, runtime: str, *args: str):
    return profile_cli(
        export, out, "--target", "host", "--runtime", runtime, "--meter", "none", *args, SG2VEC_EDGE_CACHE=str(root)
    )


@pytest.mark.parametrize("runtime", RUNTIMES)
def test_profile_cpp_runtime_end_to_end(cache, default_export, tmp_path, runtime):
    root, _ = cache
    export, _ = default_export
    result = _profile_cpp(root, export, tmp_path / "out", runtime)
    assert result.returncode == 0, result.stderr
    for model in ("sg2vec", "dpm"):
        (path,) = (tmp_path / "out").glob(f"{model}-{runtime}-host-*.json")
        profile = json.loads(path.read_text())
        assert profile["runtime"] == runtime and profile["ait_ms"]["n"] >= 20
        assert len(profile["latencies_ns"]) == profile["ait_ms"]["n"]
        assert profile["harness"]["library"] in ("onnxruntime", "libtorch")
        run = profile["windows"]["run"]
        assert run["end_monotonic"] - run["start_monotonic"] >= sum(profile["latencies_ns"]) / 1e9
    label = "ONNX Runtime from the C++ harness" if runtime == "cpp-onnxruntime" else "LibTorch from the C++ harness"
    assert label in result.stdout


def _replace_binary(binary: Path, script: str) -> Path:
    saved = binary.with_suffix(".saved")
    shutil.copy2(binary, saved)
    binary.write_text(f"#!{sys.executable}\n{script}\n")
    binary.chmod(binary.stat().st_mode | stat.S_IEXEC)
    return saved


@pytest.mark.parametrize(
    "script, message",
    [
        ("import os, signal; os.kill(os.getpid(), signal.SIGSEGV)", "was killed by SIGSEGV"),
        ("print('hello')", "printed 'hello', not its JSON"),
        ("import sys; print('harness_onnxruntime: out of memory', file=sys.stderr); sys.exit(1)", "out of memory"),
        ("import sys; sys.stdout.buffer.write(b'\\xff\\xfe{')", "printed '\ufffd\ufffd{', not its JSON"),
        ("import time; time.sleep(1000)", "harness_onnxruntime did not finish within 11 s (10 times --duration 1 s"),
    ],
)
def test_broken_harness_is_one_line(cache, default_export, tmp_path, monkeypatch, script, message):
    monkeypatch.setattr(timing, "CHILD_STARTUP_S", 1)  # a harness that hangs: stopped 11 s in, not 220 s
    root, binaries = cache
    export, _ = default_export
    saved = _replace_binary(binaries["cpp-onnxruntime"], script)
    try:
        result = _profile_cpp(root, export, tmp_path / "out", "cpp-onnxruntime", "--model", "sg2vec")
    finally:
        shutil.move(saved, saved.with_suffix(""))
    assert_user_error(result, message)
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())


def test_missing_compiler_is_one_line(default_export, tmp_path):
    export, _ = default_export
    bare = tmp_path / "bin"
    bare.mkdir()
    (bare / "python").symlink_to(sys.executable)
    result = run_cli(
        "profile",
        "--target",
        "host",
        "--artifacts",
        str(export),
        "--out",
        str(tmp_path / "out"),
        "--runtime",
        "cpp-libtorch",
        "--meter",
        "none",
        env={"PATH": str(bare), "SG2VEC_EDGE_CACHE": str(tmp_path / "cache"), "CXX": ""},
    )
    assert_user_error(result, "the C++ harness needs cmake and a C++17 compiler", "apt-get install cmake g++")


def test_parse_refuses_a_window_outside_the_child(tmp_path):
    timing = TimingSettings(min_queries=2)
    good = {
        "schema": cpp_harness.HARNESS_SCHEMA,
        "latencies_ns": [5, 6],
        "warmup_ns": [],
        "window": {
            "start_steady_ns": 2_000_000_000,
            "end_steady_ns": 3_000_000_000,
            "start_system_ns": 1,
            "end_system_ns": 2,
        },
        "outputs": [[0.1, 0.2]],
    }
    run = cpp_harness.parse(json.dumps(good), tmp_path / "h", 1, timing.min_queries, (1.0, 4.0))
    assert run.window.duration_s == 1.0 and run.measurement.latencies_ns == (5, 6)
    with pytest.raises(cpp_harness.HarnessError, match="outside its own lifetime"):
        cpp_harness.parse(json.dumps(good), tmp_path / "h", 1, timing.min_queries, (2.5, 4.0))
    with pytest.raises(cpp_harness.HarnessError, match="2 or more whole numbers"):
        cpp_harness.parse(json.dumps({**good, "latencies_ns": [5, -1]}), tmp_path / "h", 1, 2, (1.0, 4.0))
    with pytest.raises(cpp_harness.HarnessError, match="1 rows of finite numbers"):
        cpp_harness.parse(json.dumps({**good, "outputs": [[float("nan"), 1]]}), tmp_path / "h", 1, 2, (1.0, 4.0))


def test_a_harness_that_does_not_compile_is_one_line_with_cmake_s_output_in_a_log(
    cache, default_export, tmp_path, monkeypatch
):
    root, _ = cache
    broken = tmp_path / "cpp"
    shutil.copytree(harness_build.sources(), broken)
    (broken / "inputs.hpp").write_text((broken / "inputs.hpp").read_text() + "\n#error a header broken on purpose\n")
    monkeypatch.setattr(harness_build, "sources", lambda: broken)
    result = _profile_cpp(root, default_export[0], tmp_path / "out", "cpp-onnxruntime", "--model", "sg2vec")
    assert_user_error(
        result, "building the C++ harness for cpp-onnxruntime failed (cmake's output is in", "broken on purpose"
    )
    log = Path(re.search(r"cmake's output is in (\S+)\)", result.stderr).group(1))
    assert "Building CXX object" in log.read_text() and "#error a header broken on purpose" in log.read_text()
