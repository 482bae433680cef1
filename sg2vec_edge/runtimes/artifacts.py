"""Read the facts an exported file carries about itself (what the manifest says of it)."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Sequence

from ..errors import UserError, first_line
from ..models import registry
from .onnx_runtime import OnnxRuntime
from .torch_runtime import TorchModuleRuntime, load_torchscript

# Key of the manifest facts in each ONNX file's metadata_props, and the name of the
# extra file in each TorchScript archive.
METADATA_KEY = "sg2vec_edge.manifest"
EXTRA_FILE = "manifest.json"


def artifact_names(model: str) -> dict[str, str]:
    """format -> the file name of ``model``'s artifact in an export folder."""
    return {"onnx": f"{model}.onnx", "torchscript": f"{model}.torchscript.pt"}


def artifact_format(path: Path) -> str:
    """ "onnx" or "torchscript", by the name of an existing exported file."""
    if not path.is_file():
        raise UserError(f"no artifact at {path}: run 'sg2vec-edge export' first")
    return format_of_name(path)


def format_of_name(path: Path) -> str:
    """ "onnx" or "torchscript", by the name of an exported file."""
    for fmt, suffix in (("onnx", ".onnx"), ("torchscript", ".torchscript.pt")):
        if path.name.endswith(suffix):
            return fmt
    raise UserError(f"{path} is neither .onnx nor .torchscript.pt")


def _embedded(path: Path) -> tuple[str | None, dict | None]:
    """The embedded manifest text of an artifact (None if it has none), and its graph's
    own signature where the format declares one (ONNX: names and static shapes of its
    inputs and outputs); raises whatever the file's reader raises on a damaged file."""
    if artifact_format(path) == "onnx":
        # Read by ONNX Runtime, not the onnx package: a board that times the file has
        # only the runtime.
        session = OnnxRuntime(path, optimize=False).session
        signature = {
            "inputs": [(t.name, list(t.shape)) for t in session.get_inputs()],
            "outputs": [(t.name, list(t.shape)) for t in session.get_outputs()],
        }
        return session.get_modelmeta().custom_metadata_map.get(METADATA_KEY), signature
    with zipfile.ZipFile(path) as archive:
        member = next((n for n in archive.namelist() if n.endswith(f"/extra/{EXTRA_FILE}")), None)
        return (archive.read(member).decode() if member else None), None


def _whole(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value > 0


def _names(value) -> bool:
    return isinstance(value, list) and all(isinstance(v, dict) and isinstance(v.get("name"), str) for v in value)


def fact(facts: dict, dotted: str):
    """The value at ``dotted`` ("config.lstm_dim") in an artifact's nested facts; None
    where a part of it is missing."""
    for part in dotted.split("."):
        facts = facts.get(part) if isinstance(facts, dict) else None
    return facts


def _check_facts(path: Path, facts, model: str | None) -> dict:
    if not isinstance(facts, dict) or facts.get("model") not in registry.NAMES:
        raise UserError(f"{path} carries no sg2vec-edge metadata: export it with 'sg2vec-edge export'")
    if model and facts["model"] != model:
        raise UserError(
            f"{path} holds the {facts['model']} model, not {model}: was another export copied over it? "
            "export it again with 'sg2vec-edge export'"
        )
    checks = [(k, _names) for k in ("artifact.inputs", "artifact.outputs")]
    checks += [(k, _whole) for k in registry.get(facts["model"]).reader_facts.values()]
    checks += [("weights", lambda v: isinstance(v, dict) and isinstance(v.get("kind"), str))]
    for key, valid in checks:
        if not valid(fact(facts, key)):
            raise UserError(f"{path}: its metadata has no valid {key}: export it again with 'sg2vec-edge export'")
    return facts


def _disagreement(facts: dict, graph: dict | None, model: str) -> str | None:
    """Where the embedded facts disagree with the file's own graph (its signature, and
    the shapes that hold each shaped fact), if they do."""
    said = {k: [(t["name"], t.get("shape")) for t in facts["artifact"][k]] for k in ("inputs", "outputs")}
    if graph is not None and said != graph:
        return f"its metadata gives the tensors {said}, its graph has {graph}"
    shapes = dict(said["inputs"] + said["outputs"])
    for key, (tensor, axis) in registry.get(model).shaped_facts.items():
        shape = shapes.get(tensor)
        held = shape[axis] if isinstance(shape, list) and len(shape) > axis else None
        if fact(facts, key) != held:
            return f"its metadata says {key} is {fact(facts, key)}, its {tensor} tensor holds {held}"
    return None


def read_facts(path: str | Path, model: str | None = None) -> dict:
    """The manifest entry embedded in an ONNX file's metadata_props or a TorchScript
    file's extra files; with ``model``, refused unless the file holds that model."""
    path = Path(path)
    artifact_format(path)
    try:
        text, graph = _embedded(path)
        facts = json.loads(text) if text else None
    except Exception as exc:  # noqa: BLE001 - ONNX Runtime's errors share no base class but Exception
        raise UserError(
            f"cannot read {path} ({first_line(exc)}): the file is damaged or not an export; "
            "export it again with 'sg2vec-edge export'"
        ) from exc
    facts = _check_facts(path, facts, model)
    disagreement = _disagreement(facts, graph, facts["model"])
    if disagreement:
        raise UserError(
            f"{path}: {disagreement[:300]}: the file was altered; export it again with 'sg2vec-edge export'"
        )
    return facts


def open_artifact(
    path: str | Path,
    input_names: Sequence[str],
    output_names: Sequence[str],
    optimize: bool = True,
    data: bytes | None = None,
    threads: int = 0,
):
    """The runtime for an exported file, chosen by its extension: the file at ``path``,
    or its bytes ``data`` read elsewhere (a worker without the file); ``threads``: ONNX
    Runtime's intra-op threads (0: its default, one per core)."""
    path = Path(path)
    if (artifact_format(path) if data is None else format_of_name(path)) == "onnx":
        return OnnxRuntime(path if data is None else data, optimize=optimize, intra_op_threads=threads)
    return TorchModuleRuntime(load_torchscript(path, data), input_names, output_names)


def tensor_names(facts: dict) -> tuple[list[str], list[str]]:
    """The input and output names of an artifact, from its facts."""
    signature = facts["artifact"]
    return [i["name"] for i in signature["inputs"]], [o["name"] for o in signature["outputs"]]


def open_facts(path: str | Path, facts: dict, module=None, data: bytes | None = None, threads: int = 0):
    """The runtime of the exported file at ``path`` (or of its bytes ``data``, with
    ``threads`` as ``open_artifact``), or of the torch ``module`` in its place, fed the
    file's inputs (the eager model of the same weights)."""
    names = tensor_names(facts)
    if module is not None:
        return TorchModuleRuntime(module, *names)
    return open_artifact(path, *names, data=data, threads=threads)
