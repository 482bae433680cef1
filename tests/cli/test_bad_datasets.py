"""Bad inputs of ``simulate``, ``extract`` and ``convert``: their options and the files
they read: each exits 2 with one line and leaves everything as it was
(``bad_inputs.refused``)."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
from bad_inputs import (
    PINHOLE,
    good_frame,
    names_too_long,
    refused,
    scene_graph_pickle,
)

# Each case: (id, files to create in the scratch folder: name -> text or bytes, argv, the line).
# The scratch folder already holds export/ (a good export of both models) and good.json.
CASES = [
    # simulate's horizon and train's learning rate: numbers in their range
    (
        "a horizon past 3 s",
        {},
        ["simulate", "--clips", "1", "--horizon", "3.5", "--out", "ds"],
        "must be in [0, 3], got 3.5",
    ),
    (
        "a negative horizon",
        {},
        ["simulate", "--clips", "1", "--horizon", "-0.5", "--out", "ds"],
        "must be in [0, 3], got -0.5",
    ),
    ("a horizon of nan", {}, ["simulate", "--clips", "1", "--horizon", "nan", "--out", "ds"], "finite number"),
    # The scene graphs' rules and view, the epoch's validation share, the weight decay
    ("an unknown view", {}, ["simulate", "--clips", "1", "--view", "up", "--out", "ds"], "invalid choice: 'up'"),
    ("a range of 0 m", {}, ["simulate", "--clips", "1", "--range", "0", "--out", "ds"], "must be more than 0"),
    ("yards", {}, ["simulate", "--clips", "1", "--distance-unit", "yd", "--out", "ds"], "invalid choice: 'yd'"),
    # --workers and --cluster: a count within the CPUs, an address of a scheduler, not both
    ("no workers", {}, ["simulate", "--clips", "1", "--workers", "0", "--out", "ds"], "must be at least 1, got 0"),
    (
        "more workers than CPUs",
        {},
        ["simulate", "--clips", "1", "--workers", "4096", "--out", "ds"],
        "more worker processes than the CPUs this process may use only contend",
    ),
    # detections: a heading that is not a number
    (
        "a detection's heading is a word",
        {
            "d.json": json.dumps(
                {"clips": [{"label": 0, "frames": [[{"type": "car", "x": 9, "y": 0, "heading": "north"}]]}]}
            )
        },
        ["extract", "d.json", "--out", "ds"],
        "frame 0 object 0: heading",
    ),
    (
        "extract a box above the horizon",
        {
            "d.json": json.dumps(
                {
                    "calibration": PINHOLE,
                    "clips": [{"label": 0, "frames": [[{"type": "car", "box": [300, 60, 340, 100]}]]}],
                }
            )
        },
        ["extract", "d.json", "--out", "new"],
        "d.json: clip 0 frame 0 object 0: the bottom centre of its box, (320, 100) px, is on or above the calibration's",
    ),
    (
        "extract a text file named .mp4",
        {
            "clip.mp4": "not a video\n",
            "d.json": json.dumps({"clips": [{"label": 0, "video": "clip.mp4", "frames": [[]]}]}),
        },
        ["extract", "d.json", "--out", "new"],
        "OpenCV could not decode any frame of clip.mp4 ([mov,mp4,m4a,3gp,3g2,mj2] moov atom not found)",
    ),
    (
        "a calibration point past float32",
        {
            "d.json": json.dumps(
                {
                    "calibration": {**PINHOLE, "image_points": [[20, 440], [1e39, 440], [395, 290], [245, 290]]},
                    "clips": [{"label": 0, "frames": [[{"type": "car", "box": [300, 300, 340, 400]}]]}],
                }
            )
        },
        ["extract", "d.json", "--out", "new"],
        "image_points: a point beyond 1e+06 px or ft is no camera's",
    ),
    (
        "convert a relation id past the vocabulary",
        {"sg.pkl": scene_graph_pickle([{"sequence": [{**good_frame(), "edge_attr": np.array([50, 0])}], "label": 1}])},
        ["convert", "--scene-graphs", "sg.pkl", "--out", "new"],
        "sg.pkl: clip 0 frame 0: relation id 50 is outside the sg-collision-prediction vocabulary's 0..11",
    ),
    (
        "DPM labels of ragged lists",
        {"frames.pkl": pickle.dumps([(np.zeros((2, 5, 64, 64)), [[0], [0, 0]], "c1")])},
        ["convert", "--frames", "frames.pkl", "--out", "new"],
        "frames.pkl: clip c1: the labels must be one 0 or 1 per window",
    ),
    (
        "a label of ragged lists",
        {"sg.pkl": scene_graph_pickle([{"sequence": [good_frame()], "label": [[0], [0, 0]]}])},
        ["convert", "--scene-graphs", "sg.pkl", "--out", "new"],
        "the label must be 0 (safe) or 1 (collision), not '[[0], [0, 0]]'",
    ),
    (
        "two detection clips of one name",
        {"d.json": json.dumps({"clips": [{"name": "a", "label": 0, "frames": [[]]}] * 2})},
        ["extract", "d.json", "--out", "new"],
        "d.json: clips 0 and 1 are both named 'a': a dataset names each clip once (give each its own name)",
    ),
    *[
        (
            f"a cluster host {label} no resolver takes",
            {},
            ["simulate", "--clips", "1", "--cluster", f"tcp://{host}:8786", "--out", "new"],
            f"its host {host} is no name a resolver takes: its parts, between dots, are 1 to 63 characters",
        )
        for label, host in (("of a 64-character label", "a" * 64), ("with an empty label", "a..b"), ("of a dot", "."))
    ],
    *names_too_long("simulate", "extract", "convert"),
]


@pytest.mark.parametrize("files,argv,message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_each_bad_input_of_datasets_exits_2_with_one_line_and_leaves_everything_as_it_was(
    default_export, tmp_path, files, argv, message
):
    refused(default_export[0], tmp_path, files, argv, message)
