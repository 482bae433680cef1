"""Graph passes, checked on small graphs against ONNX Runtime on the unfolded model."""

from __future__ import annotations

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

from sg2vec_edge.exporters.onnx_passes import fold_constants, set_ir_version, strip_debug_info


def shape_arithmetic_model() -> onnx.ModelProto:
    """y = x + Range(0, Shape(x)[1]) : folding must turn the right side into a constant."""
    nodes = [
        helper.make_node("Shape", ["x"], ["s"]),
        helper.make_node("Gather", ["s", "one"], ["n"], axis=0),
        helper.make_node("Cast", ["n"], ["nf"], to=TensorProto.FLOAT),
        helper.make_node("Range", ["zero", "nf", "step"], ["r"]),
        helper.make_node("Add", ["x", "r"], ["y"]),
    ]
    graph = helper.make_graph(
        nodes,
        "g",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [2, 4])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [2, 4])],
        [
            numpy_helper.from_array(np.array(1, np.int64), "one"),
            numpy_helper.from_array(np.array(0.0, np.float32), "zero"),
            numpy_helper.from_array(np.array(1.0, np.float32), "step"),
        ],
    )
    graph.node[0].doc_string = "/home/someone/model.py:12"
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])


def run(model: onnx.ModelProto, x: np.ndarray) -> np.ndarray:
    session = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    return session.run(None, {"x": x})[0]


def test_fold_constants_leaves_only_the_data_dependent_op():
    model = shape_arithmetic_model()
    folded = fold_constants(model)
    onnx.checker.check_model(folded, full_check=True)
    assert [n.op_type for n in folded.graph.node] == ["Add"]
    x = np.arange(8, dtype=np.float32).reshape(2, 4)
    np.testing.assert_array_equal(run(folded, x), run(model, x))
    np.testing.assert_array_equal(run(folded, x), x + np.arange(4))


def test_strip_debug_info_drops_source_paths():
    stripped = strip_debug_info(shape_arithmetic_model())
    assert "someone" not in stripped.SerializeToString().decode("latin-1")


def test_ir_3_lists_initializers_as_inputs():
    model = set_ir_version(fold_constants(shape_arithmetic_model()), 3)
    assert model.ir_version == 3
    assert {i.name for i in model.graph.initializer} <= {i.name for i in model.graph.input}
