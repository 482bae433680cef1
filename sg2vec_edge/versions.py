"""Versions of the libraries that make an artifact or a measurement what it is."""

from __future__ import annotations

import platform
from importlib import metadata


def _installed(distribution: str) -> str | None:
    """A distribution's version from its metadata, without importing it (importing
    torch takes seconds, and a board that times ONNX files need not have it)."""
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return None


def library_versions(onnxscript: bool = False) -> dict:
    """sg2vec-edge, Python, torch, onnx, onnxruntime, numpy (None where not installed),
    and onnxscript, which the dynamo exporter uses."""
    import numpy
    import onnxruntime

    from . import __version__

    versions = {
        "sg2vec_edge": __version__,
        "python": platform.python_version(),
        "torch": _installed("torch"),
        "onnx": _installed("onnx"),
        # The module's own: onnxruntime-gpu and onnxruntime install the same module.
        "onnxruntime": onnxruntime.__version__,
        "numpy": numpy.__version__,
    }
    if onnxscript:
        versions["onnxscript"] = _installed("onnxscript")
    return versions
