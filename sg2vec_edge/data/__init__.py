"""Files shipped inside the package (in the wheel as in a checkout), read through
``importlib.resources``: ``targets/`` (one TOML file per board; the checkout's
top-level ``targets/`` links here), ``reference_profiles/`` (the paper's figures;
``profiles/reference/`` links here), ``cpp/`` (the C++ harness's sources) and
``weights/`` (the bundled weights and their records)."""

from __future__ import annotations

from importlib.resources import files


def bundled(folder: str):
    """A folder of the package's data (an ``importlib.resources`` Traversable)."""
    return files(__name__) / folder
