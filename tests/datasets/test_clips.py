"""This project's dataset format: its round trip, what it refuses, and the ways into it
(the public pickles, a detections file with a video)."""

from __future__ import annotations

import hashlib
import json
import pickle

import cv2
import numpy as np
import pytest
from conftest import assert_user_error, run_cli
from test_datasets import generator_class, write_scene_graph_dataset  # noqa: F401 - a fixture

from sg2vec_edge.datasets.format import Clip, write_dataset
from sg2vec_edge.datasets.reading import read_dataset
from sg2vec_edge.errors import DatasetError
from sg2vec_edge.scenegraph.synthetic import random_clip
from sg2vec_edge.scenegraph.vocabulary import SG_COLLISION


def small_clips(seed: int = 3) -> list[Clip]:
    """The same three clips at every call, whichever test asks first."""
    rng = np.random.default_rng(seed)
    return [
        Clip("a", 1, 5, random_clip(rng, 6, 4), rng.integers(0, 256, (6, 64, 64), dtype=np.uint8)),
        Clip("b", 0, None, random_clip(rng, 7, 3), None),
        Clip("c", 0, None, None, rng.integers(0, 256, (5, 64, 64), dtype=np.uint8)),
    ]


def test_a_dataset_reads_back_as_written(tmp_path):
    clips = small_clips()
    write_dataset(tmp_path / "ds", clips, SG_COLLISION, 15, {"source": "test"})
    assert [p.name for p in tmp_path.iterdir()] == ["ds"]  # no temporary left beside it
    dataset = read_dataset(tmp_path / "ds")
    assert dataset.fps == 15 and dataset.provenance == {"source": "test"}
    assert dataset.vocabulary["relations"][1] == "near_coll"
    for got, want in zip(dataset.clips, clips):
        assert (got.name, got.label, got.impact_frame, got.length) == (
            want.name,
            want.label,
            want.impact_frame,
            want.length,
        )
        assert (got.graphs is None) == (want.graphs is None) and (got.images is None) == (want.images is None)
        for g, w in zip(got.graphs or (), want.graphs or ()):
            np.testing.assert_array_equal(g.node_features, w.node_features)
            np.testing.assert_array_equal(g.edge_index, w.edge_index)
            np.testing.assert_array_equal(g.edge_type, w.edge_type)
        if want.images is not None:
            np.testing.assert_array_equal(got.images, want.images)


def test_an_existing_folder_is_never_written_into(tmp_path):
    (tmp_path / "ds").mkdir()
    with pytest.raises(DatasetError, match="already exists"):
        write_dataset(tmp_path / "ds", small_clips(), SG_COLLISION, 15, {})


def test_extract_names_the_max_nodes_a_crowded_dataset_needs(tmp_path):
    crowd = [{"type": "pedestrian", "x": 5.0 + i, "y": 0.1 * i - 2} for i in range(55)]  # all ahead, in view
    (tmp_path / "det.json").write_text(json.dumps({"clips": [{"name": "c", "label": 0, "frames": [crowd] * 3}]}))
    result = run_cli("extract", str(tmp_path / "det.json"), "--out", str(tmp_path / "ds"))
    assert result.returncode == 0, result.stderr
    # 60 nodes in every frame: twice that, to a multiple of 8.
    assert (
        "60 to 60 nodes, 99.9% of the frames at most 60: export sg2vec with --max-nodes 120 (the default 32 holds "
        "0.0% of the frames)" in result.stdout
    )


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda index: index["clips"][0].update(label=2), "'label' must be 0 (safe) or 1"),
        (
            lambda index: index["clips"][1].update(impact_frame=3),
            "an impact_frame (0 or more) only in a collision clip",
        ),
        (lambda index: index["clips"][0].update(frames=9), "must hold 9 counts"),
        (lambda index: index["clips"][0].update(file="../../etc/passwd"), "outside the dataset folder"),
        (lambda index: index.update(schema="other/1"), "is not a sg2vec-edge.dataset/1 index"),
        (lambda index: index["vocabulary"].update(relations=["isIn"]), "does not fit the dataset's vocabulary"),
    ],
)
def test_a_damaged_index_is_refused_naming_what_is_wrong(tmp_path, change, message):
    write_dataset(tmp_path / "ds", small_clips(), SG_COLLISION, 15, {})
    path = tmp_path / "ds" / "dataset.json"
    index = json.loads(path.read_text())
    change(index)
    path.write_text(json.dumps(index))
    with pytest.raises(DatasetError, match=message.replace("(", r"\(").replace(")", r"\)")):
        read_dataset(tmp_path / "ds")


def rehash(folder, number: int) -> None:
    """Write clip ``number``'s present sha256 into the index, as a tool that rewrote
    the clip and its index would."""
    index = json.loads((folder / "dataset.json").read_text())
    entry = index["clips"][number]
    entry["sha256"] = hashlib.sha256((folder / entry["file"]).read_bytes()).hexdigest()
    (folder / "dataset.json").write_text(json.dumps(index))


def test_a_clip_archive_holding_a_pickle_is_refused(tmp_path):
    write_dataset(tmp_path / "ds", small_clips(), SG_COLLISION, 15, {})
    np.savez(tmp_path / "ds" / "clips" / "00001.npz", node_counts=np.array([object()], dtype=object))
    rehash(tmp_path / "ds", 1)
    with pytest.raises(DatasetError, match="not a NumPy archive of plain arrays"):
        read_dataset(tmp_path / "ds")


DAMAGES = {
    "truncated": lambda b: b[: len(b) // 2],
    "emptied": lambda b: b"",
    "bits flipped": lambda b: b[:-200] + bytes(x ^ 0xFF for x in b[-200:-100]) + b[-100:],
}


@pytest.mark.parametrize("damage", DAMAGES.values(), ids=DAMAGES.keys())
def test_a_damaged_clip_archive_is_one_line_naming_it(tmp_path, damage):
    write_dataset(tmp_path / "ds", small_clips(), SG_COLLISION, 15, {})
    archive = tmp_path / "ds" / "clips" / "00000.npz"
    archive.write_bytes(damage(archive.read_bytes()))
    with pytest.raises(
        DatasetError, match=r"00000\.npz is damaged or was changed \(its sha256 .+\): make the dataset again"
    ):
        read_dataset(tmp_path / "ds")
    rehash(tmp_path / "ds", 0)  # the index rewritten to match: the archive itself is refused
    with pytest.raises(DatasetError, match=r"00000\.npz is damaged \(.+\): make the dataset again"):
        read_dataset(tmp_path / "ds")


def test_a_clip_changed_into_another_valid_one_is_refused(tmp_path):
    clips = small_clips()
    write_dataset(tmp_path / "ds", clips, SG_COLLISION, 15, {})
    write_dataset(tmp_path / "other", clips[::-1], SG_COLLISION, 15, {})
    (tmp_path / "ds" / "clips" / "00000.npz").write_bytes((tmp_path / "other" / "clips" / "00000.npz").read_bytes())
    with pytest.raises(DatasetError, match=r"00000\.npz is damaged or was changed"):
        read_dataset(tmp_path / "ds")
    index = json.loads((tmp_path / "ds" / "dataset.json").read_text())
    del index["clips"][0]["sha256"]
    (tmp_path / "ds" / "dataset.json").write_text(json.dumps(index))
    with pytest.raises(DatasetError, match="clip 0: 'sha256' must be a string, not null"):
        read_dataset(tmp_path / "ds")


def test_convert_joins_the_public_pickles_of_one_dataset(tmp_path, generator_class):  # noqa: F811
    clip = write_scene_graph_dataset(tmp_path / "sg.pkl", generator_class, 4)
    frames = np.random.default_rng(4).integers(0, 256, (len(clip), 64, 64)).astype(np.float64)
    windows = np.stack([frames[t : t + 5] for t in range(len(clip) - 4)])
    with open(tmp_path / "dpm.pkl", "wb") as handle:
        pickle.dump([(windows, np.ones(len(windows)), "0042")], handle)
    result = run_cli(
        "convert",
        "--scene-graphs",
        str(tmp_path / "sg.pkl"),
        "--frames",
        str(tmp_path / "dpm.pkl"),
        "--out",
        str(tmp_path / "ds"),
    )
    assert result.returncode == 0, result.stderr
    (converted,) = read_dataset(tmp_path / "ds").clips
    assert (converted.name, converted.label, converted.length) == ("0042", 1, len(clip))
    np.testing.assert_array_equal(converted.images, frames.astype(np.uint8))
    np.testing.assert_array_equal(converted.graphs[2].edge_type, clip[2].edge_type)


def write_video(path, frames: int) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (320, 240))
    for t in range(frames):
        image = np.full((240, 320, 3), 30 + 20 * t, np.uint8)
        writer.write(image)
    writer.release()


def test_extract_makes_a_dataset_from_boxes_and_a_video(tmp_path):
    write_video(tmp_path / "clip.avi", 6)
    calibration = {
        "image_points": [[100, 200], [220, 200], [260, 120], [60, 120]],
        "ground_points": [[8, -2], [8, 2], [40, 6], [40, -6]],
    }
    box_on = {"type": "car", "box": [70, 150, 130, 200]}  # bottom centre (100, 200): on the ground at (8, -2)
    frames = [[box_on], [box_on, {"type": "pedestrian", "x": 3.0, "y": 2.0}]] + [[]] * 4
    clip = {"name": "mine", "label": 1, "impact_frame": 5, "video": "clip.avi", "frames": frames}
    (tmp_path / "det.json").write_text(json.dumps({"fps": 10, "calibration": calibration, "clips": [clip]}))
    result = run_cli("extract", str(tmp_path / "det.json"), "--out", str(tmp_path / "ds"))
    assert result.returncode == 0, result.stderr
    (got,) = read_dataset(tmp_path / "ds").clips
    assert got.images.shape == (6, 64, 64) and got.images.dtype == np.uint8
    assert abs(int(got.images[5].mean()) - (30 + 20 * 5)) <= 3  # decoded, grayscale, resized
    assert [g.num_nodes for g in got.graphs] == [6, 7, 5, 5, 5, 5]
    assert "scene graphs of 5 to 7 nodes, 99.9% of the frames at most 7: the default N_max 32 holds them all" in (
        result.stdout
    )
    car = got.graphs[0]
    relations = lambda s_, d_: {int(r) for (s, d), r in zip(car.edge_index.T, car.edge_type) if (s, d) == (s_, d_)}  # noqa: E731
    # very_near (8.2 ft) both ways; the ego atDRearOf the car (14 degrees off its heading), the
    # car inDFrontOf the ego (194 degrees off its own, which is the ego's: a box has no heading).
    assert relations(4, 5) == {3, 8} and relations(5, 4) == {3, 6}


@pytest.mark.parametrize(
    "clip, message",
    [
        ({"label": 1, "frames": [[{"type": "car", "box": [0, 0, 1, 1]}]]}, "has a box but no calibration applies"),
        ({"label": 3, "frames": [[]]}, "label must be 0 (safe) or 1 (collision)"),
        ({"label": 0, "frames": [[{"type": "tractor", "x": 1, "y": 1}]]}, "unknown object type 'tractor'"),
        ({"label": 0, "frames": [[{"type": "car", "x": "near", "y": 1}]]}, "x must be a finite number"),
        ({"label": 0, "impact_frame": 0, "frames": [[]]}, "a safe clip (label 0) has no impact_frame"),
        ({"label": 0, "video": "missing.mp4", "frames": [[]]}, "does not exist"),
    ],
)
def test_extract_refuses_bad_detections_in_one_line(tmp_path, clip, message):
    (tmp_path / "det.json").write_text(json.dumps({"clips": [clip]}))
    result = run_cli("extract", str(tmp_path / "det.json"), "--out", str(tmp_path / "ds"))
    assert_user_error(result, message)
    assert not (tmp_path / "ds").exists()
