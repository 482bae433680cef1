"""Recorded clips from the public datasets' pickles, read without running their code.

The scene-graph pickles of AICPS/sg-collision-prediction hold ``(clips,
feature_list)``; each clip a dict with ``sequence`` (frames in time order), ``label``
and ``folder_name``; each frame ``node_features`` [n, F], ``edge_index`` [2, E] (row
0 = source), ``edge_attr`` [E] (relation ids) as torch tensors, and ``node_order``,
a dict keyed by objects of the generator's own classes. The DPM pickles hold a list
of ``(windows [n-4, 5, 64, 64] float64, labels, folder_name)``: the stride-1 windows
of a clip's n frames, raw 0-255 pixels, with one label per window (the clip's).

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
from ..scenegraph.padding import relation_outside, scene_graph
from ..scenegraph.vocabulary import SG_COLLISION, Vocabulary, vocabulary_for
from ..util.files import file_sha256, path_kind
from .format import Clip, check_new_folder, first_repeat, write_dataset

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
    # Streamed, not read whole through read_input (a DPM pickle can be several GB), so
    # what would block the open (a FIFO) is refused by its kind first.
    if path_kind(path) == "other":
        raise PublicDatasetError(
            f"cannot read {path}: it is not a regular file (a FIFO or device): give a dataset pickle"
        )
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
    try:
        label = np.asarray(value)
    except (ValueError, TypeError):  # ragged, or nested past NumPy's 64 dimensions
        label = np.asarray(None)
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
    """Clips whose ``frames`` are the DPM windows [n-4, 5, 64, 64] (float64, which
    holds every pixel value of the pickle exactly, for ``convert`` to check)."""
    path = Path(path)
    data = _unpickle(path)
    if not isinstance(data, list) or not all(isinstance(c, (tuple, list)) and len(c) == 3 for c in data):
        raise PublicDatasetError(f"{path} is not a DPM dataset: expected a list of (windows, labels, folder_name)")
    clips = []
    for windows, labels, folder in data:
        where = f"{path}: clip {folder}"
        try:
            windows = np.asarray(windows, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise PublicDatasetError(f"{where}: the windows must be a numeric array ({exc})") from None
        if windows.ndim != 4 or windows.shape[0] == 0 or windows.shape[1:] != WINDOW:
            raise PublicDatasetError(
                f"{where} has windows of shape {list(windows.shape)}, not [n, {', '.join(map(str, WINDOW))}] with n >= 1"
            )
        if not np.isfinite(windows).all():
            raise PublicDatasetError(f"{where}: the windows hold NaN or infinite pixels")
        try:
            flat = np.asarray(labels).reshape(-1)
        except (ValueError, TypeError):  # ragged, or nested past NumPy's 64 dimensions
            raise PublicDatasetError(
                f"{where}: the labels must be one 0 or 1 per window, not {str(labels)[:40]!r}"
            ) from None
        given = sorted({_label(v, where) for v in flat})
        if len(given) > 1:
            raise PublicDatasetError(
                f"{where}: its windows are labelled both 0 and 1: a clip is safe (0) or a collision (1) as a whole"
            )
        clips.append(PublicClip(given[0] if given else -1, str(folder), windows))
    if not clips:
        raise PublicDatasetError(f"{path} holds no clips")
    return clips


# The public pickle formats, by the name a query kind gives for the one its clips come
# in (``public_format``): the scene-graph pickles and the DPM pickles above.
READERS = {"scene-graph pickle": load_scene_graph_clips, "DPM pickle": load_dpm_clips}


def load_public_clips(path: str | Path, public_format: str) -> list[PublicClip]:
    """The clips of a public pickle of ``public_format`` (a key of ``READERS``)."""
    return READERS[public_format](path)


def _by_folder(clips: list[PublicClip], path: Path) -> dict[str, PublicClip]:
    """The clips of a pickle by folder name, the key that joins the two pickles; two
    of one name are refused, not one of them dropped."""
    repeat = first_repeat(clip.folder for clip in clips)
    if repeat:
        first, again = repeat
        raise PublicDatasetError(
            f"{path}: clips {first} and {again} are both of folder {clips[again].folder!r}: a dataset names each clip "
            "once (give each its own folder_name)"
        )
    return {clip.folder: clip for clip in clips}


def _vocabulary(graphs: dict[str, PublicClip], path: Path) -> Vocabulary:
    """The vocabulary of the scene graphs: the one their F identifies, which every
    frame of every clip must fit (one F, relation ids within its R)."""
    first = next(iter(graphs.values()))
    features = first.frames[0].node_features.shape[1]
    vocabulary = vocabulary_for(features, len(SG_COLLISION.relations))
    if vocabulary is None:
        raise DatasetError(f"{path}: no known vocabulary has F={features} node features")
    relations = len(vocabulary.relations)
    for name, clip in graphs.items():
        for t, graph in enumerate(clip.frames):
            where = f"{path}: clip {name} frame {t}"
            if graph.node_features.shape[1] != features:
                raise PublicDatasetError(
                    f"{where} has F={graph.node_features.shape[1]} node features, but clip {first.folder} has "
                    f"F={features}: every clip of a dataset has the same vocabulary"
                )
            outside = relation_outside(graph, relations)
            if outside is not None:
                raise PublicDatasetError(
                    f"{where}: relation id {outside} is outside the {vocabulary.name} vocabulary's 0..{relations - 1}"
                )
    return vocabulary


def _frames_of_windows(windows: np.ndarray, where: str) -> np.ndarray:
    """The frames behind a clip's stride-1 DPM windows [n, 5, 64, 64] of raw 0-255
    pixels, as uint8 [n + 4, 64, 64]: window k + 1 is window k one frame on. Windows
    that are not exactly that are refused; nothing is clipped, rounded or rebuilt."""
    raw = "convert expects raw 0-255 frames, as the public DPM code stores them"
    bad = windows[(windows < 0) | (windows > 255) | (windows != np.round(windows))]
    if bad.size:
        raise PublicDatasetError(f"{where}: its windows hold the pixel {bad[0]:g}, not a whole number 0-255: {raw}")
    if windows.max() <= 1:
        raise PublicDatasetError(f"{where}: its windows' pixels are all 0 or 1, as if normalised to [0, 1]: {raw}")
    shifted = np.flatnonzero((windows[1:, :-1] != windows[:-1, 1:]).any(axis=(1, 2, 3)))
    if shifted.size:
        k = int(shifted[0])
        raise PublicDatasetError(
            f"{where}: the first {DPM_FRAMES - 1} frames of window {k + 1} are not the last {DPM_FRAMES - 1} of "
            f"window {k}: convert rebuilds a clip's frames from its stride-1 windows, in order"
        )
    return np.concatenate([windows[0], windows[1:, -1]]).astype(np.uint8)


def convert(scene_graphs: Path | None, frames: Path | None) -> tuple[list[Clip], Vocabulary]:
    """This project's clips from the public datasets' pickles: the scene graphs of an
    sg-collision-prediction pickle, the frames of a DPM pickle (rebuilt from its
    stride-1 windows), or both matched by clip folder name; with the vocabulary the
    graphs' F and R identify. What the dataset reader would refuse, or what would be
    changed on the way, is refused here, naming the clip."""
    graphs = _by_folder(load_scene_graph_clips(scene_graphs), scene_graphs) if scene_graphs else {}
    images = _by_folder(load_dpm_clips(frames), frames) if frames else {}
    if graphs and images and not set(graphs) & set(images):
        raise DatasetError(f"{scene_graphs} and {frames} share no clip folder name: are they of one dataset?")
    vocabulary = _vocabulary(graphs, scene_graphs) if graphs else SG_COLLISION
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
            stack = _frames_of_windows(w.frames, f"{frames}: clip {name}")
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
