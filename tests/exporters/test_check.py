"""``sg2vec-edge check``: each flavour's exports are clean for the targets it serves;
other files get one line per reason they would not parse on the board."""

from __future__ import annotations

import numpy as np
import onnx
import pytest
from conftest import assert_user_error, run_cli
from onnx import TensorProto, helper, numpy_helper

from sg2vec_edge.targets import known_targets, load_target


def _export_for(target: str, default_export, px2_export, legacy_exports):
    onnx_flavour = load_target(target).onnx
    if onnx_flavour.exporter == "dynamo":
        return default_export[0]
    if onnx_flavour.opset == 7:
        return px2_export
    return legacy_exports[onnx_flavour.opset]


@pytest.mark.parametrize("target", known_targets())
def test_every_flavour_is_clean_for_its_targets(target, default_export, px2_export, legacy_exports):
    folder = _export_for(target, default_export, px2_export, legacy_exports)
    result = run_cli("check", "--target", target, str(folder / "sg2vec.onnx"), str(folder / "dpm.onnx"))
    assert result.returncode == 0, result.stdout + result.stderr
    lines = result.stdout.splitlines()
    assert len(lines) == 2 and all(f"clean for {target}" in line for line in lines)


def test_host_flavour_against_px2_names_its_ops(default_export):
    result = run_cli("check", "--target", "px2", str(default_export[0] / "sg2vec.onnx"))
    assert result.returncode == 1 and result.stderr == ""
    lines = result.stdout.splitlines()
    assert any("opset 18: TensorRT 4.x on px2 parses opsets up to 7" in line for line in lines)
    assert any("IR version 10: px2 takes IR version 3 or lower" in line for line in lines)
    # Ops whose meaning changed after opset 7, each named with both versions and its count
    clips = sum(n.op_type == "Clip" for n in onnx.load(str(default_export[0] / "sg2vec.onnx")).graph.node)
    assert any(
        f"op Clip ({clips} nodes) is Clip-13 at opset 18, but TensorRT 4.x on px2 knows Clip-6" in line
        for line in lines
    )
    assert any("op Split (1 node) is Split-18" in line for line in lines)


def _model(nodes, inputs, outputs, initializers=(), opset=7, ir_version=3, domains=()) -> onnx.ModelProto:
    graph = helper.make_graph(nodes, "mine", inputs, outputs, initializer=list(initializers))
    imports = [helper.make_opsetid("", opset), *(helper.make_opsetid(d, 1) for d in domains)]
    return helper.make_model(graph, opset_imports=imports, ir_version=ir_version)


def _write(model: onnx.ModelProto, path) -> str:
    onnx.save(model, str(path))
    return str(path)


def test_own_file_with_what_tensorrt_4_lacks(tmp_path):
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 5, 8])
    ids = helper.make_tensor_value_info("ids", TensorProto.INT64, [1, "n"])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 5, 16])
    w = numpy_helper.from_array(np.zeros((1, 64, 8), np.float32), "w")
    r = numpy_helper.from_array(np.zeros((1, 64, 16), np.float32), "r")
    nodes = [
        helper.make_node("LSTM", ["x", "w", "r"], ["y_all"], hidden_size=16),
        helper.make_node("Less", ["x", "x"], ["less"]),
        helper.make_node("Where", ["less", "x", "x"], ["where"]),
        helper.make_node("TopK", ["x"], ["values", "indices"], k=30, axis=1),
        helper.make_node("Squeeze", ["y_all"], ["y"], axes=[1]),
        helper.make_node("Mish", ["x"], ["mish"], domain="com.example"),
    ]
    inputs = [
        x,
        ids,
        helper.make_tensor_value_info("w", TensorProto.FLOAT, [1, 64, 8]),
        helper.make_tensor_value_info("r", TensorProto.FLOAT, [1, 64, 16]),
    ]
    model = _model(nodes, inputs, [y], [w, r], opset=9, ir_version=4, domains=("com.example",))
    result = run_cli("check", "--target", "px2", _write(model, tmp_path / "mine.onnx"))
    assert result.returncode == 1, result.stdout + result.stderr
    got = result.stdout
    for expected in (
        "opset 9: TensorRT 4.x on px2 parses opsets up to 7",
        "IR version 4: px2 takes IR version 3 or lower",
        "op LSTM (1 node) is not in the op list of px2's importer (TensorRT 4.x)",
        "op Less (1 node) is not in the op list",
        "op Where (1 node) is not in the op list",
        "op com.example.Mish (1 node): TensorRT 4.x's ONNX importer knows the standard domain only",
        "input ids is INT64: TensorRT 4 binds no INT64 tensors",
        "input ids has dynamic dimension(s) n",
        "TopK ",
        "K = 30, but TensorRT 4.x takes K up to 25",
    ):
        assert expected in got, (expected, got)
    assert len(got.splitlines()) == 9  # one line per problem


def test_computed_topk_k_and_wide_int64_and_external_data(tmp_path):
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 8])
    values = helper.make_tensor_value_info("values", TensorProto.FLOAT, [1, 4])
    big = numpy_helper.from_array(np.array([2**40], np.int64), "big")
    nodes = [
        helper.make_node("Shape", ["x"], ["shape"]),
        helper.make_node("Gather", ["shape", "one"], ["k"]),
        helper.make_node("TopK", ["x", "k"], ["values", "indices"], axis=1),
        helper.make_node("Add", ["big", "big"], ["bigger"]),
    ]
    one = numpy_helper.from_array(np.array([1], np.int64), "one")
    model = _model(nodes, [x], [values], [big, one], opset=13, ir_version=7)
    inline = _write(model, tmp_path / "inline.onnx")
    got = run_cli("check", "--target", "jetson-trt8", inline).stdout
    assert "its K is computed, but TensorRT 8.0-8.6 needs a constant K" in got
    assert "INT64 constant big holds values beyond INT32, which TensorRT 8 cannot cast down" in got
    path = tmp_path / "topk.onnx"
    onnx.save(model, str(path), save_as_external_data=True, location="topk.onnx.data", size_threshold=0)
    result = run_cli("check", "--target", "jetson-trt8", str(path))
    assert result.returncode == 1
    assert "weights (e.g. big) are external data: ship a single file" in result.stdout


def test_files_that_are_not_onnx(tmp_path):
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"\x00garbage")
    assert_user_error(run_cli("check", "--target", "px2", str(bad)), f"{bad} is not an ONNX file")
    # onnx.load reads a .json or .txt name as protobuf's JSON or text format: a board runtime reads neither
    for name, text in (("profile.json", '{"schema": "sg2vec-edge.profile/1"}'), ("notes.txt", "not a model")):
        (tmp_path / name).write_text(text)
        assert_user_error(
            run_cli("check", "--target", "px2", str(tmp_path / name)), f"{tmp_path / name} is not an ONNX file"
        )
    assert_user_error(run_cli("check", "--target", "px2", str(tmp_path / "none.onnx")), "cannot read")
    assert_user_error(run_cli("check", "--target", "nowhere", str(bad)), "unknown target 'nowhere'")


@pytest.mark.parametrize(
    "node,input_type,refusal",
    [
        (helper.make_node("Relu", [], ["y"]), TensorProto.FLOAT, "has input size 0 not in range"),
        (helper.make_node("Relu", ["x"], ["y"]), TensorProto.UNDEFINED, "x"),
        (None, TensorProto.FLOAT, "the graph has no outputs"),
    ],
    ids=["a node that names no inputs", "an input of dtype UNDEFINED", "a graph of no nodes and no outputs"],
)
def test_what_the_onnx_checker_refuses_is_reported_not_called_clean(tmp_path, node, input_type, refusal):
    outputs = [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])] if node else []
    model = _model([node] if node else [], [helper.make_tensor_value_info("x", input_type, [1])], outputs,
                   opset=18, ir_version=8)  # fmt: skip
    result = run_cli("check", "--target", "host", _write(model, tmp_path / "m.onnx"), cwd=tmp_path)
    assert result.returncode == 1, result.stdout
    (line,) = result.stdout.splitlines()
    assert refusal in line and (node is None or "the ONNX checker refuses it" in line), line
