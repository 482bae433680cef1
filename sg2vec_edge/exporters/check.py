"""Will this ONNX file parse on a target's runtime? A static report, before the board
sees it: opset and IR version, every op against the importer's list, INT64 tensors,
dynamic dimensions, external data, and TopK's limits, each as the target file
declares them (docs/check.md gives each importer's facts and their public sources).
``export`` runs the same check."""

from __future__ import annotations

import re
from collections import Counter

from ..targets import Target

INT32 = (-(2**31), 2**31 - 1)


def tensorrt_major(target: Target) -> int | None:
    """The oldest TensorRT major version the target runs (``"8.0-8.6"`` -> 8), None for none."""
    found = re.match(r"\s*(\d+)", target.tensorrt or "")
    return int(found.group(1)) if found else None


def _runtime(target: Target) -> str:
    return f"TensorRT {target.tensorrt}" if target.tensorrt else "ONNX Runtime"


def default_opset(model) -> int | None:
    return next((o.version for o in model.opset_import if o.domain in ("", "ai.onnx")), None)


def _constants(model) -> dict:
    """Tensor name -> its TensorProto, for initializers and Constant nodes' outputs."""
    constants = {t.name: t for t in model.graph.initializer}
    for node in model.graph.node:
        if node.op_type == "Constant":
            value = next((a.t for a in node.attribute if a.name == "value"), None)
            if value is not None:
                constants[node.output[0]] = value
    return constants


def _bindings(model) -> list:
    """(kind, ValueInfo) of the graph's real inputs and outputs (IR 3 lists initializers as inputs too)."""
    initializers = {t.name for t in model.graph.initializer}
    inputs = [("input", v) for v in model.graph.input if v.name not in initializers]
    return inputs + [("output", v) for v in model.graph.output]


def _opset_problems(model, target: Target) -> list[str]:
    flavour, problems = target.onnx, []
    opset = default_opset(model)
    if opset is None:
        problems.append("no default-domain opset import: the file is not a usable ONNX model")
    elif opset > flavour.highest_opset:
        problems.append(
            f"opset {opset}: {_runtime(target)} on {target.name} parses opsets up to {flavour.highest_opset}"
        )
    if flavour.ir_version and model.ir_version > flavour.ir_version:
        problems.append(f"IR version {model.ir_version}: {target.name} takes IR version {flavour.ir_version} or lower")
    if flavour.ir_version and flavour.ir_version < 4:
        inputs = {i.name for i in model.graph.input}
        unlisted = [t.name for t in model.graph.initializer if t.name not in inputs]
        if unlisted:
            problems.append(
                f"{len(unlisted)} initializers (e.g. {unlisted[0]}) are not graph inputs, which IR version "
                f"{flavour.ir_version} requires"
            )
    return problems


def _version(op: str, opset: int) -> int | None:
    """The version of standard op ``op`` that opset ``opset`` means (None: no such op there)."""
    from onnx import defs

    try:
        return defs.get_schema(op, opset).since_version
    except defs.SchemaError:
        return None


def _op_problems(model, target: Target) -> list[str]:
    """Ops the importer lacks, and ops whose meaning at the file's opset is newer than
    any the importer knows (Clip-13 takes min and max as inputs; TensorRT 4 knows Clip-6)."""
    problems, runtime = [], _runtime(target)
    opset, highest = default_opset(model), target.onnx.highest_opset
    ops = Counter((n.domain or "ai.onnx", n.op_type) for n in model.graph.node)
    for (domain, op), count in sorted(ops.items()):
        nodes = f"{count} node{'s' if count > 1 else ''}"
        if domain != "ai.onnx":
            if target.tensorrt:
                problems.append(f"op {domain}.{op} ({nodes}): {runtime}'s ONNX importer knows the standard domain only")
            continue
        if target.onnx.allowed_ops and op not in target.onnx.allowed_ops:
            problems.append(f"op {op} ({nodes}) is not in the op list of {target.name}'s importer ({runtime})")
            continue
        used, known = (_version(op, opset) if opset else None), _version(op, highest)
        if used is None:
            problems.append(f"op {op} ({nodes}) is no standard op at opset {opset}")
        elif known is None or used > known:
            knows = f"knows {op}-{known}" if known else f"has no {op}"
            problems.append(
                f"op {op} ({nodes}) is {op}-{used} at opset {opset}, but {runtime} on {target.name} {knows} "
                f"(opset {highest}): export with --target {target.name}"
            )
    return problems


def _int64_problems(model, target: Target) -> list[str]:
    """Before TensorRT 10, INT64 is cast down to INT32 where possible, else the parse fails."""
    import onnx
    from onnx import numpy_helper

    major = tensorrt_major(target)
    if major is None or major >= 10:
        return []
    problems = []
    for kind, value in _bindings(model):
        if value.type.tensor_type.elem_type == onnx.TensorProto.INT64:
            problems.append(f"{kind} {value.name} is INT64: TensorRT {major} binds no INT64 tensors; make it INT32")
    for name, tensor in _constants(model).items():
        if tensor.data_type == onnx.TensorProto.INT64 and tensor.data_location != onnx.TensorProto.EXTERNAL:
            array = numpy_helper.to_array(tensor)
            if array.size and (array.min() < INT32[0] or array.max() > INT32[1]):
                problems.append(
                    f"INT64 constant {name} holds values beyond INT32, which TensorRT {major} cannot cast down"
                )
    return problems


def _shape_problems(model) -> list[str]:
    import onnx

    problems = []
    for kind, value in _bindings(model):
        dims = value.type.tensor_type.shape.dim
        dynamic = [d.dim_param or "?" for d in dims if not d.HasField("dim_value")]
        if dynamic:
            problems.append(
                f"{kind} {value.name} has dynamic dimension(s) {', '.join(dynamic)}: export with static shapes "
                "(no optimization profile needed)"
            )
    external = [t.name for t in model.graph.initializer if t.data_location == onnx.TensorProto.EXTERNAL]
    if external:
        problems.append(f"{len(external)} weights (e.g. {external[0]}) are external data: ship a single file")
    return problems


def _topk_problems(model, target: Target) -> list[str]:
    from onnx import numpy_helper

    flavour, problems = target.onnx, []
    if not (flavour.topk_k_constant or flavour.topk_max_k):
        return problems
    constants = _constants(model)
    for node in (n for n in model.graph.node if n.op_type == "TopK"):
        name = node.name or node.output[0]
        k_attribute = next((a.i for a in node.attribute if a.name == "k"), None)  # opsets below 10
        if k_attribute is None and (len(node.input) < 2 or node.input[1] not in constants):
            if flavour.topk_k_constant:
                problems.append(f"TopK {name}: its K is computed, but {_runtime(target)} needs a constant K")
            continue
        k = (
            k_attribute
            if k_attribute is not None
            else int(numpy_helper.to_array(constants[node.input[1]]).reshape(-1)[0])
        )
        if flavour.topk_max_k and k > flavour.topk_max_k:
            problems.append(f"TopK {name}: K = {k}, but {_runtime(target)} takes K up to {flavour.topk_max_k}")
    return problems


def _checker_problems(model, path) -> list[str]:
    """ONNX's own checker, with its full check (strict type and shape inference): a
    node without its inputs or a tensor of no type fails it, and the other checks
    assume a model that passes. Given the file's ``path``, external data is looked
    for beside it."""
    import onnx

    try:
        onnx.checker.check_model(str(path) if path else model, full_check=True)
    except (onnx.checker.ValidationError, onnx.shape_inference.InferenceError) as exc:
        return [f"the ONNX checker refuses it: {' '.join(str(exc).split())[:300]}"]
    if not model.graph.output:  # which the checker allows
        return ["the graph has no outputs: it computes nothing a program could read"]
    return []


def check_model(model, target: Target, path=None) -> list[str]:
    """Every reason ``model`` (an onnx.ModelProto, read from ``path`` if it was) would
    not load on ``target`` (empty: none)."""
    refused = _checker_problems(model, path)
    if refused:
        return refused
    return (
        _opset_problems(model, target)
        + _op_problems(model, target)
        + _int64_problems(model, target)
        + _shape_problems(model)
        + _topk_problems(model, target)
    )


def summary(model, target: Target) -> str:
    """One line for a clean file."""
    ops = {n.op_type for n in model.graph.node}
    return (
        f"clean for {target.name} ({_runtime(target)}): opset {default_opset(model)}, IR {model.ir_version}, "
        f"{len(model.graph.node)} nodes of {len(ops)} op types, static shapes, single file"
    )
