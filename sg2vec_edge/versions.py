"""Versions of the libraries that make an artifact or a measurement what it is."""

from __future__ import annotations

import platform


def library_versions(onnxscript: bool = False) -> dict:
    """sg2vec-edge, Python, torch, onnx, onnxruntime, numpy (and onnxscript, which the
    dynamo exporter uses)."""
    import numpy
    import onnx
    import onnxruntime
    import torch

    from . import __version__

    versions = {
        "sg2vec_edge": __version__,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "onnx": onnx.__version__,
        "onnxruntime": onnxruntime.__version__,
        "numpy": numpy.__version__,
    }
    if onnxscript:
        import onnxscript as script

        versions["onnxscript"] = script.__version__
    return versions
