"""Versions of the libraries that make an artifact or a measurement what it is."""

from __future__ import annotations

import platform
import re
import subprocess
from importlib import metadata
from pathlib import Path

from .. import __version__


def installed(distribution: str) -> str | None:
    """A distribution's version from its metadata, without importing it (importing
    torch takes seconds, and a board that times ONNX files need not have it)."""
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return None


def library_versions(onnxscript: bool = False) -> dict:
    """sg2vec-edge, Python, torch, onnx, onnxruntime, numpy (None where not installed),
    and onnxscript, which the dynamo exporter uses."""
    import numpy  # only where versions are recorded: both take a moment to import
    import onnxruntime

    versions = {
        "sg2vec_edge": __version__,
        "python": platform.python_version(),
        "torch": installed("torch"),
        "onnx": installed("onnx"),
        # The module's own: onnxruntime-gpu and onnxruntime install the same module.
        "onnxruntime": onnxruntime.__version__,
        "numpy": numpy.__version__,
    }
    if onnxscript:
        versions["onnxscript"] = installed("onnxscript")
    return versions


def source_commit() -> str | None:
    """The git commit of the checkout this package runs from (with ``-dirty`` when
    it has uncommitted changes), or None for an installed wheel."""
    root = Path(__file__).resolve().parents[2]  # the checkout holding sg2vec_edge/util/
    if not (root / ".git").exists():
        return None
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "describe", "--always", "--dirty", "--abbrev=40"],
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return commit.stdout.strip() or None


def parse_version(text: str) -> tuple[int, ...] | None:
    """``3.6.15`` (or ``3.10.0rc1``) as (3, 6, 15); None where it is not a version."""
    found = re.fullmatch(r"(\d+)\.(\d+)\.(\d+)\S*", text.strip())
    return tuple(int(v) for v in found.groups()) if found else None
