"""The two models, written for export (dense, static shapes, batch size 1)."""

from .dpm import DPM
from .sg2vec import Sg2vec, Sg2vecConfig

__all__ = ["DPM", "Sg2vec", "Sg2vecConfig"]
