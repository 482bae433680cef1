"""Read the facts an exported file carries about itself (what the manifest says of it)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from .errors import UserError, first_line

# Key of the manifest facts in each ONNX file's metadata_props, and the name of the
# extra file in each TorchScript archive.
METADATA_KEY = "sg2vec_edge.manifest"
EXTRA_FILE = "manifest.json"
MODELS = ("sg2vec", "dpm")


def artifact_names(model: str) -> dict[str, str]:
    """format -> the file name of ``model``'s artifact in an export folder."""
    return {"onnx": f"{model}.onnx", "torchscript": f"{model}.torchscript.pt"}


def file_sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _embedded_text(path: Path) -> str | None:
    """The embedded manifest text of an artifact (None if it has none); raises
    whatever the file's reader raises on a damaged file."""
    if path.suffix == ".onnx":
        # Read by ONNX Runtime, not the onnx package: a board that times the file has
        # only the runtime.
        from .runtimes import OnnxRuntime

        session = OnnxRuntime(path, optimize=False).session
        return session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)
    import zipfile

    with zipfile.ZipFile(path) as archive:
        member = next((n for n in archive.namelist() if n.endswith(f"/extra/{EXTRA_FILE}")), None)
        return archive.read(member).decode() if member else None


def read_facts(path: str | Path) -> dict:
    """The manifest entry embedded in an ONNX file's metadata_props or a TorchScript
    file's extra files."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"no artifact at {path}: run 'sg2vec-edge export' first")
    if path.suffix != ".onnx" and not path.name.endswith(".torchscript.pt"):
        raise UserError(f"{path} is neither .onnx nor .torchscript.pt")
    try:
        text = _embedded_text(path)
        facts = json.loads(text) if text else None
    except Exception as exc:  # noqa: BLE001 - ONNX Runtime's errors share no base class but Exception
        raise UserError(
            f"cannot read {path} ({first_line(exc)}): the file is damaged or not an export; "
            "export it again with 'sg2vec-edge export'"
        ) from exc
    if not isinstance(facts, dict):
        raise UserError(f"{path} carries no sg2vec-edge metadata: export it with 'sg2vec-edge export'")
    return facts
