"""Write a model as ONNX in a target's flavour, and check what was written."""

from __future__ import annotations

import io
import logging
import warnings

import onnx

from ..models.specs import ModelSpec
from ..targets import OnnxFlavour, Target
from . import onnx_passes
from .check import check_model, default_opset


def _trace(module, sample: tuple, spec: ModelSpec, flavour: OnnxFlavour) -> onnx.ModelProto:
    import torch

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # exporter chatter (deprecations, tracer notes) is not the user's business
        if flavour.exporter == "dynamo":
            logging.getLogger("torch.onnx").setLevel(logging.ERROR)
            program = torch.onnx.export(
                module,
                sample,
                dynamo=True,
                opset_version=flavour.exporter_opset,
                external_data=False,
                input_names=spec.input_names,
                output_names=spec.output_names,
                optimize=True,
                verbose=False,
            )
            return program.model_proto
        buffer = io.BytesIO()
        torch.onnx.export(
            module,
            sample,
            buffer,
            dynamo=False,
            opset_version=flavour.exporter_opset,
            input_names=spec.input_names,
            output_names=spec.output_names,
            do_constant_folding=True,
        )
        return onnx.load_from_string(buffer.getvalue())


def export_onnx(module, sample: tuple, spec: ModelSpec, flavour: OnnxFlavour) -> onnx.ModelProto:
    """Trace ``module`` on ``sample`` (static shapes), fold constants, and bring the
    graph to the flavour's opset and IR version."""
    model = onnx_passes.strip_debug_info(_trace(module, sample, spec, flavour))
    model = onnx_passes.drop_unused_opset_imports(onnx_passes.fold_constants(model))
    if flavour.export_opset and flavour.export_opset != flavour.opset:
        model = onnx_passes.convert_opset(model, flavour.opset)
    if flavour.ir_version:
        model = onnx_passes.set_ir_version(model, flavour.ir_version)
    return model


def _signature(values) -> list[tuple[str, tuple[int, ...]]]:
    out = []
    for value in values:
        dims = value.type.tensor_type.shape.dim
        out.append((value.name, tuple(d.dim_value if d.HasField("dim_value") else -1 for d in dims)))
    return out


def check_onnx(model: onnx.ModelProto, spec: ModelSpec, target: Target) -> list[str]:
    """Every way the written model differs from what was asked, or would not load on
    ``target`` (``sg2vec-edge check``'s report); empty: none."""
    flavour = target.onnx
    problems = []
    try:
        onnx.checker.check_model(model, full_check=True)
    except (onnx.checker.ValidationError, onnx.shape_inference.InferenceError) as exc:
        problems.append(f"onnx.checker: {str(exc).splitlines()[0]}")
    if default_opset(model) != flavour.opset:
        problems.append(f"opset is {default_opset(model)}, the target asks for {flavour.opset}")
    if flavour.ir_version and model.ir_version != flavour.ir_version:
        problems.append(f"IR version is {model.ir_version}, the target asks for {flavour.ir_version}")
    initializers = {i.name for i in model.graph.initializer}
    inputs = _signature(i for i in model.graph.input if i.name not in initializers)
    if inputs != [(n, tuple(s)) for n, s in spec.inputs]:
        problems.append(f"inputs are {inputs}, expected {list(spec.inputs)}")
    outputs = _signature(model.graph.output)
    if outputs != [(n, tuple(s)) for n, s in spec.outputs]:
        problems.append(f"outputs are {outputs}, expected {list(spec.outputs)}")
    return problems + check_model(model, target)


def embed_metadata(model: onnx.ModelProto, metadata: dict[str, str]) -> onnx.ModelProto:
    model = onnx.ModelProto.FromString(model.SerializeToString())
    del model.metadata_props[:]
    for key, value in metadata.items():
        model.metadata_props.add(key=key, value=value)
    return model
