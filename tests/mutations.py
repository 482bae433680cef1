"""Corruptions of exported ONNX files, each one way an exporter or a graph pass can
go wrong: graph surgery on the file as written (opset 7 to 18 alike: only Constant,
Mul, Transpose and Gather are inserted, no initializers, so IR 3 files stay valid)."""

from __future__ import annotations

import numpy as np
import onnx
from onnx import helper, numpy_helper


def _copy(model: onnx.ModelProto) -> onnx.ModelProto:
    return onnx.ModelProto.FromString(model.SerializeToString())


def scaled_weight(model: onnx.ModelProto, name: str, factor: float) -> onnx.ModelProto:
    """The initializer ``name`` times ``factor``."""
    model = _copy(model)
    init = next(i for i in model.graph.initializer if i.name == name)
    init.CopyFrom(numpy_helper.from_array(numpy_helper.to_array(init) * np.float32(factor), name))
    return model


def scaled_shape(model: onnx.ModelProto, shape: tuple[int, ...], factor: float) -> onnx.ModelProto:
    """The one initializer of ``shape`` times ``factor``: for weights that export
    folds into one constant under a name of its own (a layer's stacked relation
    and root transforms)."""
    matches = [i.name for i in model.graph.initializer if tuple(i.dims) == shape]
    assert len(matches) == 1, f"initializers of shape {shape}: {matches}"
    return scaled_weight(model, matches[0], factor)


def _rewire_input(model: onnx.ModelProto, name: str, nodes: list, new_name: str) -> onnx.ModelProto:
    """Every consumer of graph input ``name`` reads ``new_name`` instead, which
    ``nodes`` (inserted first) compute from it."""
    model = _copy(model)
    for node in model.graph.node:
        for i, value in enumerate(node.input):
            if value == name:
                node.input[i] = new_name
    for node in reversed(nodes):
        model.graph.node.insert(0, node)
    return model


def _constant(name: str, value: np.ndarray) -> onnx.NodeProto:
    return helper.make_node("Constant", [], [name], value=numpy_helper.from_array(value, name + "_value"))


def swapped_src_dst(model: onnx.ModelProto) -> onnx.ModelProto:
    """adjacency[0, r, dst, src] read as [0, r, src, dst]: messages go the wrong way."""
    node = helper.make_node("Transpose", ["adjacency"], ["adjacency_swapped"], perm=[0, 1, 3, 2])
    return _rewire_input(model, "adjacency", [node], "adjacency_swapped")


def dropped_relation(model: onnx.ModelProto, relation: int, num_relations: int) -> onnx.ModelProto:
    """The edges of one relation never reach the convolutions."""
    keep = np.ones((1, num_relations, 1, 1), np.float32)
    keep[0, relation] = 0.0
    nodes = [
        _constant("relation_keep", keep),
        helper.make_node("Mul", ["adjacency", "relation_keep"], ["adjacency_dropped"]),
    ]
    return _rewire_input(model, "adjacency", nodes, "adjacency_dropped")


def reversed_frames(model: onnx.ModelProto) -> onnx.ModelProto:
    """The DPM window read newest first."""
    nodes = [
        _constant("time_order", np.array([4, 3, 2, 1, 0], np.int64)),
        helper.make_node("Gather", ["frames", "time_order"], ["frames_reversed"], axis=1),
    ]
    return _rewire_input(model, "frames", nodes, "frames_reversed")
