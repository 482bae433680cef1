"""Datasets: the public code's pickles, read by the allowlist unpickler and converted
(exactly, or refused naming the clip), and this project's dataset folders, whose
reader checks every array's dtype, shape and ids exactly."""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import re
import shutil
import sys
import threading
import types
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import assert_user_error, profile_cli, run_cli
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from sg2vec_edge.datasets.format import Clip, write_dataset
from sg2vec_edge.datasets.public import convert_dataset, load_dpm_clips, load_scene_graph_clips
from sg2vec_edge.datasets.reading import read_dataset
from sg2vec_edge.errors import DatasetError, PublicDatasetError, UserError
from sg2vec_edge.scenegraph.padding import scene_graph
from sg2vec_edge.scenegraph.synthetic import random_clip, random_frame
from sg2vec_edge.scenegraph.vocabulary import SG_COLLISION


@pytest.fixture
def generator_class(monkeypatch):
    """A class that lives where the public generator's node class does, so that the
    pickle names it as a real dataset does."""
    package, module = types.ModuleType("scene_graph"), types.ModuleType("scene_graph.scene_graph")

    class Node:
        restored = []  # what the real class would run on loading; must stay empty

        def __init__(self, name):
            self.name = name

        def __setstate__(self, state):
            Node.restored.append(state)

    Node.__module__, Node.__qualname__ = "scene_graph.scene_graph", "Node"
    module.Node = Node
    monkeypatch.setitem(sys.modules, "scene_graph", package)
    monkeypatch.setitem(sys.modules, "scene_graph.scene_graph", module)
    return Node


def write_scene_graph_dataset(path, node_class, protocol, clip=None):
    clip = clip or random_clip(np.random.default_rng(1), 6, 8)
    write_scene_graph_clips(path, node_class, [("0042", 1, clip)], protocol)
    return clip


def write_scene_graph_clips(path, node_class, clips, protocol=4):
    """A scene-graph pickle as the public generator writes it, of ``clips``:
    (folder name, label, scene graphs) each."""
    records = [
        {
            "sequence": [
                {
                    "node_features": torch.from_numpy(g.node_features),
                    "edge_index": torch.from_numpy(g.edge_index),
                    "edge_attr": torch.from_numpy(g.edge_type),
                    "frame_number": i,
                    "folder_name": folder,
                    "node_order": {node_class("ego"): 4, node_class("road"): 0},
                }
                for i, g in enumerate(graphs)
            ],
            "label": label,
            "folder_name": folder,
        }
        for folder, label, graphs in clips
    ]
    with open(path, "wb") as handle:
        pickle.dump((records, ["car", "lane"]), handle, protocol=protocol)


@pytest.mark.parametrize("protocol", [2, 4])
def test_a_scene_graph_pickle_loads_with_its_tensors_and_inert_node_keys(tmp_path, generator_class, protocol):
    path = tmp_path / "271-syn.pkl"
    clip = write_scene_graph_dataset(path, generator_class, protocol)
    (loaded,) = load_scene_graph_clips(path)
    assert (loaded.label, loaded.folder, len(loaded.frames)) == (1, "0042", len(clip))
    for got, want in zip(loaded.frames, clip):
        np.testing.assert_array_equal(got.node_features, want.node_features)
        np.testing.assert_array_equal(got.edge_index, want.edge_index)
        np.testing.assert_array_equal(got.edge_type, want.edge_type)
    assert generator_class.restored == []  # the node keys became inert stand-ins, not the generator's class


def test_a_pickle_that_runs_code_is_refused_and_does_not_run(tmp_path):
    marker = tmp_path / "ran"

    class RunsCode:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    path = tmp_path / "evil.pkl"
    with open(path, "wb") as handle:
        pickle.dump(([{"sequence": [RunsCode()]}], []), handle)
    with pytest.raises(PublicDatasetError, match=r"asks for posix\.system"):
        load_scene_graph_clips(path)
    assert not marker.exists()


def test_dpm_pickle(tmp_path):
    path = tmp_path / "dpm.pkl"
    windows = np.random.default_rng(0).uniform(0, 255, (7, 5, 64, 64))
    with open(path, "wb") as handle:
        pickle.dump([(windows, np.zeros(7), "0007")], handle)
    (clip,) = load_dpm_clips(path)
    assert clip.frames.shape == (7, 5, 64, 64) and clip.frames.dtype == np.float64
    with pytest.raises(PublicDatasetError, match="not a DPM dataset"):
        load_dpm_clips(_write(tmp_path / "x.pkl", {"a": 1}))


def _write(path, obj):
    with open(path, "wb") as handle:
        pickle.dump(obj, handle)
    return path


def test_profile_times_a_recorded_clip(tmp_path, generator_class, pyg_exports):
    path = tmp_path / "271-syn.pkl"
    write_scene_graph_dataset(path, generator_class, protocol=2)
    out = tmp_path / "profiles"
    result = profile_cli(
        pyg_exports[8],
        out,
        "--target",
        "host",
        "--model",
        "sg2vec",
        "--meter",
        "none",
        "--clip",
        str(path),
        "--duration",
        "0.5",
        "--idle",
        "0.1",
    )
    assert result.returncode == 0, result.stderr
    (written,) = out.glob("*.json")
    inputs = json.loads(written.read_text())["inputs"]
    assert inputs["source"].startswith("recorded clip 0042 (label 1)") and inputs["frames"] == 6


def test_a_recorded_frame_larger_than_n_max_is_a_user_error(tmp_path, generator_class, pyg_exports):
    path = tmp_path / "big.pkl"
    frames = [random_frame(np.random.default_rng(i), 55) for i in range(2)]  # 60 nodes each
    write_scene_graph_dataset(path, generator_class, protocol=2, clip=frames)
    result = profile_cli(
        pyg_exports[8], tmp_path / "p", "--target", "host", "--model", "sg2vec", "--meter", "none", "--clip", str(path)
    )
    assert_user_error(result, "N_max=32")
    assert not (tmp_path / "p").exists() or not list((tmp_path / "p").glob("*.json"))


# --- convert: exactly what the pickles hold, or one line naming the clip ---------------------------


def _with_relation(graph, relation: int):
    return scene_graph(graph.node_features, graph.edge_index, np.r_[graph.edge_type[:-1], relation])


def convert_cli(tmp_path, *args):
    return run_cli("convert", *args, "--out", str(tmp_path / "ds"), cwd=tmp_path)


@pytest.mark.parametrize("relation", [-1, 50])
def test_convert_refuses_a_relation_id_outside_the_vocabulary(tmp_path, generator_class, relation):
    clip = random_clip(np.random.default_rng(2), 4, 3)
    clip[2] = _with_relation(clip[2], relation)
    write_scene_graph_clips(
        tmp_path / "sg.pkl",
        generator_class,
        [("0001", 0, random_clip(np.random.default_rng(3), 4, 3)), ("0002", 1, clip)],
    )
    result = convert_cli(tmp_path, "--scene-graphs", "sg.pkl")
    assert_user_error(
        result, f"sg.pkl: clip 0002 frame 2: relation id {relation} is outside the sg-collision-prediction vocabulary"
    )
    assert not (tmp_path / "ds").exists()


@pytest.mark.parametrize("within", ["one clip", "two clips"])
def test_convert_refuses_clips_of_mixed_feature_width(tmp_path, generator_class, within):
    rng = np.random.default_rng(4)
    narrow, wide = random_clip(rng, 3, 2), random_clip(rng, 3, 2, extra_columns=4)  # F = 8 and 12
    clips = [("0001", 0, narrow[:2] + wide[:1])] if within == "one clip" else [("0001", 0, narrow), ("0002", 1, wide)]
    write_scene_graph_clips(tmp_path / "sg.pkl", generator_class, clips)
    result = convert_cli(tmp_path, "--scene-graphs", "sg.pkl")
    clip, frame = ("0001", 2) if within == "one clip" else ("0002", 0)
    assert_user_error(result, f"clip {clip} frame {frame} has F=12 node features, but clip 0001 has F=8")
    assert not (tmp_path / "ds").exists()


def test_convert_refuses_clips_of_one_folder_name(tmp_path, generator_class):
    rng = np.random.default_rng(5)
    write_scene_graph_clips(
        tmp_path / "sg.pkl", generator_class, [("0007", 0, random_clip(rng, 3, 2)) for _ in range(3)]
    )
    result = convert_cli(tmp_path, "--scene-graphs", "sg.pkl")
    assert_user_error(result, "sg.pkl: clips 0 and 1 are both of folder '0007'")
    assert not (tmp_path / "ds").exists()


def _frame(**changes) -> dict:
    frame = {
        "node_features": np.eye(6, 8, dtype=np.float32),
        "edge_index": np.array([[4, 5], [0, 4]]),
        "edge_attr": np.array([11, 0]),
    }
    return {**frame, **changes}


PICKLED_FRAMES = {
    "fractional edge ids": (
        _frame(edge_index=np.array([[4.0, 5.5], [0.0, 4.0]])),
        "edge_index must hold whole-number ids, not 5.5",
    ),
    "relation id NaN": (_frame(edge_attr=np.array([11.0, np.nan])), "edge_type must hold whole-number ids, not nan"),
    "edge ids past int64": (
        _frame(edge_index=np.array([[4, 2**64 - 1], [0, 4]], np.uint64)),
        "edge_index must hold whole-number ids, not 18446744073709551615",
    ),
    "complex features": (
        _frame(node_features=np.eye(6, 8) + 0.5j),
        "node_features must hold real numbers, not complex128",
    ),
    "features as text": (_frame(node_features=np.full((6, 8), "1.0")), "node_features must hold real numbers, not <U3"),
}


@pytest.mark.parametrize("frame, message", PICKLED_FRAMES.values(), ids=PICKLED_FRAMES.keys())
def test_a_pickled_frame_is_refused_rather_than_cast(tmp_path, frame, message):
    _write(tmp_path / "sg.pkl", ([{"sequence": [_frame(), frame], "label": 1}], ["car"]))
    with pytest.raises(PublicDatasetError, match=f"clip 0 frame 1: {re.escape(message)}"):
        load_scene_graph_clips(tmp_path / "sg.pkl")


def test_whole_float_ids_of_a_pickled_frame_are_taken_as_they_are(tmp_path):
    _write(
        tmp_path / "sg.pkl",
        ([{"sequence": [_frame(edge_index=np.array([[4.0, 5.0], [0.0, 4.0]]))], "label": 1}], ["car"]),
    )
    ((graph,),) = [c.frames for c in load_scene_graph_clips(tmp_path / "sg.pkl")]
    assert graph.edge_index.dtype == np.int64 and graph.edge_index.tolist() == [[4, 5], [0, 4]]


def dpm_pickle(path, clips) -> None:
    """A DPM pickle of ``clips``: (windows, labels, folder name) each."""
    with open(path, "wb") as handle:
        pickle.dump(list(clips), handle)


def stride_windows(frames: np.ndarray) -> np.ndarray:
    return np.stack([frames[t : t + 5] for t in range(len(frames) - 4)]).astype(np.float64)


FRAMES = np.random.default_rng(6).integers(0, 256, (9, 64, 64)).astype(np.float64)


def _pixel(value):
    def change(windows):
        windows[2, 4, 10, 20] = value
        return windows

    return change


WINDOW_DAMAGES = {
    "pixel 1000": (_pixel(1000.0), "its windows hold the pixel 1000, not a whole number 0-255"),
    "pixel -50": (_pixel(-50.0), "its windows hold the pixel -50, not a whole number 0-255"),
    "normalised to [0, 1]": (lambda w: w / 255.0, "not a whole number 0-255: convert expects raw 0-255 frames"),
    "normalised black and white": (
        lambda w: (w > 127).astype(np.float64),
        "all 0 or 1, as if normalised to [0, 1]: convert expects raw 0-255 frames",
    ),
    "windows reversed": (lambda w: w[::-1].copy(), "the first 4 frames of window 1 are not the last 4 of window 0"),
    "windows of two clips": (
        lambda w: np.concatenate([w[:3], stride_windows(FRAMES[::-1])[3:]]),
        "the first 4 frames of window 3 are not the last 4 of window 2",
    ),
}


@pytest.mark.parametrize("damage, message", WINDOW_DAMAGES.values(), ids=WINDOW_DAMAGES.keys())
def test_convert_refuses_windows_it_would_have_to_change(tmp_path, damage, message):
    windows = damage(stride_windows(FRAMES))
    dpm_pickle(tmp_path / "dpm.pkl", [(stride_windows(FRAMES), np.zeros(5), "0001"), (windows, np.ones(5), "0002")])
    result = convert_cli(tmp_path, "--frames", "dpm.pkl")
    assert_user_error(result, "dpm.pkl: clip 0002: ", message)
    assert not (tmp_path / "ds").exists()


def test_windows_labelled_both_ways_within_a_clip_are_refused(tmp_path):
    dpm_pickle(tmp_path / "dpm.pkl", [(stride_windows(FRAMES), np.array([1, 0, 1, 0, 1]), "0001")])
    result = convert_cli(tmp_path, "--frames", "dpm.pkl")
    assert_user_error(result, "dpm.pkl: clip 0001: its windows are labelled both 0 and 1")
    assert not (tmp_path / "ds").exists()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    window=st.integers(0, 4),
    frame=st.integers(0, 4),
    value=st.one_of(
        st.integers(-300, 600).map(float), st.floats(-2, 300, allow_nan=False), st.sampled_from([0.5, 255.0, 256.0])
    ),
    scale=st.sampled_from([1.0, 1.0, 1 / 255]),
)
def test_converted_frames_give_back_the_windows_exactly_or_the_clip_is_refused(tmp_path, window, frame, value, scale):
    windows = stride_windows(FRAMES) * scale
    windows[window, frame, 3, 7] = value
    folder = tmp_path / "ds"
    shutil.rmtree(folder, ignore_errors=True)
    dpm_pickle(tmp_path / "dpm.pkl", [(windows, np.ones(len(windows)), "0001")])
    try:
        convert_dataset(None, tmp_path / "dpm.pkl", folder)
    except UserError as exc:
        assert "\n" not in str(exc) and "clip 0001" in str(exc)
        assert not folder.exists()
        return
    (clip,) = read_dataset(folder).clips
    np.testing.assert_array_equal(stride_windows(clip.images), windows)


# --- the dataset format's reader: every array exactly, or one line naming the file -----------------


def good_dataset(folder, frames_only: bool = False) -> None:
    rng = np.random.default_rng(7)
    images = rng.integers(0, 256, (5, 64, 64), dtype=np.uint8)
    clips = [
        Clip("first", 1, 3, None if frames_only else random_clip(rng, 5, 3), images),
        Clip("second", 0, None, None if frames_only else random_clip(rng, 4, 3), images[:4]),
    ]
    write_dataset(folder, clips, SG_COLLISION, 15, {})


def rewrite_clip(folder, number: int, change) -> Path:
    """Clip ``number``'s archive with its arrays put through ``change`` (a dict of
    them, changed in place), and its sha256 in the index made to match, as a tool that
    wrote both would."""
    index = json.loads((folder / "dataset.json").read_text())
    path = folder / index["clips"][number]["file"]
    with np.load(path) as archive:
        arrays = {key: archive[key] for key in archive.files}
    change(arrays)
    np.savez(path, **arrays)
    rehash(folder, number)
    return path


def rehash(folder, number: int) -> None:
    index = json.loads((folder / "dataset.json").read_text())
    entry = index["clips"][number]
    entry["sha256"] = hashlib.sha256((folder / entry["file"]).read_bytes()).hexdigest()
    (folder / "dataset.json").write_text(json.dumps(index))


def _set(key, transform):
    def change(arrays):
        arrays[key] = transform(arrays[key])

    return change


def _at(key, index, value, dtype=None):
    def change(arrays):
        array = arrays[key].astype(dtype or arrays[key].dtype)
        array[index] = value
        arrays[key] = array

    return change


def _past_first_frame(arrays):
    # A node of the clip, but not of the first frame, which has node_counts[0] = 6 nodes.
    assert arrays["node_counts"][0] == 6 and arrays["edge_counts"][0] > 0
    arrays["edge_index"][1, 0] = 6


def _wrapping_counts(arrays):
    # Counts of 2**63, 2**63, 1, 1 and n - 2: their uint64 sum wraps round to the n rows there are.
    n = len(arrays["node_features"])
    arrays["node_counts"] = np.array([2**63, 2**63, 1, 1, n - 2], np.uint64)


ARRAY_DAMAGES = {
    "node_counts of float64": (
        _set("node_counts", lambda a: a.astype(np.float64)),
        "node_counts must hold integers, not float64",
    ),
    "fractional edge ids": (_set("edge_index", lambda a: a + 0.25), "edge_index must hold integers, not float64"),
    "complex node_features": (
        _set("node_features", lambda a: a + 1j),
        "node_features must hold real floating-point numbers, not complex64",
    ),
    "edge_type NaN": (_at("edge_type", 0, np.nan, np.float64), "edge_type must hold integers, not float64"),
    "relation id -1": (_at("edge_type", 3, -1), "frame 0: relation id -1 does not fit the dataset's vocabulary"),
    "relation id R": (_at("edge_type", 3, 12), "frame 0: relation id 12 does not fit the dataset's vocabulary"),
    "edge past its frame's nodes": (_past_first_frame, "frame 0: edge_index refers to node 6"),
    "counts that add up by wrapping": (_wrapping_counts, "node_counts and edge_counts must hold 5 counts"),
}


def test_a_good_dataset_reads_back_exactly(tmp_path):
    good_dataset(tmp_path / "ds")
    first, second = read_dataset(tmp_path / "ds").clips
    assert (first.name, first.length, second.name, second.length) == ("first", 5, "second", 4)


@pytest.mark.parametrize("damage, message", ARRAY_DAMAGES.values(), ids=ARRAY_DAMAGES.keys())
def test_a_clip_array_of_another_kind_or_with_ids_out_of_range_is_refused(tmp_path, damage, message):
    good_dataset(tmp_path / "ds")
    path = rewrite_clip(tmp_path / "ds", 0, damage)
    with pytest.raises(DatasetError) as caught:
        read_dataset(tmp_path / "ds")
    assert str(caught.value).startswith(f"{path} (clip first)") and message in str(caught.value)
    assert "\n" not in str(caught.value)


def test_an_array_the_format_has_not_is_refused(tmp_path):
    good_dataset(tmp_path / "ds")
    path = rewrite_clip(tmp_path / "ds", 1, lambda arrays: arrays.update(image=arrays.pop("images")))
    with pytest.raises(DatasetError, match=f"{path} holds image, which is no array of the format"):
        read_dataset(tmp_path / "ds")


def test_a_lone_npy_in_place_of_the_npz_is_refused(tmp_path):
    good_dataset(tmp_path / "ds")
    path = tmp_path / "ds" / "clips" / "00001.npz"
    with open(path, "wb") as handle:
        np.save(handle, np.zeros(4, np.int32))
    rehash(tmp_path / "ds", 1)
    with pytest.raises(DatasetError, match=r"00001\.npz is one NumPy array \(\.npy\), not an archive"):
        read_dataset(tmp_path / "ds")


INDEX_DAMAGES = {
    "one name twice": (
        lambda index: index["clips"][1].update(name="first"),
        "clips 0 and 1 are both named 'first': each clip needs its own name and file",
    ),
    "one file twice": (
        lambda index: index["clips"][1].update(
            {key: index["clips"][0][key] for key in ("frames", "sha256")}, file="clips/./00000.npz"
        ),
        "clips 0 and 1 are both stored in",
    ),
    "no relations": (
        lambda index: index["vocabulary"].update(relations=[]),
        "its vocabulary has R=0 relations and F=8 node features",
    ),
    "no node features": (
        lambda index: index["vocabulary"].update(node_types=[], extra_features=[]),
        "its vocabulary has R=12 relations and F=0 node features",
    ),
}


@pytest.mark.parametrize("change, message", INDEX_DAMAGES.values(), ids=INDEX_DAMAGES.keys())
def test_an_index_that_repeats_a_clip_or_has_an_empty_vocabulary_is_refused(tmp_path, change, message):
    good_dataset(tmp_path / "ds", frames_only=True)  # frames only: an empty vocabulary is all that is wrong
    index = json.loads((tmp_path / "ds" / "dataset.json").read_text())
    change(index)
    (tmp_path / "ds" / "dataset.json").write_text(json.dumps(index))
    with pytest.raises(DatasetError) as caught:
        read_dataset(tmp_path / "ds")
    assert str(caught.value).startswith(str(tmp_path / "ds" / "dataset.json")) and message in str(caught.value)


def test_a_deeply_nested_index_is_one_line(tmp_path):
    (tmp_path / "ds").mkdir()
    (tmp_path / "ds" / "dataset.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(DatasetError, match="nests 100000 levels deep"):
        read_dataset(tmp_path / "ds")


def test_a_fifo_in_place_of_a_clip_is_refused_without_blocking(tmp_path):
    good_dataset(tmp_path / "ds")
    fifo = tmp_path / "ds" / "clips" / "00001.npz"
    fifo.unlink()
    os.mkfifo(fifo)
    outcome = {}

    def read():
        try:
            read_dataset(tmp_path / "ds")
        except DatasetError as exc:
            outcome["error"] = str(exc)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    reader.join(20)
    if reader.is_alive():
        with open(fifo, "wb"):  # a writer comes and goes: the blocked reader meets the end
            pass
        reader.join()
        pytest.fail("read_dataset blocked on a FIFO")
    assert str(fifo) in outcome["error"] and "not a regular file" in outcome["error"]


_VALUES = st.sampled_from([-1, 0, 1, 2, 3, 5, 11, 12, 255, 2**31, 0.5, -0.5, np.nan, np.inf, 1e39])
_DTYPES = st.sampled_from(
    [None, np.int8, np.uint8, np.int32, np.uint64, np.float16, np.float32, np.float64, np.complex64, np.bool_]
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    key=st.sampled_from(["node_counts", "node_features", "edge_counts", "edge_index", "edge_type", "images"]),
    dtype=_DTYPES,
    position=st.integers(0, 10**6),
    value=st.one_of(st.none(), _VALUES),
    cut=st.booleans(),
)
def test_a_mutated_clip_array_is_read_exactly_or_refused_in_one_line(tmp_path, key, dtype, position, value, cut):
    folder = tmp_path / "ds"
    shutil.rmtree(folder, ignore_errors=True)
    good_dataset(folder)
    mutated = {}

    def change(arrays):
        array = arrays[key]
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a cast that drops a part is the mutation, not a problem of the test
            array = array.astype(dtype) if dtype is not None else array.copy()
            if value is not None and array.size:
                try:
                    array.reshape(-1)[position % array.size] = value
                except (OverflowError, ValueError):  # a value this dtype cannot hold at all
                    assume(False)
        arrays[key] = array.reshape(-1)[:-1] if cut else array
        mutated.update(arrays)

    path = rewrite_clip(folder, 0, change)
    try:
        clip = read_dataset(folder).clips[0]
    except DatasetError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(str(path)), str(exc)
        return
    graphs = clip.graphs
    exact = {
        "node_counts": [g.num_nodes for g in graphs],
        "edge_counts": [g.edge_type.shape[0] for g in graphs],
        "edge_index": np.concatenate([g.edge_index for g in graphs], axis=1),
        "edge_type": np.concatenate([g.edge_type for g in graphs]),
        "images": clip.images,
    }
    for name, got in exact.items():
        assert np.asarray(got).shape == mutated[name].shape and (np.asarray(got) == mutated[name]).all(), name
    features = np.concatenate([g.node_features for g in graphs])  # float32, the format's and the models'
    assert mutated["node_features"].dtype.kind == "f"
    np.testing.assert_array_equal(features, mutated["node_features"].astype(np.float32))
    assert clip.images.dtype == np.uint8
