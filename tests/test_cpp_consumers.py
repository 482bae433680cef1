"""The C++ consumers in export/cpp load the exported files and match Python."""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO
from sg2vec_edge.padding import pad_graph
from sg2vec_edge.runner import ClipRunner
from sg2vec_edge.scenes import random_clip

SOURCES = REPO / "export" / "cpp"

pytestmark = pytest.mark.skipif(
    not (shutil.which("cmake") and shutil.which("c++")), reason="needs cmake and a C++17 compiler"
)


@pytest.fixture(scope="module")
def consumers(tmp_path_factory):
    import onnxruntime
    import torch.utils

    build = tmp_path_factory.mktemp("cpp")
    options = [f"-DCMAKE_PREFIX_PATH={torch.utils.cmake_prefix_path}", "-DCMAKE_BUILD_TYPE=Release"]
    fetched = subprocess.run(
        [str(SOURCES / "fetch-onnxruntime-headers.sh"), str(build / "ort")], capture_output=True, text=True
    )
    library = glob.glob(os.path.join(os.path.dirname(onnxruntime.__file__), "capi", "libonnxruntime.so.*"))
    if fetched.returncode == 0 and library:
        options += [f"-DONNXRUNTIME_INCLUDE_DIR={build / 'ort' / 'include'}", f"-DONNXRUNTIME_LIBRARY={library[0]}"]
    for command in (["cmake", "-S", str(SOURCES), "-B", str(build), *options], ["cmake", "--build", str(build), "-j2"]):
        done = subprocess.run(command, capture_output=True, text=True)
        assert done.returncode == 0, done.stdout + done.stderr
    return build, fetched


@pytest.fixture(scope="module")
def clip_file(tmp_path_factory, pyg_exports):
    clip = random_clip(np.random.default_rng(21), frames=12, max_users=27)
    path = tmp_path_factory.mktemp("frames") / "frames.bin"
    with open(path, "wb") as handle:
        for graph in clip:
            padded = pad_graph(graph, 32, 12)
            for array in (padded.node_features, padded.node_mask, padded.adjacency):
                handle.write(np.ascontiguousarray(array, dtype=np.float32).tobytes())
    expected = ClipRunner(pyg_exports[8] / "sg2vec.onnx").run_clip(clip)
    return path, expected


def run_consumer(binary: Path, model: Path, frames: Path) -> np.ndarray:
    done = subprocess.run([str(binary), str(model), str(frames)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return np.loadtxt(done.stdout.splitlines(), dtype=np.float64, ndmin=2)


def test_libtorch_consumer_matches_python(consumers, clip_file, pyg_exports):
    build, _ = consumers
    frames, expected = clip_file
    got = run_consumer(build / "sg2vec_torchscript", pyg_exports[8] / "sg2vec.torchscript.pt", frames)
    np.testing.assert_allclose(got, expected, atol=1e-5, rtol=0)


def test_onnxruntime_consumer_matches_python(consumers, clip_file, pyg_exports):
    build, fetched = consumers
    if not (build / "sg2vec_onnxruntime").exists():
        pytest.skip(f"ONNX Runtime headers could not be fetched from Debian: {fetched.stderr.strip()[-200:]}")
    frames, expected = clip_file
    got = run_consumer(build / "sg2vec_onnxruntime", pyg_exports[8] / "sg2vec.onnx", frames)
    np.testing.assert_allclose(got, expected, atol=1e-5, rtol=0)
