"""Dataset pickles of the public code, read by the allowlist unpickler."""

from __future__ import annotations

import json
import os
import pickle
import sys
import types

import numpy as np
import pytest
import torch
from conftest import assert_user_error, profile_cli

from sg2vec_edge.datasets.public import load_dpm_clips, load_scene_graph_clips
from sg2vec_edge.errors import PublicDatasetError
from sg2vec_edge.scenegraph.synthetic import random_clip, random_frame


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
    sequence = [
        {
            "node_features": torch.from_numpy(g.node_features),
            "edge_index": torch.from_numpy(g.edge_index),
            "edge_attr": torch.from_numpy(g.edge_type),
            "frame_number": i,
            "folder_name": "0042",
            "node_order": {node_class("ego"): 4, node_class("road"): 0},
        }
        for i, g in enumerate(clip)
    ]
    with open(path, "wb") as handle:
        pickle.dump(
            ([{"sequence": sequence, "label": 1, "folder_name": "0042"}], ["car", "lane"]), handle, protocol=protocol
        )
    return clip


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
    assert clip.frames.shape == (7, 5, 64, 64) and clip.frames.dtype == np.float32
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
    frames = [random_frame(np.random.default_rng(i), 40) for i in range(2)]  # 45 nodes each
    write_scene_graph_dataset(path, generator_class, protocol=2, clip=frames)
    result = profile_cli(
        pyg_exports[8], tmp_path / "p", "--target", "host", "--model", "sg2vec", "--meter", "none", "--clip", str(path)
    )
    assert_user_error(result, "N_max=16")
    assert not (tmp_path / "p").exists() or not list((tmp_path / "p").glob("*.json"))
