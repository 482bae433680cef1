"""Graph passes applied to every exported ONNX model, each a pure ModelProto -> ModelProto."""

from __future__ import annotations

import numpy as np
import onnx
from onnx import helper, numpy_helper, shape_inference
from onnx.reference import ReferenceEvaluator

# Ops whose output is not a function of their inputs: never fold them.
_NOT_FOLDABLE = {"RandomNormal", "RandomNormalLike", "RandomUniform", "RandomUniformLike", "Multinomial", "Bernoulli"}


def _static_shapes(graph: onnx.GraphProto) -> dict[str, list[int]]:
    shapes = {}
    for info in list(graph.input) + list(graph.value_info) + list(graph.output):
        dims = info.type.tensor_type.shape.dim
        if info.type.tensor_type.HasField("shape") and all(d.HasField("dim_value") for d in dims):
            shapes[info.name] = [d.dim_value for d in dims]
    return shapes


def _evaluate(node: onnx.NodeProto, known: dict, opset_import) -> list:
    """Run one node at the model's opset (a bare node would run at the newest)."""
    names = [name for name in node.input if name]
    graph = helper.make_graph(
        [node],
        "fold",
        [
            helper.make_tensor_value_info(n, helper.np_dtype_to_tensor_dtype(known[n].dtype), known[n].shape)
            for n in names
        ],
        [helper.make_empty_tensor_value_info(o) for o in node.output],
    )
    model = helper.make_model(graph, opset_imports=list(opset_import))
    return ReferenceEvaluator(model).run(None, {n: known[n] for n in names})


def fold_constants(model: onnx.ModelProto) -> onnx.ModelProto:
    """Evaluate every node whose inputs are known before run time.

    With static input shapes this removes the shape arithmetic that exporters emit
    (Shape, Gather, Range, NonZero ... on sizes), leaving constants: TensorRT's
    parsers want it (NVIDIA advises folding before a parse) and TensorRT 4 has no
    importer for most of those ops. Values are computed with ONNX's own reference
    implementation at the model's opset.
    """
    model = shape_inference.infer_shapes(model)
    graph = model.graph
    shapes = _static_shapes(graph)
    known = {init.name: numpy_helper.to_array(init) for init in graph.initializer}
    kept = []
    for node in graph.node:
        foldable = node.domain in ("", "ai.onnx") and node.op_type not in _NOT_FOLDABLE
        if foldable and node.op_type == "Shape" and node.input[0] in shapes and not node.attribute:
            known[node.output[0]] = np.array(shapes[node.input[0]], dtype=np.int64)
        elif foldable and all(name == "" or name in known for name in node.input):
            known.update(zip(node.output, _evaluate(node, known, model.opset_import)))
        else:
            kept.append(node)
    needed = {name for node in kept for name in node.input} | {out.name for out in graph.output}
    initializers = [numpy_helper.from_array(known[name], name) for name in known if name in needed]
    inputs = [i for i in graph.input if i.name not in known]
    folded = helper.make_graph(kept, graph.name, inputs, list(graph.output), initializers)
    result = helper.make_model(folded, opset_imports=list(model.opset_import), ir_version=model.ir_version)
    result.producer_name, result.producer_version = model.producer_name, model.producer_version
    result.functions.extend(model.functions)
    return result


def strip_debug_info(model: onnx.ModelProto) -> onnx.ModelProto:
    """Drop doc strings and per-node metadata (the dynamo exporter records source
    paths there), so that the same model exported anywhere gives the same bytes."""
    model = onnx.ModelProto.FromString(model.SerializeToString())
    model.doc_string = ""
    model.graph.doc_string = ""
    del model.metadata_props[:]
    for node in model.graph.node:
        node.doc_string = ""
        del node.metadata_props[:]
    for value in list(model.graph.input) + list(model.graph.output) + list(model.graph.value_info):
        value.doc_string = ""
        del value.metadata_props[:]
    del model.graph.value_info[:]
    return model


def drop_unused_opset_imports(model: onnx.ModelProto) -> onnx.ModelProto:
    used = {node.domain for node in model.graph.node} | {""}
    model = onnx.ModelProto.FromString(model.SerializeToString())
    imports = [o for o in model.opset_import if o.domain in used or (o.domain == "ai.onnx")]
    del model.opset_import[:]
    model.opset_import.extend(imports)
    return model


def convert_opset(model: onnx.ModelProto, opset: int) -> onnx.ModelProto:
    from onnx import version_converter

    return version_converter.convert_version(model, opset)


def set_ir_version(model: onnx.ModelProto, ir_version: int) -> onnx.ModelProto:
    """Write the model at an older IR version; below IR 4 every initializer must also
    be listed as a graph input (TensorRT 4's parser relies on it)."""
    model = onnx.ModelProto.FromString(model.SerializeToString())
    model.ir_version = ir_version
    if ir_version < 4:
        listed = {i.name for i in model.graph.input}
        for init in model.graph.initializer:
            if init.name not in listed:
                model.graph.input.append(helper.make_tensor_value_info(init.name, init.data_type, list(init.dims)))
    return model
