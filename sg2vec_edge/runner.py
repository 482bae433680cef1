"""Kept for one release, as the README of 0.1 documented it: use
``sg2vec_edge.runtimes.clip_runner``."""

from .runtimes.clip_runner import MODES, ClipRunner

__all__ = ["MODES", "ClipRunner"]
