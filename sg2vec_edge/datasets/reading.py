"""Reading a dataset folder (the format is in ``format``): every clip checked against
its index and the index against itself, so that what passes the reader is what the
format says; what is not is one line naming the file and the clip."""

from __future__ import annotations

import hashlib
import io
import json
import math
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DatasetError, GraphError, UserError, first_line
from ..models.config import DPM_SIZE
from ..scenegraph.padding import SceneGraph, relation_outside, scene_graph
from ..util.files import path_kind, read_input, read_json
from ..util.typed import is_number
from .format import GRAPH_ARRAYS, INDEX, REMAKE, SCHEMA, Clip, Dataset, first_repeat


def _as_dataset_error(read, *args):
    """``read(*args)``, one of the file helpers, with its one-line error as a DatasetError."""
    try:
        return read(*args)
    except UserError as exc:
        raise DatasetError(str(exc)) from exc


def _field(entry: dict, key: str, kinds, where: str):
    value = entry.get(key)
    if not isinstance(value, kinds) or isinstance(value, bool):
        raise DatasetError(f"{where}: '{key}' must be {kinds_name(kinds)}, not {json.dumps(value)[:40]}")
    return value


def kinds_name(kinds) -> str:
    kinds = kinds if isinstance(kinds, tuple) else (kinds,)
    return " or ".join({int: "an integer", str: "a string", type(None): "null"}.get(k, k.__name__) for k in kinds)


def _graphs(arrays, where: str, frames: int, features: int, relations: int) -> list[SceneGraph] | None:
    """A clip's scene graphs, each array checked for its dtype kind, shape and ids
    exactly as the format gives them: a float count or id, a complex feature, an edge
    past its frame's nodes or a relation past the vocabulary is refused, never cast."""
    if not any(k in arrays for k in GRAPH_ARRAYS):
        return None
    missing = [k for k in GRAPH_ARRAYS if k not in arrays]
    if missing:
        raise DatasetError(f"{where} lacks {', '.join(missing)}")
    for key in GRAPH_ARRAYS:
        kinds, wanted = ("f", "real floating-point numbers") if key == "node_features" else ("iu", "integers")
        if arrays[key].dtype.kind not in kinds:
            raise DatasetError(f"{where}: {key} must hold {wanted}, not {arrays[key].dtype}: {REMAKE}")
    nodes, edges = arrays["node_counts"], arrays["edge_counts"]
    x, edge_index, edge_type = arrays["node_features"], arrays["edge_index"], arrays["edge_type"]
    if x.ndim != 2 or x.shape[1] != features:
        raise DatasetError(
            f"{where}: node_features is {list(x.shape)}, not [sum n, {features}] as the dataset's vocabulary has "
            f"F={features} node features"
        )
    if edge_index.ndim != 2 or edge_index.shape[0] != 2 or edge_type.shape != edge_index.shape[1:]:
        raise DatasetError(
            f"{where}: edge_index is {list(edge_index.shape)} and edge_type {list(edge_type.shape)}, not [2, E] and [E]"
        )
    # Each count is bounded by the whole before the sums are taken, which then cannot wrap (a uint64 sum could).
    if (
        nodes.shape != (frames,)
        or edges.shape != (frames,)
        or (nodes < 1).any()
        or (edges < 0).any()
        or (nodes > len(x)).any()
        or (edges > len(edge_type)).any()
        or nodes.sum() != len(x)
        or edges.sum() != len(edge_type)
    ):
        raise DatasetError(
            f"{where}: node_counts and edge_counts must hold {frames} counts (nodes >= 1) that add up to the "
            f"{len(x)} rows of node_features and the {len(edge_type)} edges"
        )
    nodes, edges = nodes.astype(np.int64), edges.astype(np.int64)  # bounded above, so exact; slices need int64
    graphs, node_at, edge_at = [], np.concatenate([[0], np.cumsum(nodes)]), np.concatenate([[0], np.cumsum(edges)])
    for t in range(frames):
        try:
            graph = scene_graph(
                x[node_at[t] : node_at[t + 1]],
                edge_index[:, edge_at[t] : edge_at[t + 1]],
                edge_type[edge_at[t] : edge_at[t + 1]],
            )
        except GraphError as exc:
            raise DatasetError(f"{where} frame {t}: {exc}") from None
        outside = relation_outside(graph, relations)
        if outside is not None:
            raise DatasetError(
                f"{where} frame {t}: relation id {outside} does not fit the dataset's vocabulary "
                f"(R={relations}: ids 0..{relations - 1})"
            )
        graphs.append(graph)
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


@dataclass(frozen=True)
class _Entry:
    """A clip's entry in the index, checked, before its file is read."""

    number: int
    name: str
    label: int
    impact_frame: int | None
    frames: int
    file: Path
    sha256: str


def _entry(folder: Path, entry, number: int, horizon_frames: int) -> _Entry:
    """Clip ``number``'s entry; its impact at most ``horizon_frames`` past its last frame."""
    where = f"{folder / INDEX}: clip {number}"
    if not isinstance(entry, dict):
        raise DatasetError(f"{where} must be an object")
    name = _field(entry, "name", str, where)
    label = _field(entry, "label", int, where)
    if label not in (0, 1):
        raise DatasetError(f"{where}: 'label' must be 0 (safe) or 1 (collision), not {label}")
    frames = _field(entry, "frames", int, where)
    impact = _field(entry, "impact_frame", (int, type(None)), where)
    if frames < 1 or (impact is not None and not (label == 1 and impact >= 0)):
        raise DatasetError(f"{where}: needs frames >= 1, and an impact_frame (0 or more) only in a collision clip")
    if impact is not None and impact > frames - 1 + horizon_frames:
        raise DatasetError(
            f"{where}: its impact_frame {impact} lies past its {frames} frames and the {horizon_frames} frames of "
            f"horizon the provenance records (at most frame {frames - 1 + horizon_frames}): {REMAKE}"
        )
    file = folder / _field(entry, "file", str, where)
    if folder.resolve() not in file.resolve().parents:
        raise DatasetError(f"{where}: its file {entry['file']} lies outside the dataset folder")
    return _Entry(number, name, label, impact, frames, file, _field(entry, "sha256", str, where))


def _arrays_digest(arrays: dict[str, np.ndarray]) -> str:
    """What a clip holds (its arrays' names, types, shapes and bytes), whatever its archive's own bytes."""
    digest = hashlib.sha256()
    for key in sorted(arrays):
        digest.update(f"{key} {arrays[key].dtype.str} {arrays[key].shape}\n".encode())
        digest.update(np.ascontiguousarray(arrays[key]).tobytes())
    return digest.hexdigest()


def _no_copies(clips: list[tuple[Clip, str]], index_path: Path) -> None:
    """Refuse a clip whose arrays are another's under a second name: a copy can land in
    both the training and the test clips of a fold, and inflate its figures in silence."""
    repeat = first_repeat(digest for _, digest in clips)
    if repeat:
        first, again = (clips[number][0].name for number in repeat)
        raise DatasetError(
            f"{index_path}: clips {first!r} and {again!r} hold the same scene graphs and frames: remove the "
            "copy, or give --copies-meant if the clips are meant to be equal"
        )


def _unique(entries: list[_Entry], index_path: Path) -> None:
    """Refuse two entries of one name or one file, whichever comes first (the name at one entry)."""
    named = first_repeat(entry.name for entry in entries)
    stored = first_repeat(entry.file.resolve() for entry in entries)
    if named and (not stored or named[1] <= stored[1]):
        (first, again), what = named, f"named {entries[named[1]].name!r}"
    elif stored:
        (first, again), what = stored, f"stored in {entries[stored[1]].file}"
    else:
        return
    raise DatasetError(
        f"{index_path}: clips {entries[first].number} and {entries[again].number} are both {what}: each clip needs "
        f"its own name and file ({REMAKE})"
    )


def _check_claims(archive, file: Path) -> None:
    """Refuse a member whose header claims more bytes than the member holds, before
    NumPy allocates them (a forged shape of 10^12 rows)."""
    for info in archive.zip.infolist():
        with archive.zip.open(info) as member:
            version = np.lib.format.read_magic(member)
            read_header = (
                np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            )
            shape, _, dtype = read_header(member)
            claimed = math.prod(shape) * dtype.itemsize
            if claimed > info.file_size:
                raise DatasetError(
                    f"{file}: its {info.filename} claims a {list(shape)} array of {claimed} bytes, more than the "
                    f"{info.file_size} it holds: {REMAKE}"
                )


def _read_clip(entry: _Entry, relations: int, features: int) -> tuple[Clip, str]:
    """The clip of ``entry``, and the digest of what it holds."""
    file = entry.file
    data = _as_dataset_error(read_input, file, "clip archive")
    # The index pins each clip's bytes, so that the index's own hash (which a training
    # run records) stands for the whole dataset.
    if hashlib.sha256(data).hexdigest() != entry.sha256.lower():
        raise DatasetError(f"{file} is damaged or was changed (its sha256 is not the one {INDEX} gives): {REMAKE}")
    try:
        archive = np.load(io.BytesIO(data), allow_pickle=False)
        if not isinstance(archive, np.lib.npyio.NpzFile):  # np.load gives a lone .npy's array itself
            raise DatasetError(f"{file} is one NumPy array (.npy), not an archive of a clip's arrays (.npz): {REMAKE}")
        with archive:  # arrays are read here, lazily, so a damaged member is met here
            _check_claims(archive, file)
            arrays = {key: archive[key] for key in archive.files}
    except ValueError as exc:
        raise DatasetError(f"{file} is not a NumPy archive of plain arrays: {first_line(exc)}") from exc
    except (EOFError, zipfile.BadZipFile, zlib.error) as exc:  # truncated, emptied or bit-flipped
        raise DatasetError(f"{file} is damaged ({first_line(exc)}): {REMAKE}") from exc
    unknown = sorted(set(arrays) - set(GRAPH_ARRAYS) - {"images"})
    if unknown:
        raise DatasetError(f"{file} holds {', '.join(unknown)}, which is no array of the format: {REMAKE}")
    where = f"{file} (clip {entry.name})"
    graphs = _graphs(arrays, where, entry.frames, features, relations)
    images = _images(arrays, where, entry.frames)
    if graphs is None and images is None:
        raise DatasetError(f"{where} holds neither scene graphs nor frames")
    return Clip(entry.name, entry.label, entry.impact_frame, graphs, images), _arrays_digest(arrays)


def read_dataset(folder: str | Path, copies_meant: bool = False) -> Dataset:
    """The dataset in ``folder``, every clip checked; a clip that holds another's arrays
    is refused unless ``copies_meant``."""
    folder = Path(folder)
    index_path = folder / INDEX
    if _as_dataset_error(path_kind, index_path) == "missing":
        raise DatasetError(
            f"{folder} is not a dataset: it has no {INDEX} (make one with sg2vec-edge simulate, extract or convert)"
        )
    index = _as_dataset_error(read_json, index_path, "dataset index")
    if not isinstance(index, dict) or index.get("schema") != SCHEMA:
        raise DatasetError(f"{index_path} is not a {SCHEMA} index")
    vocabulary = index.get("vocabulary")
    if not isinstance(vocabulary, dict) or not all(
        isinstance(vocabulary.get(k), list) and all(isinstance(v, str) for v in vocabulary[k])
        for k in ("relations", "node_types", "extra_features")
    ):
        raise DatasetError(f"{index_path}: 'vocabulary' must give relations, node_types and extra_features (names)")
    relations = len(vocabulary["relations"])
    features = len(vocabulary["node_types"]) + len(vocabulary["extra_features"])
    if relations < 1 or features < 1:
        raise DatasetError(
            f"{index_path}: its vocabulary has R={relations} relations and F={features} node features; a scene "
            f"graph needs at least one of each: {REMAKE}"
        )
    fps = index.get("fps")
    if fps is not None and not (is_number(fps) and fps > 0):
        raise DatasetError(f"{index_path}: 'fps' must be a positive number or null")
    provenance = index.get("provenance") or {}
    if not isinstance(provenance, dict):
        raise DatasetError(f"{index_path}: 'provenance' must be an object or null, not {type(provenance).__name__}")
    horizon = provenance.get("horizon_frames")
    horizon = 0 if horizon is None else horizon  # recorded by simulate; camera clips end at their impact
    if not (isinstance(horizon, int) and not isinstance(horizon, bool) and horizon >= 0):
        raise DatasetError(f"{index_path}: provenance's 'horizon_frames' must be a whole number of frames, 0 or more")
    entries = index.get("clips")
    if not isinstance(entries, list) or not entries:
        raise DatasetError(f"{index_path}: 'clips' must be a non-empty list")
    entries = [_entry(folder, entry, number, horizon) for number, entry in enumerate(entries)]
    _unique(entries, index_path)
    read = [_read_clip(entry, relations, features) for entry in entries]
    if not copies_meant:
        _no_copies(read, index_path)
    return Dataset(folder, [clip for clip, _ in read], vocabulary, fps, provenance)
