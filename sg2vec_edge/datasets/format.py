"""This project's dataset format: labelled clips of scene graphs and DPM frames.

A dataset is a folder::

    dataset.json        {"schema": "sg2vec-edge.dataset/1", "vocabulary": {...},
                         "frame_size": 64, "fps": 15, "provenance": {...},
                         "clips": [{"name", "label", "impact_frame", "frames",
                                    "file", "sha256"}, ...]}
    clips/00000.npz     one NumPy archive per clip (no pickles):
                        node_counts int32 [T], node_features float32 [sum n, F],
                        edge_counts int32 [T], edge_index int64 [2, sum E] (row 0 =
                        source, ids local to each frame), edge_type int64 [sum E],
                        and images uint8 [T, 64, 64] (DPM frames, raw 0-255)

``label`` is 1 for a collision clip, 0 for a safe one; ``impact_frame`` the index
of the frame of impact in a collision clip (null where unknown or safe). A clip has
scene graphs, frames, or both (a converted public pickle may have only one). The
whole folder is written to a temporary sibling and renamed into place, so a dataset
is never half-written.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import tempfile
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DatasetError, GraphError, first_line
from ..models.config import DPM_SIZE
from ..scenegraph.padding import SceneGraph, scene_graph
from ..scenegraph.vocabulary import Vocabulary
from ..util.files import check_writable, create_folder, file_sha256, remove_empty
from ..util.typed import is_number

SCHEMA = "sg2vec-edge.dataset/1"
INDEX = "dataset.json"


@dataclass(frozen=True)
class Clip:
    name: str
    label: int
    impact_frame: int | None
    graphs: list[SceneGraph] | None
    images: np.ndarray | None  # uint8 [T, 64, 64]

    @property
    def length(self) -> int:
        return len(self.graphs) if self.graphs is not None else len(self.images)


@dataclass(frozen=True)
class Dataset:
    folder: Path
    clips: list[Clip]
    vocabulary: dict
    fps: float | None
    provenance: dict

    @property
    def labels(self) -> np.ndarray:
        return np.array([c.label for c in self.clips])


def _arrays(clip: Clip) -> dict[str, np.ndarray]:
    arrays = {}
    if clip.graphs is not None:
        arrays["node_counts"] = np.array([g.num_nodes for g in clip.graphs], np.int32)
        arrays["node_features"] = np.concatenate([g.node_features for g in clip.graphs]).astype(np.float32)
        arrays["edge_counts"] = np.array([g.edge_type.shape[0] for g in clip.graphs], np.int32)
        arrays["edge_index"] = np.concatenate([g.edge_index for g in clip.graphs], axis=1).astype(np.int64)
        arrays["edge_type"] = np.concatenate([g.edge_type for g in clip.graphs]).astype(np.int64)
    if clip.images is not None:
        arrays["images"] = np.ascontiguousarray(clip.images, dtype=np.uint8)
    return arrays


def check_new_folder(folder: Path) -> None:
    """Refuse a dataset folder that exists or cannot be made, before any work."""
    if folder.exists():
        raise DatasetError(f"{folder} already exists: choose a new --out, or remove it first")
    check_writable(folder.parent, "--out")


def write_dataset(folder: Path, clips: list[Clip], vocabulary: Vocabulary, fps: float | None, provenance: dict) -> None:
    """Write ``clips`` as a new dataset folder (refused if ``folder`` exists)."""
    check_new_folder(folder)
    created = create_folder(folder.parent)
    work = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}.partial-"))
    try:
        (work / "clips").mkdir()
        entries = []
        for number, clip in enumerate(clips):
            file = f"clips/{number:05d}.npz"
            np.savez_compressed(work / file, **_arrays(clip))
            entries.append(
                {
                    "name": clip.name,
                    "label": clip.label,
                    "impact_frame": clip.impact_frame,
                    "frames": clip.length,
                    "file": file,
                    "sha256": file_sha256(work / file),
                }
            )
        index = {
            "schema": SCHEMA,
            "vocabulary": vocabulary.as_dict(),
            "frame_size": DPM_SIZE,
            "fps": fps,
            "provenance": provenance,
            "clips": entries,
        }
        (work / INDEX).write_text(json.dumps(index, indent=1) + "\n")
        os.replace(work, folder)
    except OSError as exc:
        shutil.rmtree(work, ignore_errors=True)
        remove_empty(created)
        raise DatasetError(f"cannot write the dataset {folder}: {exc.strerror or exc}") from exc
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        remove_empty(created)
        raise


def _field(entry: dict, key: str, kinds, where: str):
    value = entry.get(key)
    if not isinstance(value, kinds) or isinstance(value, bool):
        raise DatasetError(f"{where}: '{key}' must be {kinds_name(kinds)}, not {json.dumps(value)[:40]}")
    return value


def kinds_name(kinds) -> str:
    kinds = kinds if isinstance(kinds, tuple) else (kinds,)
    return " or ".join({int: "an integer", str: "a string", type(None): "null"}.get(k, k.__name__) for k in kinds)


def _graphs(arrays, where: str, frames: int) -> list[SceneGraph] | None:
    keys = ("node_counts", "node_features", "edge_counts", "edge_index", "edge_type")
    if not any(k in arrays for k in keys):
        return None
    missing = [k for k in keys if k not in arrays]
    if missing:
        raise DatasetError(f"{where} lacks {', '.join(missing)}")
    nodes, edges = arrays["node_counts"], arrays["edge_counts"]
    x, edge_index, edge_type = arrays["node_features"], arrays["edge_index"], arrays["edge_type"]
    if nodes.shape != (frames,) or edges.shape != (frames,) or (nodes < 1).any() or (edges < 0).any():
        raise DatasetError(f"{where}: node_counts and edge_counts must hold {frames} counts (nodes >= 1)")
    if (
        x.ndim != 2
        or x.shape[0] != nodes.sum()
        or edge_index.shape != (2, edges.sum())
        or edge_type.shape != (edges.sum(),)
    ):
        raise DatasetError(f"{where}: the arrays' shapes do not match node_counts and edge_counts")
    graphs, node_at, edge_at = [], np.concatenate([[0], np.cumsum(nodes)]), np.concatenate([[0], np.cumsum(edges)])
    for t in range(frames):
        try:
            graphs.append(
                scene_graph(
                    x[node_at[t] : node_at[t + 1]],
                    edge_index[:, edge_at[t] : edge_at[t + 1]],
                    edge_type[edge_at[t] : edge_at[t + 1]],
                )
            )
        except GraphError as exc:
            raise DatasetError(f"{where} frame {t}: {exc}") from None
    return graphs


def _images(arrays, where: str, frames: int) -> np.ndarray | None:
    if "images" not in arrays:
        return None
    images = arrays["images"]
    if images.dtype != np.uint8 or images.shape != (frames, DPM_SIZE, DPM_SIZE):
        raise DatasetError(
            f"{where}: images must be uint8 [{frames}, {DPM_SIZE}, {DPM_SIZE}], not {images.dtype} {list(images.shape)}"
        )
    return images


def _read_clip(folder: Path, entry, number: int, relations: int, features: int) -> Clip:
    where = f"{folder / INDEX}: clip {number}"
    if not isinstance(entry, dict):
        raise DatasetError(f"{where} must be an object")
    name = _field(entry, "name", str, where)
    label = _field(entry, "label", int, where)
    if label not in (0, 1):
        raise DatasetError(f"{where}: 'label' must be 0 (safe) or 1 (collision), not {label}")
    frames = _field(entry, "frames", int, where)
    impact = _field(entry, "impact_frame", (int, type(None)), where)
    if frames < 1 or (impact is not None and not (label == 1 and 0 <= impact < frames)):
        raise DatasetError(
            f"{where}: needs frames >= 1, and an impact_frame only in a collision clip, within its frames"
        )
    file = folder / _field(entry, "file", str, where)
    if folder.resolve() not in file.resolve().parents:
        raise DatasetError(f"{where}: its file {entry['file']} lies outside the dataset folder")
    digest = _field(entry, "sha256", str, where)
    try:
        data = file.read_bytes()
    except OSError as exc:
        raise DatasetError(f"cannot read {file}: {exc.strerror or exc}") from exc
    # The index pins each clip's bytes, so that the index's own hash (which a training
    # run records) stands for the whole dataset.
    if hashlib.sha256(data).hexdigest() != digest.lower():
        raise DatasetError(
            f"{file} is damaged or was changed (its sha256 is not the one {INDEX} gives): "
            "make the dataset again with sg2vec-edge simulate, extract or convert"
        )
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as archive:
            arrays = {key: archive[key] for key in archive.files}
    except ValueError as exc:
        raise DatasetError(f"{file} is not a NumPy archive of plain arrays: {exc}") from exc
    except (EOFError, zipfile.BadZipFile, zlib.error) as exc:  # truncated, emptied or bit-flipped
        raise DatasetError(
            f"{file} is damaged ({first_line(exc)}): make the dataset again with sg2vec-edge simulate, extract or convert"
        ) from exc
    where = str(file)
    graphs, images = _graphs(arrays, where, frames), _images(arrays, where, frames)
    if graphs is None and images is None:
        raise DatasetError(f"{where} holds neither scene graphs nor frames")
    for t, graph in enumerate(graphs or ()):
        if graph.node_features.shape[1] != features or (graph.edge_type >= relations).any():
            raise DatasetError(f"{where} frame {t} does not fit the dataset's vocabulary (F={features}, R={relations})")
    return Clip(name, label, impact, graphs, images)


def read_dataset(folder: str | Path) -> Dataset:
    folder = Path(folder)
    index_path = folder / INDEX
    if not index_path.is_file():
        raise DatasetError(
            f"{folder} is not a dataset: it has no {INDEX} (make one with sg2vec-edge simulate, extract or convert)"
        )
    try:
        index = json.loads(index_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"cannot read {index_path}: {exc}") from exc
    if not isinstance(index, dict) or index.get("schema") != SCHEMA:
        raise DatasetError(f"{index_path} is not a {SCHEMA} index")
    vocabulary = index.get("vocabulary")
    if not isinstance(vocabulary, dict) or not all(
        isinstance(vocabulary.get(k), list) for k in ("relations", "node_types", "extra_features")
    ):
        raise DatasetError(f"{index_path}: 'vocabulary' must give relations, node_types and extra_features")
    fps = index.get("fps")
    if fps is not None and not (is_number(fps) and fps > 0):
        raise DatasetError(f"{index_path}: 'fps' must be a positive number or null")
    entries = index.get("clips")
    if not isinstance(entries, list) or not entries:
        raise DatasetError(f"{index_path}: 'clips' must be a non-empty list")
    relations = len(vocabulary["relations"])
    features = len(vocabulary["node_types"]) + len(vocabulary["extra_features"])
    clips = [_read_clip(folder, entry, number, relations, features) for number, entry in enumerate(entries)]
    return Dataset(folder, clips, vocabulary, fps, index.get("provenance") or {})
