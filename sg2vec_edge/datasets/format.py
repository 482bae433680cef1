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
of the frame of impact in a collision clip (null where unknown or safe), past the
clip's last frame where the clip ends before the impact (``simulate --horizon``). A clip has
scene graphs, frames, or both (a converted public pickle may have only one). The
whole folder is written to a temporary sibling and renamed into place, so a dataset
is never half-written; ``reading`` reads it back, every clip checked.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DatasetError
from ..models.config import DPM_SIZE
from ..scenegraph.padding import SceneGraph
from ..scenegraph.vocabulary import Vocabulary
from ..util.files import (
    check_writable,
    create_folder,
    file_sha256,
    remove_empty,
    staged_folder,
)

SCHEMA = "sg2vec-edge.dataset/1"
INDEX = "dataset.json"
REMAKE = "make the dataset again with sg2vec-edge simulate, extract or convert"
GRAPH_ARRAYS = ("node_counts", "node_features", "edge_counts", "edge_index", "edge_type")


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


def first_repeat(keys) -> tuple[int, int] | None:
    """Where the first key that comes again came first and again, as positions; None
    where no key comes twice (one clip twice could land in a fold's training and test clips)."""
    seen: dict = {}
    for number, key in enumerate(keys):
        first = seen.setdefault(key, number)
        if first != number:
            return first, number
    return None


def check_new_folder(folder: Path) -> None:
    """Refuse a dataset folder that exists or cannot be made, before any work."""
    if folder.exists():
        raise DatasetError(f"{folder} already exists: choose a new --out, or remove it first")
    check_writable(folder.parent, "--out")


def write_dataset(folder: Path, clips: list[Clip], vocabulary: Vocabulary, fps: float | None, provenance: dict) -> None:
    """Write ``clips`` as a new dataset folder (refused if ``folder`` exists)."""
    check_new_folder(folder)
    created = create_folder(folder.parent)
    work = staged_folder(folder.parent, f".{folder.name}.partial-")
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
        (work / INDEX).write_text(json.dumps(index, indent=1, allow_nan=False) + "\n")
        os.replace(work, folder)
    except OSError as exc:
        shutil.rmtree(work, ignore_errors=True)
        remove_empty(created)
        raise DatasetError(f"cannot write the dataset {folder}: {exc.strerror or exc}") from exc
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        remove_empty(created)
        raise
