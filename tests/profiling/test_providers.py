"""``profile --providers``: ONNX Runtime's execution providers in order, recorded as
run; one this install lacks is an error naming those it has, never a fall-back."""

from __future__ import annotations

import json

import onnxruntime
import pytest
from conftest import assert_user_error, profile_cli


def test_the_providers_that_ran_are_recorded(default_export, tmp_path):
    export, _ = default_export
    result = profile_cli(
        export, tmp_path / "out", "--target", "host", "--meter", "none", "--model", "sg2vec", "--providers", "cpu"
    )
    assert result.returncode == 0, result.stderr
    (path,) = (tmp_path / "out").glob("sg2vec-onnxruntime-host-*.json")
    assert json.loads(path.read_text())["providers"] == ["CPUExecutionProvider"]


@pytest.mark.skipif("CUDAExecutionProvider" in onnxruntime.get_available_providers(), reason="this install has CUDA")
def test_a_provider_this_install_lacks_is_refused(default_export, tmp_path):
    export, _ = default_export
    result = profile_cli(export, tmp_path / "out", "--target", "host", "--providers", "tensorrt,cuda,cpu")
    available = ", ".join(onnxruntime.get_available_providers())
    assert_user_error(result, "has no TensorrtExecutionProvider, CUDAExecutionProvider", f"it has {available}")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "args, message",
    [
        (("--providers", "cpu", "--runtime", "torchscript"), "--providers chooses ONNX Runtime's execution providers"),
        (("--providers", "cpu,,cuda"), "--providers takes names separated by commas"),
        (("--providers", "cpu,CPUExecutionProvider"), "--providers names a provider twice"),
    ],
)
def test_misused_providers(default_export, tmp_path, args, message):
    export, _ = default_export
    assert_user_error(profile_cli(export, tmp_path / "out", "--target", "host", *args), message)
