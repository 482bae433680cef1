"""Read the facts an exported file carries about itself (what the manifest says of it)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from .errors import UserError

# Key of the manifest facts in each ONNX file's metadata_props, and the name of the
# extra file in each TorchScript archive.
METADATA_KEY = "sg2vec_edge.manifest"
EXTRA_FILE = "manifest.json"


def file_sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def read_facts(path: str | Path) -> dict:
    """The manifest entry embedded in an ONNX file's metadata_props or a TorchScript
    file's extra files."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"no artifact at {path}: run 'sg2vec-edge export' first")
    if path.suffix == ".onnx":
        import onnx

        props = {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}
        text = props.get(METADATA_KEY)
    elif path.name.endswith(".torchscript.pt"):
        import zipfile

        with zipfile.ZipFile(path) as archive:
            member = next((n for n in archive.namelist() if n.endswith(f"/extra/{EXTRA_FILE}")), None)
            text = archive.read(member).decode() if member else None
    else:
        raise UserError(f"{path} is neither .onnx nor .torchscript.pt")
    if not text:
        raise UserError(f"{path} carries no sg2vec-edge metadata: export it with 'sg2vec-edge export'")
    return json.loads(text)
