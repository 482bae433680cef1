"""Target files: every shipped one loads; malformed ones are refused with the reason."""

from __future__ import annotations

import hashlib

import pytest

from sg2vec_edge.data import bundled
from sg2vec_edge.errors import TargetError
from sg2vec_edge.targets import known_targets, load_target

GOOD = 'name = "{name}"\ndescription = "d"\narch = "aarch64"\n[onnx]\nexporter = "legacy"\nopset = 13\n'

# The highest ONNX opset each TensorRT's ONNX parser takes, from onnx-tensorrt's release
# branches and NVIDIA's release notes (4.x: opset 7 and IR 3; 10.3: 9 to 20).
TENSORRT_OPSETS = {"4.x": 7, "7.1": 11, "8.0": 13, "8.2": 13, "8.4": 17, "8.5": 17, "8.6": 17, "10.3": 20}
ONNX_RUNTIME_OPSET = 21  # ONNX Runtime 1.20, the oldest the package takes


@pytest.mark.parametrize("name", known_targets())
def test_every_shipped_target_asks_for_what_its_runtime_parses(name):
    """Each board's flavour and ``check`` limit within what its oldest TensorRT (or ONNX
    Runtime, for the host) parses; recorded by name and content, never by path."""
    target = load_target(name)
    oldest = target.tensorrt.split("-")[0] if target.tensorrt else None
    parses = TENSORRT_OPSETS[oldest] if oldest else ONNX_RUNTIME_OPSET
    assert target.onnx.opset <= target.onnx.highest_opset <= parses
    recorded = target.as_dict()
    content = (bundled("targets") / f"{name}.toml").read_bytes()
    assert "path" not in recorded and recorded["sha256"] == hashlib.sha256(content).hexdigest()


def test_shipped_flavours():
    assert (load_target("host").onnx.exporter, load_target("host").onnx.opset) == ("dynamo", 18)
    px2 = load_target("px2").onnx
    assert (px2.exporter, px2.opset, px2.export_opset, px2.ir_version) == ("legacy", 7, 9, 3)
    assert "LSTM" not in px2.allowed_ops and "Where" not in px2.allowed_ops
    assert load_target("jetson-trt8").onnx.opset == 13


def test_a_target_by_path(tmp_path):
    path = tmp_path / "myboard.toml"
    path.write_text(GOOD.format(name="myboard"))
    assert load_target(str(path)).name == "myboard"


@pytest.mark.parametrize(
    "text,message",
    [
        (GOOD.format(name="b") + "colour = 1\n", r"b.toml: unknown key\(s\) onnx.colour"),
        (GOOD.format(name="b").replace('arch = "aarch64"\n', ""), r"missing key\(s\) arch"),
        (GOOD.format(name="b").replace("legacy", "magic"), "exporter must be one of dynamo, legacy"),
        (GOOD.format(name="other"), "must match the file name"),
        ("name = ", "cannot read target file"),
    ],
)
def test_malformed_target_files(tmp_path, text, message):
    path = tmp_path / "b.toml"
    path.write_text(text)
    with pytest.raises(TargetError, match=message):
        load_target(str(path))


def test_unknown_target_lists_the_known_ones():
    with pytest.raises(
        TargetError,
        match="choose one of agx-orin, agx-xavier, host, jetson-trt8, nano, orin-nano, orin-nx, px2, tx2, xavier-nx",
    ):
        load_target("nope")
