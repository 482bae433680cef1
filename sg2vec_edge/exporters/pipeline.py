"""The export job: weights -> checked TorchScript and ONNX files + manifest.json.

Everything is written into a temporary folder inside ``out`` first and checked
(onnx.checker, an ONNX Runtime load, the target's opset, IR version and op set,
the tensor signature, parity with PyTorch); every failure is collected, and only
when all models pass are the files renamed into place, the manifest last. A failed
or interrupted export leaves ``out`` as it was.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import ExportError, UserError, first_line
from ..models import registry
from ..models.specs import ModelSpec
from ..models.weights import Weights
from ..runtimes.artifacts import EXTRA_FILE, METADATA_KEY, artifact_names, fact
from ..runtimes.onnx_runtime import OnnxRuntime
from ..runtimes.torch_runtime import TorchModuleRuntime, load_torchscript
from ..targets import Target
from ..util.files import cannot, check_writable, create_folder, file_sha256, path_kind, read_json, remove_empty
from ..util.versions import library_versions
from .check import default_opset
from .onnx_export import check_onnx, embed_metadata, export_onnx
from .parity import verify
from .torchscript_export import TorchScriptWriter

MANIFEST = "manifest.json"
MANIFEST_SCHEMA = "sg2vec-edge.manifest/1"
PARITY_SEED = 20220101


@dataclass(frozen=True)
class ExportRequest:
    weights: tuple[Weights, ...]
    target: Target
    out_dir: Path
    max_nodes: int


def spec_for(weights: Weights, max_nodes: int) -> ModelSpec:
    return registry.get(weights.model).spec(weights.config, max_nodes)


def _sample(spec: ModelSpec) -> tuple:
    """Inputs to trace with: ones of the spec's shapes (for sg2vec a full graph of
    N_max nodes). Nothing in the models depends on the values traced; parity on
    other node counts would catch it if something did."""
    import torch

    return tuple(torch.ones(shape) for _, shape in spec.inputs)


def _outputs(onnx_path: Path, ts_path: Path, spec: ModelSpec) -> dict:
    """Both files' outputs on one fixed input, for an exact comparison."""
    feed = {name: np.full(shape, 0.5, np.float32) for name, shape in spec.inputs}
    runtimes = {
        "onnx": OnnxRuntime(onnx_path, optimize=False),
        "torchscript": TorchModuleRuntime(load_torchscript(ts_path), spec.input_names, spec.output_names),
    }
    return {f"{fmt} {k}": v for fmt, runtime in runtimes.items() for k, v in runtime.run(feed).items()}


def _model_facts(weights: Weights, module, max_nodes: int, target: Target) -> dict:
    return {
        "model": weights.model,
        "params": sum(p.numel() for p in module.parameters()),
        "weights": weights.source,
        "target": target.as_dict(),
        "versions": library_versions(onnxscript=target.onnx.exporter == "dynamo"),
        **registry.get(weights.model).facts(weights.config, max_nodes),
    }


def _write_checked(
    weights: Weights, module, spec: ModelSpec, target: Target, paths: dict, torchscript: TorchScriptWriter, progress
) -> tuple:
    """Write both files (``paths``: format -> path) and check them, parity included:
    (the ONNX model, the parity report); raises ExportError listing every problem."""
    import onnx

    flavour = target.onnx
    onnx_path, ts_path = paths["onnx"], paths["torchscript"]
    progress(f"{weights.model}: exporting ONNX ({flavour.exporter} exporter, opset {flavour.opset}) and TorchScript")
    try:
        onnx_model = export_onnx(module, _sample(spec), spec, flavour)
    except Exception as exc:  # noqa: BLE001 - the exporters' errors share no base class; the opset is the user's
        raise ExportError(
            f"{weights.model}: the {flavour.exporter} exporter failed at opset {flavour.exporter_opset} "
            f"({first_line(exc)}): nothing was written; choose another opset in the target file"
        ) from exc
    problems = check_onnx(onnx_model, spec, target)
    onnx.save(onnx_model, onnx_path)
    torchscript.script(weights, ts_path)

    progress(f"{weights.model}: checking parity against PyTorch float64")
    parity, load_problems = verify(module, spec, onnx_path, ts_path, seed=PARITY_SEED)
    problems.extend(load_problems + list(parity.failures))
    if problems:
        raise ExportError(f"{weights.model} failed validation, nothing was written: " + "; ".join(problems))
    if parity.redrawn:
        progress(
            f"{weights.model}: {parity.redrawn} parity inputs drawn again: their top-k lay on a float32 knife edge"
        )
    for sentence in parity.weak:
        progress(f"{weights.model}: weak check: {sentence}")
    return onnx_model, parity


def _flat_facts(facts: dict) -> dict[str, str]:
    """The facts a C++ program needs, each under its own key as text, so that it reads
    them without a JSON parser (ONNX metadata_props; TorchScript extra files)."""
    flat = {"model": facts["model"], "weights": facts["weights"]["kind"]}
    for key, dotted in registry.get(facts["model"]).reader_facts.items():
        flat[key] = str(fact(facts, dotted))
    return flat


def _embed_facts(
    weights: Weights, spec: ModelSpec, onnx_model, facts: dict, described: dict, paths: dict, torchscript
) -> None:
    """Rewrite both checked files with ``facts`` embedded (each with its format's
    ``described`` artifact entry), and prove the rewritten files compute exactly what
    the checked ones did."""
    import onnx

    embedded = {
        fmt: json.dumps({**facts, "artifact": entry}, sort_keys=True, allow_nan=False)
        for fmt, entry in described.items()
    }
    flat = _flat_facts(facts)
    checked = _outputs(paths["onnx"], paths["torchscript"], spec)
    onnx.save(embed_metadata(onnx_model, {METADATA_KEY: embedded["onnx"], **flat}), paths["onnx"])
    torchscript.save(weights.model, paths["torchscript"], {EXTRA_FILE: embedded["torchscript"], **flat})
    rewritten = _outputs(paths["onnx"], paths["torchscript"], spec)
    for key, value in checked.items():
        if not np.array_equal(value, rewritten[key]):
            raise ExportError(f"{weights.model}: the files with metadata compute another {key} than the checked ones")


def _export_model(
    weights: Weights,
    request: ExportRequest,
    workdir: Path,
    torchscript: TorchScriptWriter,
    progress: Callable[[str], None],
):
    """One model's checked files in ``workdir``: (its manifest facts, its artifact entries)."""
    module = weights.build()
    spec = spec_for(weights, request.max_nodes)
    flavour = request.target.onnx
    names = artifact_names(weights.model)
    paths = {fmt: workdir / name for fmt, name in names.items()}
    onnx_model, parity = _write_checked(weights, module, spec, request.target, paths, torchscript, progress)

    facts = _model_facts(weights, module, request.max_nodes, request.target)
    facts["parity"] = parity.as_dict()
    formats = {
        "onnx": {"opset": default_opset(onnx_model), "ir_version": onnx_model.ir_version, "exporter": flavour.exporter},
        "torchscript": {"loader": "torch::jit::load", "scripted": True},
    }
    described = {fmt: {"file": names[fmt], "format": fmt, **formats[fmt], **spec.signature()} for fmt in formats}
    _embed_facts(weights, spec, onnx_model, facts, described, paths, torchscript)
    artifacts = [
        {"model": weights.model, **entry, "sha256": file_sha256(paths[fmt]), "bytes": paths[fmt].stat().st_size}
        for fmt, entry in described.items()
    ]
    return facts, artifacts


def _own_file(out_dir: Path, name) -> bool:
    """Whether ``name`` (from an old manifest) is a plain file name of a file in ``out_dir``,
    never a path or a link that leads out of it."""
    return (
        isinstance(name, str)
        and name == Path(name).name
        and name not in ("", ".", "..")
        and not (out_dir / name).is_symlink()  # which could lead out of it
        and path_kind(out_dir / name) == "file"
    )


def _previous_entries(out_dir: Path, replaced: set[str]) -> tuple[dict, list]:
    """Entries of an earlier manifest for models not re-exported now, kept while their
    files are still the ones it describes."""
    try:
        old = read_json(out_dir / MANIFEST)
    except UserError:  # none, or not one this tool wrote: nothing of it is kept
        return {}, []
    if not isinstance(old, dict) or old.get("schema") != MANIFEST_SCHEMA or not isinstance(old.get("artifacts"), list):
        return {}, []
    artifacts = [
        a
        for a in old["artifacts"]
        if isinstance(a, dict)
        and a.get("model") in registry.NAMES
        and a["model"] not in replaced
        and _own_file(out_dir, a.get("file"))
        and file_sha256(out_dir / a["file"]) == a.get("sha256")
    ]
    kept = {a["model"] for a in artifacts}
    models = {k: v for k, v in old.get("models", {}).items() if k in kept}
    return models, artifacts


def run_export(request: ExportRequest, progress: Callable[[str], None] = lambda message: None) -> dict:
    """Export every model of the request; return the manifest that was written."""
    out_dir = request.out_dir
    check_writable(out_dir, "--out")
    if path_kind(out_dir / MANIFEST, "--out") not in ("missing", "file"):  # it is replaced at the end
        raise UserError(
            f"{out_dir / MANIFEST} is not a file (a folder, FIFO or device): remove it, or choose another --out"
        )
    created = []
    try:
        created = create_folder(out_dir)
        workdir = Path(tempfile.mkdtemp(prefix=".sg2vec-edge-export-", dir=out_dir))
    except OSError as exc:
        remove_empty(created)
        raise cannot("write into", out_dir, exc, "choose another --out") from exc
    try:
        models, artifacts = {}, []
        with TorchScriptWriter() as torchscript:
            for weights in request.weights:
                facts, written = _export_model(weights, request, workdir, torchscript, progress)
                models[weights.model] = facts
                artifacts.extend(written)
        old_models, old_artifacts = _previous_entries(out_dir, set(models))
        manifest = {
            "schema": MANIFEST_SCHEMA,
            "artifacts": old_artifacts + artifacts,
            "models": {**old_models, **models},
        }
        (workdir / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True, allow_nan=False) + "\n")
        for artifact in artifacts:
            os.replace(workdir / artifact["file"], out_dir / artifact["file"])
        os.replace(workdir / MANIFEST, out_dir / MANIFEST)
        return manifest
    except OSError as exc:  # no space, or the folder's permissions changed during the export
        raise cannot("write the export into", out_dir, exc, "free some space or choose another --out") from exc
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
        remove_empty(created)
