"""Bad inputs of ``profile``: its options, targets, meters, recorded clips and exported
files: each exits 2 with one line and leaves everything as it was
(``bad_inputs.refused``)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from bad_inputs import (
    dataset_files,
    good_frame,
    names_too_long,
    refused,
    scene_graph_pickle,
)
from conftest import QUICK

# Each case: (id, files to create in the scratch folder: name -> text or bytes, argv, the line).
# The scratch folder already holds export/ (a good export of both models) and good.json.
CASES = [
    # profile --remote: options refused before any connection
    (
        "remote: an env without its value",
        {},
        ["profile", "--target", "host", "--remote", "board", "--remote-env", "PATH"],
        "--remote-env takes NAME=VALUE",
    ),
    (
        "remote: an env of a bad name",
        {},
        ["profile", "--target", "host", "--remote", "board", "--remote-env", "MY-PATH=/x"],
        "--remote-env takes NAME=VALUE",
    ),
    (
        "remote: ssh options without --remote",
        {"ssh_config": "Host x\n"},
        ["profile", "--target", "host", "--ssh-config", "ssh_config"],
        "--ssh-config says how to reach a board: it needs --remote DEST",
    ),
    (
        "remote: an ssh option as the destination",
        {},
        ["profile", "--target", "host", "--remote=-oProxyCommand=touch pwned"],
        "is not an ssh destination",
    ),
    (
        "remote: one board twice",
        {},
        ["profile", "--target", "host", "--remote", "b", "--remote", "b"],
        "names a board twice",
    ),
    (
        "remote: a PyTorch runtime",
        {},
        ["profile", "--target", "host", "--remote", "b", "--runtime", "eager"],
        "--runtime eager runs PyTorch, which stays on the workstation",
    ),
    (
        "remote: pinned CPUs",
        {},
        ["profile", "--target", "host", "--remote", "b", "--cpus", "0"],
        "--cpus pins this machine's CPUs",
    ),
    (
        "remote: the ssh config is a folder",
        {"cfg/x": "x"},
        ["profile", "--target", "host", "--remote", "b", "--ssh-config", "cfg"],
        "--ssh-config cfg is not a file",
    ),
    (
        "remote: fp16 without trtexec",
        {},
        ["profile", "--target", "host", "--remote", "b", "--fp16"],
        "--fp16 builds a TensorRT engine in half precision: it needs --runtime trtexec",
    ),
    # profile: damaged or swapped artifacts, bad clips, meters and folders; all before measuring
    (
        "truncated onnx",
        {"export/sg2vec.onnx": "TRUNCATE"},
        ["profile", "--target", "host", "--model", "sg2vec", "--meter", "none", *QUICK],
        "the file is damaged or not an export",
    ),
    (
        "truncated torchscript",
        {"export/dpm.torchscript.pt": "TRUNCATE"},
        ["profile", "--target", "host", "--model", "dpm", "--runtime", "torchscript", "--meter", "none", *QUICK],
        "the file is damaged or not an export",
    ),
    (
        "the second model's file is damaged",
        {"export/dpm.onnx": "TRUNCATE"},
        ["profile", "--target", "host", "--meter", "none", *QUICK],
        "dpm.onnx (",
    ),
    (
        "dpm.onnx copied over sg2vec.onnx",
        {"export/sg2vec.onnx": "COPY export/dpm.onnx"},
        ["profile", "--target", "host", "--model", "sg2vec", "--meter", "none", *QUICK],
        "holds the dpm model, not sg2vec",
    ),
    (
        "a dataset clip larger than the export's N_max",
        dataset_files("ds", node_counts=np.array([40], np.int32), node_features=np.eye(40, 8, dtype=np.float32)),
        ["profile", "--target", "host", "--model", "sg2vec", "--meter", "none", "--clip", "ds", *QUICK],
        "clip c0 of ds: scene graph has 40 nodes but the model was exported for N_max=32",
    ),
    (
        "clip frames as lists",
        {"clip.pkl": scene_graph_pickle([{"sequence": [[1, 2, 3]], "label": 1}])},
        ["profile", "--target", "host", "--model", "sg2vec", "--meter", "none", "--clip", "clip.pkl", *QUICK],
        "frame 0 is a list, not a dict of arrays",
    ),
    (
        "clip without frames",
        {"clip.pkl": scene_graph_pickle([{"sequence": [], "label": 0}])},
        ["profile", "--target", "host", "--model", "sg2vec", "--meter", "none", "--clip", "clip.pkl", *QUICK],
        "'sequence' must be a non-empty list of frames",
    ),
    (
        "clip label 'collision'",
        {"clip.pkl": scene_graph_pickle([{"sequence": [good_frame()], "label": "collision"}])},
        ["profile", "--target", "host", "--model", "sg2vec", "--meter", "none", "--clip", "clip.pkl", *QUICK],
        "the label must be 0 (safe) or 1 (collision), not 'collision'",
    ),
    (
        "clip with ragged features",
        {"clip.pkl": scene_graph_pickle([{"sequence": [{**good_frame(), "node_features": [[1.0], [1.0, 2.0]]}]}])},
        ["profile", "--target", "host", "--model", "sg2vec", "--meter", "none", "--clip", "clip.pkl", *QUICK],
        "must be numeric and rectangular",
    ),
    (
        "clip with NaN features",
        {"clip.pkl": scene_graph_pickle([{"sequence": [{**good_frame(), "node_features": np.full((6, 8), np.nan)}]}])},
        ["profile", "--target", "host", "--model", "sg2vec", "--meter", "none", "--clip", "clip.pkl", *QUICK],
        "node_features hold NaN or infinite values",
    ),
    (
        "DPM labels 'yes'",
        {"frames.pkl": pickle.dumps([(np.zeros((2, 5, 64, 64)), ["yes", "yes"], "c1")])},
        ["profile", "--target", "host", "--model", "dpm", "--meter", "none", "--frames", "frames.pkl", *QUICK],
        "the label must be 0 (safe) or 1 (collision), not 'yes'",
    ),
    (
        "DPM windows of text",
        {"frames.pkl": pickle.dumps([("pixels", [0], "c1")])},
        ["profile", "--target", "host", "--model", "dpm", "--meter", "none", "--frames", "frames.pkl", *QUICK],
        "the windows must be a numeric array",
    ),
    (
        "meter log is a folder",
        {"log.csv/x": "x"},
        ["profile", "--target", "host", "--meter", "csv:log.csv", *QUICK],
        "is not a file",
    ),
    (
        "meter log in a missing folder",
        {},
        ["profile", "--target", "host", "--meter", "csv:nowhere/log.csv", *QUICK],
        "does not exist",
    ),
    (
        "nvml for a CPU runtime",
        {},
        ["profile", "--target", "host", "--meter", "nvml", *QUICK],
        "meter nvml cannot be used",
    ),
    (
        "profile --out is a file",
        {"taken": "x"},
        ["profile", "--target", "host", "--meter", "none", "--out", "taken", *QUICK],
        "is not a folder",
    ),
    (
        "--csv-offset nan",
        {},
        ["profile", "--target", "host", "--meter", "csv:log.csv", "--csv-offset", "nan", *QUICK],
        "must be a finite number, not nan",
    ),
    (
        "idle window too short for the meter",
        {
            "rapl/intel-rapl:0/name": "package-0\n",
            "rapl/intel-rapl:0/energy_uj": "0\n",
            "rapl/intel-rapl:0/max_energy_range_uj": "1000000\n",
        },
        ["profile", "--target", "host", "--meter", "rapl", "--rapl-root", "rapl", *QUICK, "--idle", "0.3"],
        "--idle 0.3 s is too short for meter rapl, which samples every 0.1 s",
    ),
    (
        "bad CSV format file",
        {"fmt.toml": 'delimiter = "::"\npower_column = "w"\n'},
        ["profile", "--target", "host", "--meter", "csv:log.csv", "--csv-format", "fmt.toml", *QUICK],
        "delimiter must be one character",
    ),
    (
        "--clip-index past the end",
        {"clip.pkl": scene_graph_pickle([{"sequence": [good_frame()], "label": 1}])},
        ["profile", "--target", "host", "--meter", "none", "--clip", "clip.pkl", "--clip-index", "3", *QUICK],
        "holds 1 clip:",
    ),
    # flags of another runtime, and a runtime this machine lacks, refused before the
    # missing artifacts are exported into --artifacts
    (
        "--fp16 without trtexec, artifacts missing",
        {},
        ["profile", "--target", "host", "--meter", "none", "--fp16", "--artifacts", "a", *QUICK],
        "--fp16 builds a TensorRT engine in half precision: it needs --runtime trtexec",
    ),
    (
        "trtexec that is not there, artifacts missing",
        {},
        ["profile", "--target", "host", "--runtime", "trtexec", "--trtexec", "gone", "--artifacts", "a", *QUICK],
        "no trtexec gone",
    ),
    # children that would never return: more threads than CPUs, CPUs this process may not use
    (
        "--threads 100000",
        {},
        ["profile", "--target", "host", "--meter", "none", "--threads", "100000", *QUICK],
        "100000 is more than",
    ),
    (
        "--cpus -1",
        {},
        ["profile", "--target", "host", "--meter", "none", "--cpus", "-1", *QUICK],
        "CPU -1 is not one this process may use",
    ),
    # facts that are trusted: an embedded manifest that disagrees with its graph, an old manifest that leads outside
    (
        "an ONNX file whose facts say n_max 8",
        {"export/sg2vec.onnx": "FACTS n_max=8"},
        ["profile", "--target", "host", "--model", "sg2vec", "--meter", "none", *QUICK],
        "its metadata says n_max is 8, its node_features tensor holds 32",
    ),
    (
        "an ONNX file whose facts lack weights",
        {"export/sg2vec.onnx": "FACTS weights=None"},
        ["profile", "--target", "host", "--model", "sg2vec", "--meter", "none", *QUICK],
        "its metadata has no valid weights",
    ),
    # checks that came after the work: a mistyped --artifacts, found before exporting anything into it
    (
        "a mistyped --artifacts",
        {},
        ["profile", "--target", "host", "--meter", "none", "--artifacts", "exprot", *QUICK],
        "--artifacts exprot has no sg2vec.onnx, dpm.onnx: check the folder's name",
    ),
    (
        "a rail for a meter without rails",
        {},
        ["profile", "--target", "host", "--meter", "csv:log.csv", "--rail", "VDD_IN", "--model", "sg2vec"],
        "meter csv:log.csv cannot be used: it has no rails for --rail VDD_IN to pick (tegrastats and ina3221 have)",
    ),
    *names_too_long("profile"),
]


@pytest.mark.parametrize("files,argv,message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_each_bad_input_of_profile_exits_2_with_one_line_and_leaves_everything_as_it_was(
    default_export, tmp_path, files, argv, message
):
    refused(default_export[0], tmp_path, files, argv, message)
