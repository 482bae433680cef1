"""Recorded clips from the public datasets' pickles, read without running their code.

The scene-graph pickles of AICPS/sg-collision-prediction hold ``(clips,
feature_list)``; each clip a dict with ``sequence`` (frames in time order), ``label``
and ``folder_name``; each frame ``node_features`` [n, F], ``edge_index`` [2, E] (row
0 = source), ``edge_attr`` [E] (relation ids) as torch tensors, and ``node_order``,
a dict keyed by objects of the generator's own classes. The DPM pickles hold a list
of ``(windows [n-4, 5, 64, 64] float64, labels, folder_name)``.

A pickle can run code, so these are read by an unpickler that allows only what the
formats need: torch tensors (their storages through ``torch.load(weights_only=True)``),
NumPy arrays, ``OrderedDict``, and the generator's node classes, which become inert
placeholders. Anything else is refused, naming what it asked for.
"""

from __future__ import annotations

import codecs
import collections
import io
import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DatasetError, GraphError, PublicDatasetError, UserError
from ..models.config import DPM_FRAMES, DPM_SIZE
from ..scenegraph.padding import scene_graph
from ..scenegraph.vocabulary import SG_COLLISION, Vocabulary, vocabulary_for
from ..util.files import file_sha256
from .format import Clip, check_new_folder, write_dataset

WINDOW = (DPM_FRAMES, DPM_SIZE, DPM_SIZE)


class GeneratorObject:
    """Stands in for an object of the scene-graph generator's own classes (the keys
    of ``node_order``); it keeps the pickled state and runs nothing."""

    def __init__(self, *args):
        self.args = args

    def __setstate__(self, state):
        self.state = state


def _load_storage(data: bytes):
    import torch

    return torch.load(io.BytesIO(data), weights_only=True)


def _reconstructor(cls, base, state):
    if cls is not GeneratorObject:
        raise pickle.UnpicklingError(f"copyreg._reconstructor of {cls!r}")
    return GeneratorObject.__new__(GeneratorObject)


def _allowed() -> dict:
    import torch._utils
    from numpy import dtype, ndarray

    reconstruct = np.ndarray.__reduce__(np.zeros(1))[0]  # numpy's own _reconstruct, wherever it lives
    return {
        ("torch._utils", "_rebuild_tensor_v2"): torch._utils._rebuild_tensor_v2,
        ("torch.storage", "_load_from_bytes"): _load_storage,
        ("collections", "OrderedDict"): collections.OrderedDict,
        ("_codecs", "encode"): codecs.encode,
        ("copyreg", "_reconstructor"): _reconstructor,
        ("numpy", "ndarray"): ndarray,
        ("numpy", "dtype"): dtype,
        ("numpy.core.multiarray", "_reconstruct"): reconstruct,
        ("numpy._core.multiarray", "_reconstruct"): reconstruct,
    }


class _Unpickler(pickle.Unpickler):
    def __init__(self, handle, path: Path):
        super().__init__(handle)
        self.path = path
        self.allowed = _allowed()

    def find_class(self, module: str, name: str):
        if (module, name) in self.allowed:
            return self.allowed[(module, name)]
        if "scene_graph" in module or "scenegraph" in module:
            return GeneratorObject
        raise PublicDatasetError(
            f"refused to load {self.path}: it asks for {module}.{name}, which no dataset pickle of the public code "
            "holds (a pickle can run code)"
        )

    def persistent_load(self, pid):
        raise PublicDatasetError(f"refused to load {self.path}: it is a torch.save() file, not a dataset pickle")


def _unpickle(path: Path):
    try:
        with open(path, "rb") as handle:
            return _Unpickler(handle, path).load()
    except PublicDatasetError:
        raise
    except OSError as exc:
        raise PublicDatasetError(f"cannot read {path}: {exc.strerror}") from exc
    except Exception as exc:  # noqa: BLE001 - a broken or foreign pickle is the user's input
        raise PublicDatasetError(f"{path} is not a readable dataset pickle: {type(exc).__name__}: {exc}") from exc


@dataclass(frozen=True)
class PublicClip:
    """A clip of a public pickle: its label (-1 where it has none), its folder name,
    and its frames: scene graphs, or DPM windows [n-4, 5, 64, 64]."""

    label: int
    folder: str
    frames: list


def _label(value, where: str) -> int:
    """A clip's label: 0 (safe) or 1 (collision), as a number of any integer kind."""
    label = np.asarray(value)
    if label.dtype.kind in "biuf" and label.size == 1 and float(label.reshape(-1)[0]) in (0.0, 1.0):
        return int(label.reshape(-1)[0])
    raise PublicDatasetError(f"{where}: the label must be 0 (safe) or 1 (collision), not {str(value)[:40]!r}")


def load_scene_graph_clips(path: str | Path) -> list[PublicClip]:
    path = Path(path)
    data = _unpickle(path)
    clips = data[0] if isinstance(data, tuple) and len(data) == 2 else None
    if not isinstance(clips, list) or not all(isinstance(c, dict) and "sequence" in c for c in clips):
        raise PublicDatasetError(
            f"{path} is not a scene-graph dataset: expected (clips, feature_list) with 'sequence' clips"
        )
    loaded = []
    for number, clip in enumerate(clips):
        where = f"{path}: clip {number}"
        sequence = clip["sequence"]
        if not isinstance(sequence, list) or not sequence:
            raise PublicDatasetError(f"{where}: 'sequence' must be a non-empty list of frames")
        frames = []
        for index, frame in enumerate(sequence):
            if not isinstance(frame, dict):
                raise PublicDatasetError(f"{where} frame {index} is a {type(frame).__name__}, not a dict of arrays")
            try:
                frames.append(scene_graph(frame["node_features"], frame["edge_index"], frame["edge_attr"]))
            except KeyError as exc:
                raise PublicDatasetError(f"{where} frame {index} has no {exc}") from None
            except GraphError as exc:
                raise PublicDatasetError(f"{where} frame {index}: {exc}") from None
        label = _label(clip["label"], where) if "label" in clip else -1
        loaded.append(PublicClip(label, str(clip.get("folder_name", number)), frames))
    if not loaded:
        raise PublicDatasetError(f"{path} holds no clips")
    return loaded


def load_dpm_clips(path: str | Path) -> list[PublicClip]:
    """Clips whose ``frames`` are the DPM windows [n-4, 5, 64, 64] (float32)."""
    path = Path(path)
    data = _unpickle(path)
    if not isinstance(data, list) or not all(isinstance(c, (tuple, list)) and len(c) == 3 for c in data):
        raise PublicDatasetError(f"{path} is not a DPM dataset: expected a list of (windows, labels, folder_name)")
    clips = []
    for windows, labels, folder in data:
        where = f"{path}: clip {folder}"
        try:
            windows = np.asarray(windows, dtype=np.float32)
        except (TypeError, ValueError) as exc:
            raise PublicDatasetError(f"{where}: the windows must be a numeric array ({exc})") from None
        if windows.ndim != 4 or windows.shape[0] == 0 or windows.shape[1:] != WINDOW:
            raise PublicDatasetError(
                f"{where} has windows of shape {list(windows.shape)}, not [n, {', '.join(map(str, WINDOW))}] with n >= 1"
            )
        if not np.isfinite(windows).all():
            raise PublicDatasetError(f"{where}: the windows hold NaN or infinite pixels")
        given = [_label(v, where) for v in np.asarray(labels).reshape(-1)]
        clips.append(PublicClip(given[0] if given else -1, str(folder), windows))
    if not clips:
        raise PublicDatasetError(f"{path} holds no clips")
    return clips


def convert(scene_graphs: Path | None, frames: Path | None) -> tuple[list[Clip], Vocabulary]:
    """This project's clips from the public datasets' pickles: the scene graphs of an
    sg-collision-prediction pickle, the frames of a DPM pickle (rebuilt from its
    stride-1 windows), or both matched by clip folder name; with the vocabulary the
    graphs' F and R identify."""
    graphs = {c.folder: c for c in load_scene_graph_clips(scene_graphs)} if scene_graphs else {}
    images = {c.folder: c for c in load_dpm_clips(frames)} if frames else {}
    if graphs and images and not set(graphs) & set(images):
        raise DatasetError(f"{scene_graphs} and {frames} share no clip folder name: are they of one dataset?")
    vocabulary = SG_COLLISION
    if graphs:
        features = next(iter(graphs.values())).frames[0].node_features.shape[1]
        vocabulary = vocabulary_for(features, len(SG_COLLISION.relations))
        if vocabulary is None:
            raise DatasetError(f"{scene_graphs}: no known vocabulary has F={features} node features")
    clips = []
    for name in sorted(set(graphs) | set(images)):
        g, w = graphs.get(name), images.get(name)
        label = (g or w).label
        if label not in (0, 1):
            raise DatasetError(f"clip {name} has no label: a dataset for training needs one")
        if g and w and g.label != w.label:
            raise DatasetError(f"clip {name} is labelled {g.label} in {scene_graphs} but {w.label} in {frames}")
        stack = None
        if w is not None:
            stack = np.concatenate([w.frames[0], w.frames[1:, -1]]).round().clip(0, 255).astype(np.uint8)
            if g is not None and len(stack) != len(g.frames):
                raise DatasetError(
                    f"clip {name}: {len(g.frames)} scene graphs but {len(stack)} frames behind its DPM windows"
                )
        clips.append(Clip(name, label, None, g.frames if g else None, stack))
    return clips, vocabulary


def convert_dataset(scene_graphs: Path | None, frames: Path | None, folder: Path) -> list[Clip]:
    """The clips of the public pickles (``convert``), written as a new dataset folder
    with the pickles' sha256; the clips."""
    if not scene_graphs and not frames:
        raise UserError("convert needs --scene-graphs PKL, --frames PKL, or both")
    check_new_folder(folder)
    clips, vocabulary = convert(scene_graphs, frames)
    provenance = {
        "source": "converted from the public pickles",
        "pickles": {p.name: file_sha256(p) for p in (scene_graphs, frames) if p is not None},  # by name and content
    }
    write_dataset(folder, clips, vocabulary, None, provenance)
    return clips
