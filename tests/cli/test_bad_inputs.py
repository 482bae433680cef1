"""The bad-input contract, command by command: exit status 2, exactly one line on
stderr, no traceback, nothing written or left behind, earlier files intact; and
no damaged meter log ever gives a number.

A table of bad inputs runs each through the real command line in a scratch folder
that holds a good export and a good profile; hypothesis then feeds the readers of
CSV logs, target files and profiles with malformed inputs in-process; full and
read-only filesystems are real tmpfs mounts (as root; skipped elsewhere).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import pickle
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import QUICK, REPO, TESTS, assert_user_error, run_cli, run_in_new_interpreter
from filesystems import fill, snapshot, tmpfs
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from sg2vec_edge.datasets.format import SCHEMA as DATASET_SCHEMA
from sg2vec_edge.errors import UserError
from sg2vec_edge.meters.csvformat import PRESETS
from sg2vec_edge.meters.csvlog import parse_log
from sg2vec_edge.meters.energy import Window, window_energy
from sg2vec_edge.profiling.store import load_profile
from sg2vec_edge.report.table import render
from sg2vec_edge.scenegraph.vocabulary import SG_COLLISION
from sg2vec_edge.targets import load_target
from sg2vec_edge.util.tomlfile import read_toml

T0 = 1_765_000_000.0
LONG_NAME = "x" * 300  # past NAME_MAX (255) of every Linux filesystem


def measured_profile(**changes) -> dict:
    """A profile as 'sg2vec-edge profile --meter none' writes it (the fields the
    table and energy read), with ``changes`` applied."""
    profile = {
        "schema": "sg2vec-edge.profile/2",
        "model": "sg2vec",
        "runtime": "onnxruntime",
        "target": "host",
        "host": {"cpu": "CPU X"},
        "timing": {"intra_op_threads": 1},
        "ait_ms": {"mean": 0.25, "p50": 0.25, "p90": 0.3, "p99": 0.4, "std": 0.01, "n": 4000},
        "size_kb": 310.0,
        "power_w": None,
        "energy_per_frame_mj": None,
        "meter": None,
        "meter_samples": None,
        "warnings": [],
        "windows": {
            "idle": {"start": T0, "end": T0 + 5, "start_monotonic": 100.0, "end_monotonic": 105.0},
            "run": {"start": T0 + 5, "end": T0 + 15, "start_monotonic": 105.0, "end_monotonic": 115.0},
        },
    }
    profile.update(changes)
    return profile


def metered_profile(channels: dict | None = None, clock: str = "monotonic", samples_changes=None, **changes) -> dict:
    """measured_profile with a tegrastats meter's figures and its samples, 0.5 s apart
    over the windows (monotonic 100 to 115), 2 W throughout."""
    samples = {
        "kind": "power",
        "clock": clock,
        "times_s": [99.0 + 0.5 * i for i in range(40)],
        "channels": channels or {"VDD_IN": [2.0] * 40},
        "counter_scale_j": 1.0,
        "counter_range": None,
        **(samples_changes or {}),
    }
    figures = {
        "power_w": {"idle": 2.0, "run": 2.0, "net": 0.0},
        "energy_per_frame_mj": {"gross": 0.5, "net": 0.0},
        "meter": {"kind": "tegrastats", "rails": ["VDD_IN"]},
        "meter_samples": samples,
    }
    return measured_profile(**{**figures, **changes})


def generic_log(power, times=None) -> str:
    times = times if times is not None else [T0 - 1 + 0.5 * i for i in range(len(power))]
    return "timestamp,power\n" + "".join(f"{t},{p}\n" for t, p in zip(times, power))


GOOD_POWER = [2.0] * 36  # 0.5 s apart from T0 - 1: covers both windows


def host_target(**onnx) -> str:
    table = {"exporter": '"dynamo"', "opset": "18", **onnx}
    lines = "".join(f"{k} = {v}\n" for k, v in table.items())
    return f'name = "mine"\ndescription = "x"\narch = "any"\n\n[onnx]\n{lines}'


def scene_graph_pickle(clips) -> bytes:
    return pickle.dumps((clips, ["car"]), protocol=4)


def good_frame() -> dict:
    return {
        "node_features": np.eye(6, 8, dtype=np.float32),
        "edge_index": np.array([[4, 5], [0, 4]]),
        "edge_attr": np.array([11, 0]),
    }


def dataset_folder(folder: str, clips: list[dict]) -> dict:
    """The files of a dataset folder of ``clips`` (each the arrays of one clip, as the
    format stores them), every other one a collision: name -> content."""
    files, entries = {}, []
    for number, arrays in enumerate(clips):
        archive = io.BytesIO()
        np.savez(archive, **arrays)
        file = f"clips/{number:05d}.npz"
        files[f"{folder}/{file}"] = archive.getvalue()
        frames = len(arrays["images"] if "images" in arrays else arrays["node_counts"])
        entries.append(
            {"name": f"c{number}", "label": number % 2, "impact_frame": None, "frames": frames, "file": file,
             "sha256": hashlib.sha256(archive.getvalue()).hexdigest()}
        )  # fmt: skip
    index = {"schema": DATASET_SCHEMA, "vocabulary": SG_COLLISION.as_dict(), "frame_size": 64, "fps": 15,
             "provenance": {}, "clips": entries}  # fmt: skip
    files[f"{folder}/dataset.json"] = json.dumps(index)
    return files


def dataset_arrays(**arrays) -> dict:
    """One clip of one frame as the format stores it: good_frame's arrays, ``arrays`` over them."""
    frame = good_frame()
    return {
        "node_counts": np.array([6], np.int32),
        "node_features": frame["node_features"],
        "edge_counts": np.array([2], np.int32),
        "edge_index": frame["edge_index"].astype(np.int64),
        "edge_type": frame["edge_attr"].astype(np.int64),
        **arrays,
    }


def dataset_files(folder: str, **arrays) -> dict:
    """A dataset folder whose one clip, of one frame, holds ``arrays`` over good_frame's."""
    return dataset_folder(folder, [dataset_arrays(**arrays)])


def forged_header_dataset(folder: str) -> dict:
    """A dataset folder of one clip whose node_features member's header claims 10^12
    rows, while the member holds 64 bytes."""
    files = dataset_files(folder)
    source = zipfile.ZipFile(io.BytesIO(files[f"{folder}/clips/00000.npz"]))
    forged = io.BytesIO()
    with zipfile.ZipFile(forged, "w") as archive:
        for info in source.infolist():
            data = source.read(info)
            if info.filename == "node_features.npy":
                header = io.BytesIO()
                np.lib.format.write_array_header_1_0(
                    header, {"descr": "<f4", "fortran_order": False, "shape": (10**12, 8)}
                )
                data = header.getvalue() + bytes(64)
            archive.writestr(info.filename, data)
    index = json.loads(files[f"{folder}/dataset.json"])
    index["clips"][0]["sha256"] = hashlib.sha256(forged.getvalue()).hexdigest()
    return {f"{folder}/dataset.json": json.dumps(index), f"{folder}/clips/00000.npz": forged.getvalue()}


# A level camera 4 ft up, focal length 500 px, its horizon the row v = 240.
PINHOLE = {
    "image_points": [[20, 440], [620, 440], [395, 290], [245, 290]],
    "ground_points": [[10, -6], [10, 6], [40, 6], [40, -6]],
}


def frames_dataset(folder: str, lengths: list[int]) -> dict:
    """A dataset folder of frames-only clips of ``lengths`` frames, clip k's all of grey k."""
    return dataset_folder(folder, [{"images": np.full((n, 64, 64), k, np.uint8)} for k, n in enumerate(lengths)])


# Each case: (id, files to create in the scratch folder: name -> text or bytes, argv).
# The scratch folder already holds export/ (a good export of both models) and good.json.
CASES = [
    # export: target files of the wrong types or impossible opsets
    (
        "target onnx is a number",
        {"mine.toml": 'name = "mine"\ndescription = "x"\narch = "any"\nonnx = 5\n'},
        ["export", "--target", "mine.toml", "--out", "new"],
        "onnx must be a table, not 5",
    ),
    (
        "target opset is a word",
        {"mine.toml": host_target(opset='"eighteen"')},
        ["export", "--target", "mine.toml", "--out", "new"],
        "onnx.opset must be a whole number, not 'eighteen'",
    ),
    (
        "target meters is a string",
        {"mine.toml": host_target() + '\n[power]\nmeters = "rapl"\n'},
        ["export", "--target", "mine.toml", "--out", "new"],
        "power.meters must be an array of strings",
    ),
    (
        "legacy opset 5",
        {"mine.toml": host_target(exporter='"legacy"', opset="5")},
        ["export", "--target", "mine.toml", "--out", "new"],
        "legacy exporter writes these models at opsets 9 to 17",
    ),
    (
        "dynamo opset 99",
        {"mine.toml": host_target(opset="99")},
        ["export", "--target", "mine.toml", "--out", "new"],
        "dynamo exporter writes these models at opsets 18 to 23",
    ),
    (
        "opset without export_opset",
        {"mine.toml": host_target(exporter='"legacy"', opset="7")},
        ["export", "--target", "mine.toml", "--out", "new"],
        "legacy exporter writes these models at opsets 9 to 17",
    ),
    (
        "ir_version 99",
        {"mine.toml": host_target(ir_version="99")},
        ["export", "--target", "mine.toml", "--out", "new"],
        "onnx.ir_version must be from 3 to 10",
    ),
    (
        "empty op list",
        {"mine.toml": host_target(allowed_ops="[]")},
        ["export", "--target", "mine.toml", "--out", "new"],
        "onnx.allowed_ops is empty",
    ),
    (
        "target is not TOML",
        {"mine.toml": "name = \n"},
        ["export", "--target", "mine.toml", "--out", "new"],
        "cannot read target file mine.toml",
    ),
    (
        "target is binary",
        {"mine.toml": bytes(range(256))},
        ["export", "--target", "mine.toml", "--out", "new"],
        "cannot read target file mine.toml",
    ),
    (
        "target is a folder",
        {"dir.toml/x": "x"},
        ["export", "--target", "dir.toml", "--out", "new"],
        "cannot read target file dir.toml",
    ),
    ("unknown target", {}, ["export", "--target", "jetson-thor", "--out", "new"], "choose one of agx-orin"),
    ("--out is a file", {"taken": "x"}, ["export", "--out", "taken/sub"], "is not a folder"),
    (
        "checkpoint is garbage",
        {"ckpt.pt": b"\x80\x04garbage"},
        ["export", "--model", "sg2vec", "--checkpoint", "ckpt.pt", "--out", "new"],
        "ckpt.pt",
    ),
    (
        "checkpoint is a text file",
        {"ckpt.pt": "root:x:0:0:root:/root:/bin/bash\ndaemon:x:1:1:daemon:/usr/sbin:/usr/sbin/nologin\n"},
        ["export", "--model", "dpm", "--checkpoint", "ckpt.pt", "--out", "new"],
        "cannot read ckpt.pt as a torch.save() file",
    ),
    (
        "checkpoint is a folder",
        {"ckpt/x": "x"},
        ["export", "--model", "dpm", "--checkpoint", "ckpt", "--out", "new"],
        "ckpt",
    ),
    ("--max-nodes 0", {}, ["export", "--max-nodes", "0"], "must be at least 1"),
    ("--pooling-ratio 2", {}, ["export", "--pooling-ratio", "2"], "must be in (0, 1]"),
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
    (
        "a learning rate of 0",
        {},
        ["train", "--model", "sg2vec", "--data", "ds", "--learning-rate", "0", "--out", "r"],
        "must be in (0, 1], got 0",
    ),
    # The scene graphs' rules and view, the epoch's validation share, the weight decay
    ("an unknown view", {}, ["simulate", "--clips", "1", "--view", "up", "--out", "ds"], "invalid choice: 'up'"),
    ("a range of 0 m", {}, ["simulate", "--clips", "1", "--range", "0", "--out", "ds"], "must be more than 0"),
    ("yards", {}, ["simulate", "--clips", "1", "--distance-unit", "yd", "--out", "ds"], "invalid choice: 'yd'"),
    (
        "one fold",
        {},
        ["train", "--model", "sg2vec", "--data", "ds", "--folds", "1", "--out", "r"],
        "1 fold tests on nothing: give 2 or more, or 0 for no cross-validation",
    ),
    (
        "a validation share of the whole",
        {},
        ["train", "--model", "sg2vec", "--data", "ds", "--validation-share", "1", "--out", "r"],
        "must be in (0, 0.5], got 1",
    ),
    (
        "a negative weight decay",
        {},
        ["train", "--model", "dpm", "--data", "ds", "--weight-decay", "-0.1", "--out", "r"],
        "must be in [0, 1], got -0.1",
    ),
    # evaluate's intervals and the file it is compared against
    (
        "a negative bootstrap",
        {},
        ["evaluate", "export/sg2vec.onnx", "--data", "ds", "--bootstrap", "-5"],
        "must be at least 0, got -5",
    ),
    (
        "a missing file to compare against",
        {},
        ["evaluate", "export/sg2vec.onnx", "--data", "ds", "--against", "export/none.onnx"],
        "export/none.onnx does not exist: give an exported .onnx or .torchscript.pt file",
    ),
    # --workers and --cluster: a count within the CPUs, an address of a scheduler, not both
    ("no workers", {}, ["simulate", "--clips", "1", "--workers", "0", "--out", "ds"], "must be at least 1, got 0"),
    (
        "more workers than CPUs",
        {},
        ["simulate", "--clips", "1", "--workers", "4096", "--out", "ds"],
        "more worker processes than the CPUs this process may use only contend",
    ),
    (
        "a cluster address with a space",
        {},
        ["train", "--model", "dpm", "--data", "ds", "--cluster", "tcp://a b:8786", "--out", "r"],
        "is not a Dask scheduler address such as tcp://HOST:8786",
    ),
    (
        "workers and a cluster",
        {},
        ["evaluate", "x.onnx", "--data", "ds", "--workers", "1", "--cluster", "tcp://h:1"],
        "not allowed with argument --workers",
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
    # paths the OS refuses: one line at the option, for every command that takes a path
    *[
        (
            f"a name too long for {argv[0]} {option}",
            {},
            [*argv, option, LONG_NAME + "/x"],
            f"argument {option}: cannot use",
        )
        for argv, option in (
            (["export"], "--out"),
            (["simulate", "--clips", "1"], "--out"),
            (["train", "--model", "sg2vec", "--data", "ds"], "--out"),
            (["evaluate", "export/sg2vec.onnx"], "--data"),
            (["profile", "--target", "host", "--meter", "none"], "--clip"),
            (["profile", "--target", "host", "--meter", "none"], "--out"),
        )
    ],
    # files that are well-formed but hostile: nested past any parser, or a FIFO that would block a read
    ("a profile nested 100,000 deep", {"p.json": "[" * 100_000}, ["table", "p.json"], "nests 100000 levels deep"),
    ("a profile that is a FIFO", {"p.json": "FIFO"}, ["table", "p.json"], "p.json: it is not a regular file"),
    (
        "a target that is a FIFO",
        {"t.toml": "FIFO"},
        ["export", "--target", "t.toml", "--out", "new"],
        "t.toml: it is not",
    ),
    (
        "a checkpoint that is a FIFO",
        {"c.pt": "FIFO"},
        ["export", "--model", "dpm", "--checkpoint", "c.pt", "--out", "new"],
        "c.pt is not a file",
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
    # train and evaluate: clips the model cannot use, an --out that cannot be written,
    # each refused before any work
    (
        "train: a clip too short for a DPM window",
        frames_dataset("ds", [7] * 8 + [3]),
        ["train", "--model", "dpm", "--data", "ds", "--folds", "2", "--epochs", "1", "--out", "run"],
        "1 of its 9 clips cannot be used by DPM: 1 has fewer frames than the 5 of one DPM window (c8)",
    ),
    (
        "evaluate: --out into a missing folder",
        frames_dataset("ds", [7, 7]),
        ["evaluate", "export/dpm.onnx", "--data", "ds", "--out", "missing/e.json"],
        "no folder missing for missing/e.json",
    ),
    # table: what no format can escape (a line break splits any row) is refused
    (
        "table: a CPU name of two lines",
        {"p.json": json.dumps(measured_profile(host={"cpu": "CPU | X #1\n$5 {a} ~b ^c"}))},
        ["table", "p.json", "--format", "latex"],
        "host.cpu must be one line of text",
    ),
    # datasets: a clip array of another dtype, a relation past the vocabulary, a box above the
    # horizon, a video FFmpeg cannot read
    (
        "dataset node_counts of float64",
        dataset_files("ds", node_counts=np.array([6.0])),
        ["train", "--model", "sg2vec", "--data", "ds", "--out", "run"],
        "00000.npz (clip c0): node_counts must hold integers, not float64",
    ),
    (
        "convert a relation id past the vocabulary",
        {"sg.pkl": scene_graph_pickle([{"sequence": [{**good_frame(), "edge_attr": np.array([50, 0])}], "label": 1}])},
        ["convert", "--scene-graphs", "sg.pkl", "--out", "new"],
        "sg.pkl: clip 0 frame 0: relation id 50 is outside the sg-collision-prediction vocabulary's 0..11",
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
    # beyond the catalogue of the issue: what an independent hand-run of bad inputs found
    (
        "a target whose arrays nest 5000 deep",
        {"t.toml": host_target() + "deep = " + "[" * 5000 + "]" * 5000 + "\n"},
        ["export", "--target", "t.toml", "--out", "new"],
        "t.toml: its arrays or tables nest deeper than a TOML file can",
    ),
    (
        "a manifest.json that is a FIFO",
        {"export/manifest.json": "FIFO"},
        ["export", "--model", "dpm", "--out", "export"],
        "export/manifest.json is not a file (a folder, FIFO or device): remove it",
    ),
    (
        "check of a FIFO",
        {"m.onnx": "FIFO"},
        ["check", "--target", "host", "m.onnx"],
        "m.onnx: it is not a regular file",
    ),
    ("evaluate of a FIFO", {"m.onnx": "FIFO"}, ["evaluate", "m.onnx", "--data", "ds"], "m.onnx is not a file"),
    (
        "features that overflow float32 arithmetic",
        dataset_files("ds", node_features=np.full((6, 8), 3e38, np.float32)),
        ["evaluate", "export/sg2vec.onnx", "--data", "ds", "--no-reference"],
        "clip c0: the model's p(collision) for frame 0 is nan: its inputs are so large that float32 arithmetic overflows",
    ),
    (
        "an .npy header that claims 10^12 rows",
        forged_header_dataset("ds"),
        ["evaluate", "export/sg2vec.onnx", "--data", "ds"],
        "its node_features.npy claims a [1000000000000, 8] array",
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
        "a profile whose AIT was edited",
        {
            "p.json": json.dumps(
                measured_profile(
                    latencies_ns=[250_000] * 4,
                    ait_ms={"mean": 1e308, "p50": 0.25, "p90": 0.3, "p99": 0.4, "std": 0.01, "n": 4},
                )
            )
        },
        ["table", "p.json"],
        "ait_ms.mean is 1e+308 ms, but its latencies_ns give 0.25 ms: the file was altered",
    ),
    # table: profiles that are not ones this tool wrote
    ("table: not JSON", {"p.json": "{"}, ["table", "p.json"], "is not JSON"),
    ("table: binary", {"p.json": bytes(range(256))}, ["table", "p.json"], "is not JSON"),
    ("table: missing file", {}, ["table", "nothing.json"], "cannot read profile nothing.json"),
    ("table: a folder", {"p.json/x": "x"}, ["table", "p.json"], "cannot read profile p.json"),
    (
        "table: no ait_ms",
        {"p.json": json.dumps({**measured_profile(), "ait_ms": None})},
        ["table", "p.json"],
        "ait_ms.mean",
    ),
    (
        "table: string for a number",
        {"p.json": json.dumps(measured_profile(size_kb="big"))},
        ["table", "p.json"],
        "size_kb must be a positive number",
    ),
    (
        "table: NaN literal",
        {"p.json": json.dumps(measured_profile()).replace("0.25", "NaN", 1)},
        ["table", "p.json"],
        "NaN is not a number JSON allows",
    ),
    (
        "table: negative idle watts",
        {
            "p.json": json.dumps(
                measured_profile(
                    power_w={"idle": -1.0, "run": 2.0, "net": 3.0}, energy_per_frame_mj={"gross": 1.0, "net": 1.0}
                )
            )
        },
        ["table", "p.json"],
        "power_w.idle must be watts, 0 or more",
    ),
    (
        "table: unknown model",
        {"p.json": json.dumps(measured_profile(model="yolo"))},
        ["table", "p.json"],
        "model must be one of sg2vec, dpm",
    ),
    # plot: files that are not profiles, figures a profile cannot give, damaged samples, bad folders
    ("plot: not a profile", {"p.json": '{"schema": "x"}'}, ["plot", "p.json"], "p.json is not a sg2vec-edge.profile/2"),
    ("plot: a model file", {}, ["plot", "export/sg2vec.onnx"], "sg2vec.onnx is not JSON"),
    (
        "plot: a power trace of a profile without a meter",
        {},
        ["plot", "good.json", "--figure", "power"],
        "no power figure of good: it has no meter samples: profile with a meter (--meter)",
    ),
    (
        "plot: a latency figure of the paper's figures",
        {"p.json": json.dumps(measured_profile(reference={"label": "paper"}, latencies_ns=None))},
        ["plot", "p.json", "--figure", "latency"],
        "no latency figure of p: it is the paper's figures, which give no per-query latency",
    ),
    (
        "plot: meter samples of two lengths",
        {"p.json": json.dumps(metered_profile(channels={"VDD_IN": [2.0] * 5}))},
        ["plot", "p.json"],
        "meter_samples.channels must be a table of lists as long as times_s",
    ),
    (
        "plot: a negative watt among the meter samples",
        {"p.json": json.dumps(metered_profile(channels={"VDD_IN": [2.0] * 10 + [-2.0] + [2.0] * 29}))},
        ["plot", "p.json"],
        "meter_samples: the tegrastats samples of VDD_IN hold 1 values that are not a physical reading",
    ),
    (
        "plot: a counted rail the samples lack",
        {"p.json": json.dumps(metered_profile(meter={"kind": "tegrastats", "rails": ["VDD_GPU"]}))},
        ["plot", "p.json"],
        "meter.rails must be channels of meter_samples",
    ),
    (
        "plot: an unknown clock",
        {"p.json": json.dumps(metered_profile(clock="gps"))},
        ["plot", "p.json"],
        "meter_samples.clock must be monotonic or wall",
    ),
    (
        "plot: latencies that are not whole ns",
        {"p.json": json.dumps(measured_profile(latencies_ns=[250_000, "fast"]))},
        ["plot", "p.json"],
        "latencies_ns must be a list of whole numbers of ns",
    ),
    (
        "plot: a warm-up that is not a table",
        {"p.json": json.dumps(measured_profile(warmup="cold"))},
        ["plot", "p.json"],
        "warmup must be a table",
    ),
    (
        "plot: samples whose meter has no kind",
        {"p.json": json.dumps(metered_profile(meter={"rails": ["VDD_IN"]}))},
        ["plot", "p.json"],
        "no meter.kind",
    ),
    (
        "plot: samples without windows",
        {"p.json": json.dumps(metered_profile(windows=None))},
        ["plot", "p.json"],
        "no windows.idle.start",
    ),
    (
        "plot: samples without power figures",
        {"p.json": json.dumps(metered_profile(power_w=None))},
        ["plot", "p.json"],
        "power_w must be a table, not null",
    ),
    (
        "plot: an edited run power",
        {
            "p.json": json.dumps(
                metered_profile(  # net and energy per frame follow the edit: only the samples tell
                    power_w={"idle": 2.0, "run": 50.0, "net": 48.0}, energy_per_frame_mj={"gross": 12.5, "net": 12.0}
                )
            )
        },
        ["plot", "p.json"],
        "meter_samples: they give the run window 2 W, the profile states 50 W: the file is damaged or was altered",
    ),
    (
        "plot: monotonic samples said to be on the wall clock",
        {"p.json": json.dumps(metered_profile(clock="wall"))},
        ["plot", "p.json"],
        "do not cover the idle window",
    ),
    (
        "plot: a rail counted twice",
        {"p.json": json.dumps(metered_profile(meter={"kind": "tegrastats", "rails": ["VDD_IN", "VDD_IN"]}))},
        ["plot", "p.json"],
        "meter.rails must be channels of meter_samples, each once",
    ),
    (
        "plot: a counter whose scale gives no physical power",
        {
            "p.json": json.dumps(
                metered_profile(
                    samples_changes={
                        "kind": "counter",
                        "counter_scale_j": 1e308,
                        "channels": {"VDD_IN": list(range(40))},
                    }
                )
            )
        },
        ["plot", "p.json"],
        "they give a power outside 0 to 100000 W",
    ),  # fmt: skip
    (
        "plot: a percentile that is text",
        {"p.json": json.dumps(measured_profile(ait_ms={"mean": 0.25, "p50": "fast", "n": 4}))},
        ["plot", "p.json"],
        "ait_ms.p50 must be a number of ms, 0 or more",
    ),
    (
        "plot: an edited p90",
        {
            "p.json": json.dumps(
                measured_profile(
                    latencies_ns=[250_000] * 4, ait_ms={"mean": 0.25, "p50": 0.25, "p90": 0.1, "p99": 0.25, "n": 4}
                )
            )
        },
        ["plot", "p.json"],
        "ait_ms.p90 is 0.1 ms, but its latencies_ns give 0.25 ms: the file was altered",
    ),  # fmt: skip
    (
        "plot: a latency past any float",
        {"p.json": json.dumps(measured_profile(latencies_ns=[10**400]))},
        ["plot", "p.json"],
        "latencies_ns must be a list of whole numbers of ns",
    ),
    (
        "plot: two profiles of one name",
        {"a/x.json": json.dumps(measured_profile()), "b/x.json": json.dumps(measured_profile())},
        ["plot", "a/x.json", "b/x.json"],
        "a/x.json and b/x.json are both named x: their figures would have one name; rename one",
    ),
    (
        "plot: a power trace of the paper's figures",
        {"p.json": json.dumps(measured_profile(reference={"label": "paper"}))},
        ["plot", "p.json", "--figure", "power"],
        "no power figure of p: it is the paper's figures, which give no meter samples",
    ),
    (
        "table: a file name with a line break",
        {"a\nb.json": "{"},
        ["table", "a\nb.json"],
        "a\\nb.json is not JSON",
    ),
    (
        "plot: a profile named too long for its figures' names",
        {("p" * 245) + ".json": json.dumps(measured_profile())},
        ["plot", ("p" * 245) + ".json"],
        "longer than a file's name may be: rename the profile",
    ),
    (
        "table: an edited net power",
        {"p.json": json.dumps(metered_profile(power_w={"idle": 2.0, "run": 2.0, "net": 123.0}))},
        ["table", "p.json"],
        "power_w.net is 123.0, but the profile's other numbers give 0: the file was altered",
    ),
    (
        "table: an edited energy per frame",
        {"p.json": json.dumps(metered_profile(energy_per_frame_mj={"gross": 0.5, "net": 999.0}))},
        ["table", "p.json"],
        "energy_per_frame_mj.net is 999.0, but the profile's other numbers give 0: the file was altered",
    ),
    (
        "table: a size past any float",
        {"p.json": json.dumps(measured_profile(size_kb=10**400))},
        ["table", "p.json"],
        "size_kb must be a positive number",
    ),
    (
        "table: an edited size",
        {"p.json": json.dumps(measured_profile(size_kb=1.0, artifact={"bytes": 310_200}))},
        ["table", "p.json"],
        "size_kb is 1.0, but the profile's other numbers give 310.2: the file was altered",
    ),
    (
        "table: a run window that starts inside the idle window",
        {
            "p.json": json.dumps(
                measured_profile(
                    windows={
                        "idle": {"start": T0, "end": T0 + 5, "start_monotonic": 100.0, "end_monotonic": 105.0},
                        "run": {"start": T0 + 4, "end": T0 + 15, "start_monotonic": 104.0, "end_monotonic": 115.0},
                    }
                )
            )
        },
        ["table", "p.json"],
        "windows.run starts before windows.idle ends: the file is damaged",
    ),  # fmt: skip
    (
        "energy: --out onto another file",
        {"log.csv": generic_log(GOOD_POWER), "other.json": json.dumps(measured_profile(model="dpm"))},
        ["energy", "good.json", "--meter", "csv:log.csv", "--out", "other.json"],
        "other.json exists: --out writes a new file, never over one; choose another name",
    ),
    (
        "energy: --out onto a file is refused before the log is read",
        {"log.csv": "not a meter log\n", "other.json": "x"},
        ["energy", "good.json", "--meter", "csv:log.csv", "--out", "other.json"],
        "other.json exists: --out writes a new file, never over one; choose another name",
    ),
    (
        "energy: --out onto its own meter log",
        {"log.csv": generic_log(GOOD_POWER)},
        ["energy", "good.json", "--meter", "csv:log.csv", "--out", "log.csv"],
        "log.csv exists: --out writes a new file",
    ),
    ("plot: --out is a file", {"taken": "x"}, ["plot", "good.json", "--out", "taken"], "taken is not a folder"),
    (
        "plot: a folder where a figure goes",
        {"figures/good-comparison.png/x": "x"},
        ["plot", "good.json", "--out", "figures"],
        "figures/good-comparison.png is not a file: move it away",
    ),
    # energy: profiles without windows, bad destinations, damaged logs
    (
        "energy: no windows",
        {"p.json": json.dumps(measured_profile(windows=None)), "log.csv": generic_log(GOOD_POWER)},
        ["energy", "p.json", "--meter", "csv:log.csv"],
        "no windows.idle.start",
    ),
    (
        "energy: --out into a missing folder",
        {"log.csv": generic_log(GOOD_POWER)},
        ["energy", "good.json", "--meter", "csv:log.csv", "--out", "missing/p.json"],
        "no folder missing",
    ),
    ("energy: not a csv meter", {}, ["energy", "good.json", "--meter", "rapl"], "give --meter csv:PATH"),
    (
        "energy: binary log",
        {"log.csv": bytes(range(256)) * 4},
        ["energy", "good.json", "--meter", "csv:log.csv"],
        "is not a text CSV file",
    ),
    (
        "energy: NaN watts",
        {"log.csv": generic_log(GOOD_POWER[:10] + ["nan"] + GOOD_POWER[11:])},
        ["energy", "good.json", "--meter", "csv:log.csv"],
        "not a physical reading",
    ),
    (
        "energy: inf watts",
        {"log.csv": generic_log(GOOD_POWER[:10] + ["inf"] + GOOD_POWER[11:])},
        ["energy", "good.json", "--meter", "csv:log.csv"],
        "not a physical reading",
    ),
    (
        "energy: negative watts",
        {"log.csv": generic_log(GOOD_POWER[:10] + [-5.0] + GOOD_POWER[11:])},
        ["energy", "good.json", "--meter", "csv:log.csv"],
        "not a physical reading",
    ),
    (
        "energy: a megawatt",
        {"log.csv": generic_log(GOOD_POWER[:10] + [2e6] + GOOD_POWER[11:])},
        ["energy", "good.json", "--meter", "csv:log.csv"],
        "not a physical reading",
    ),
    (
        "energy: a cumulative energy column that falls",
        {
            "fmt.toml": 'time_column = "t"\nenergy_column = "j"\n',
            "log.csv": "t,j\n" + "".join(f"{T0 - 1 + 0.5 * i},{30 - i if i == 12 else i}\n" for i in range(36)),
        },
        ["energy", "good.json", "--meter", "csv:log.csv", "--csv-format", "fmt.toml"],
        "not a physical reading",
    ),
    (
        "energy: clock steps back",
        {"log.csv": generic_log(GOOD_POWER, [T0 - 1 + 0.5 * i - (3.0 if i > 20 else 0) for i in range(36)])},
        ["energy", "good.json", "--meter", "csv:log.csv"],
        "is not after the previous row's",
    ),
    (
        "energy: log ends early",
        {"log.csv": generic_log(GOOD_POWER[:12])},
        ["energy", "good.json", "--meter", "csv:log.csv"],
        "do not cover the idle window",
    ),
    (
        "energy: a reference profile",
        {"log.csv": generic_log(GOOD_POWER)},
        [
            "energy",
            str(REPO / "profiles" / "reference" / "paper-px2-dpm.json"),
            "--meter",
            "csv:log.csv",
            "--out",
            "x.json",
        ],
        "is a reference profile",
    ),
]


@pytest.fixture(scope="module")
def good_export(default_export) -> Path:
    return default_export[0]


def _with_facts(path: Path, change: str) -> None:
    """The ONNX file at ``path`` with one of its embedded facts changed: ``key=value``
    (a JSON value; None removes the key)."""
    import onnx

    from sg2vec_edge.runtimes.artifacts import METADATA_KEY

    key, _, value = change.partition("=")
    model = onnx.load(str(path))
    entry = next(p for p in model.metadata_props if p.key == METADATA_KEY)
    facts = json.loads(entry.value)
    if value == "None":
        facts.pop(key)
    else:
        facts[key] = json.loads(value)
    entry.value = json.dumps(facts)
    onnx.save(model, str(path))


def _materialize(scratch: Path, files: dict) -> None:
    for name, content in files.items():
        path = scratch / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if content == "FIFO":
            path.unlink(missing_ok=True)
            os.mkfifo(path)
        elif isinstance(content, str) and content.startswith("FACTS "):
            _with_facts(path, content[6:])
        elif content == "TRUNCATE":
            path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
        elif isinstance(content, str) and content.startswith("COPY "):
            shutil.copyfile(scratch / content[5:], path)
        elif isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)


def _scratch(good_export: Path, folder: Path, files: dict) -> dict[str, str]:
    """``folder`` holding a good export, a good profile and ``files``: its snapshot."""
    shutil.copytree(good_export, folder / "export")
    (folder / "good.json").write_text(json.dumps(measured_profile()))
    _materialize(folder, files)
    return snapshot(folder)


@pytest.mark.parametrize("files,argv,message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_each_bad_input_exits_2_with_one_line_and_leaves_everything_as_it_was(
    good_export, tmp_path, files, argv, message
):
    before = _scratch(good_export, tmp_path, files)
    result = run_cli(*argv, cwd=tmp_path)
    assert_user_error(result, message)
    assert "idle window" not in result.stdout  # refused before any measuring
    assert snapshot(tmp_path) == before  # nothing written, nothing left behind, nothing damaged


# One bad input per command through a new interpreter, as a user meets it: the cases
# above run in this one (``run_cli``), where a stray warning would not reach stderr.
CONTRACT = [
    ("export", {"mine.toml": 'name = "mine"\ndescription = "x"\narch = "any"\nonnx = 5\n'},
     ["export", "--target", "mine.toml", "--out", "new"], "onnx must be a table, not 5"),
    ("profile", {"export/sg2vec.onnx": "TRUNCATE"},
     ["profile", "--target", "host", "--model", "sg2vec", "--meter", "none", *QUICK], "the file is damaged"),
    ("table", {"p.json": "{"}, ["table", "p.json"], "is not JSON"),
    ("plot", {}, ["plot", "good.json", "--figure", "power"], "it has no meter samples"),
    ("energy", {"log.csv": generic_log(GOOD_POWER[:10] + ["nan"] + GOOD_POWER[11:])},
     ["energy", "good.json", "--meter", "csv:log.csv"], "not a physical reading"),
    ("check", {"bad.onnx": b"\x00garbage"}, ["check", "--target", "px2", "bad.onnx"], "is not an ONNX file"),
    ("simulate", {"taken/x": "x"}, ["simulate", "--clips", "1", "--out", "taken"], "taken already exists"),
    ("extract", {"d.json": "{"}, ["extract", "d.json", "--out", "new"], "d.json is not JSON"),
    ("convert", {"sg.pkl": b"garbage"}, ["convert", "--scene-graphs", "sg.pkl", "--out", "new"],
     "sg.pkl is not a readable dataset pickle"),
    ("train", {"ds/x": "x"}, ["train", "--model", "sg2vec", "--data", "ds", "--out", "run"], "ds is not a dataset"),
    ("evaluate", {}, ["evaluate", "nothing.onnx", "--data", "ds"], "nothing.onnx does not exist"),
]  # fmt: skip


@pytest.mark.parametrize("files,argv,message", [c[1:] for c in CONTRACT], ids=[c[0] for c in CONTRACT])
def test_each_command_keeps_the_contract_in_a_new_interpreter(good_export, tmp_path, files, argv, message):
    before = _scratch(good_export, tmp_path, files)
    result = run_in_new_interpreter(*argv, cwd=tmp_path)
    assert_user_error(result, message)
    assert result.stdout == ""
    assert snapshot(tmp_path) == before


def test_the_contract_covers_every_command():
    from sg2vec_edge.cli import build_parser

    commands = build_parser()._subparsers._group_actions[0].choices
    assert sorted(commands) == sorted(case[0] for case in CONTRACT)


# --- generated malformed inputs, in-process ---------------------------------------------------

_CELL = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10, 10**10).map(str),
    st.sampled_from(["", "nan", "inf", "-inf", "1e309", "abc", "2.0", "-5", " ", '"', "1,2"]),
    st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=6),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    rows=st.lists(st.tuples(_CELL, _CELL), min_size=0, max_size=40),
    good_rows=st.integers(0, 40),
)
def test_a_malformed_csv_log_gives_a_finite_physical_number_or_one_line(tmp_path, rows, good_rows):
    window = Window("run", T0, T0 + 5, 0.0, 5.0)
    path = tmp_path / "log.csv"
    path.write_text(generic_log(GOOD_POWER))  # the log unharmed: read, and exactly its 2 W
    assert window_energy(parse_log(path, PRESETS["generic"]), window, ["power"], "csv").power_w == pytest.approx(2.0)
    lines = [(repr(T0 - 1 + 0.5 * i), "2.0") for i in range(good_rows)] + list(rows)
    path.write_text("timestamp,power\n" + "".join(f"{t},{p}\n" for t, p in lines))
    try:
        energy = window_energy(parse_log(path, PRESETS["generic"]), window, ["power"], "csv")
    except UserError as exc:
        assert "\n" not in str(exc) and str(exc)
        return
    assert math.isfinite(energy.power_w) and energy.power_w >= 0
    assert math.isfinite(energy.energy_j) and energy.energy_j >= 0


_TOML_VALUE = st.one_of(
    st.integers(-5, 100),
    st.floats(allow_nan=False, allow_infinity=False, width=32),
    st.booleans(),
    st.text(alphabet="abcdefghijklmnopqrstuvwxyz-_ ", max_size=10),
    st.lists(st.integers(0, 30), max_size=3),
    st.lists(st.text(alphabet="abcdefgrapl", max_size=6), max_size=3),
)


def _toml_scalar(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_scalar(v) for v in value) + "]"
    return repr(value)


def _toml(table: dict) -> str:
    top = "".join(f"{k} = {_toml_scalar(v)}\n" for k, v in table.items() if not isinstance(v, dict))
    sections = "".join(
        f"\n[{k}]\n" + "".join(f"{kk} = {_toml_scalar(vv)}\n" for kk, vv in v.items())
        for k, v in table.items()
        if isinstance(v, dict)
    )
    return top + sections


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    target=st.sampled_from(["host", "px2", "nano", "agx-orin"]),
    key=st.sampled_from(
        [
            "name",
            "description",
            "arch",
            "tensorrt",
            "colour",
            "onnx",
            "power",
            "onnx.exporter",
            "onnx.opset",
            "onnx.export_opset",
            "onnx.ir_version",
            "onnx.allowed_ops",
            "onnx.extra",
            "power.meters",
            "power.total_rails",
            "power.note",
        ]
    ),
    value=st.one_of(st.none(), _TOML_VALUE),
)
def test_a_mutated_target_file_loads_or_gives_one_line(tmp_path, target, key, value):
    table = read_toml(REPO / "targets" / f"{target}.toml")
    table = {k: dict(v) if isinstance(v, dict) else v for k, v in table.items()}
    path = tmp_path / f"{target}.toml"
    path.write_text(_toml(table))  # the file unharmed, as this test writes it: loads as the shipped one
    assert load_target(str(path)).as_dict() == {
        **load_target(target).as_dict(),
        "sha256": load_target(str(path)).sha256,
    }
    head, _, tail = key.partition(".")
    holder, name = (table.setdefault(head, {}), tail) if tail else (table, head)
    assume(isinstance(holder, dict))  # a key inside a value that is no table: nothing to mutate
    if value is None:
        holder.pop(name, None)
    else:
        holder[name] = value
    path.write_text(_toml(table))
    try:
        loaded = load_target(str(path))
    except UserError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc)
        return
    assert isinstance(loaded.onnx.opset, int) and all(isinstance(m, str) for m in loaded.power.meters)


_JSON_SCALAR = st.one_of(st.none(), st.booleans(), st.integers(-3, 10**6), st.floats(-1e6, 1e6), st.text(max_size=5))
_JSON_VALUE = st.one_of(
    _JSON_SCALAR,
    st.lists(_JSON_SCALAR, max_size=3),
    st.dictionaries(st.sampled_from(["mean", "net", "idle", "run", "kind", "label", "cpu", "x"]), _JSON_SCALAR),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    key=st.sampled_from(
        [
            "schema",
            "model",
            "runtime",
            "target",
            "host",
            "host.cpu",
            "timing",
            "timing.intra_op_threads",
            "ait_ms",
            "ait_ms.mean",
            "size_kb",
            "power_w",
            "power_w.net",
            "power_w.idle",
            "energy_per_frame_mj",
            "energy_per_frame_mj.net",
            "meter",
            "meter.kind",
            "target_label",
            "reference",
            "reference.label",
        ]
    ),
    value=st.one_of(st.just("DELETE"), _JSON_VALUE),
)
def test_a_mutated_profile_renders_or_gives_one_line(tmp_path, key, value):
    profile = measured_profile(
        power_w={"idle": 1.0, "run": 3.0, "net": 2.0},
        energy_per_frame_mj={"gross": 0.75, "net": 0.5},
        meter={"kind": "rapl"},
    )
    path = tmp_path / "p.json"
    path.write_text(json.dumps(profile))  # the profile unharmed: its row shows its figures
    assert "| sg2vec | measured: CPU X, ONNX Runtime from Python, 1 thread(s) | 0.2500 | 310 | 2.00 | 0.50 |" in render(
        [load_profile(path)]
    )
    head, _, tail = key.partition(".")
    holder, name = (profile.get(head), tail) if tail else (profile, head)
    assume(isinstance(holder, dict))  # a key inside a value that is no table: nothing to mutate
    if value == "DELETE":
        holder.pop(name, None)
    else:
        holder[name] = value
    path.write_text(json.dumps(profile))
    try:
        text = render([load_profile(path), load_profile(path)], "csv")
    except UserError as exc:
        assert "\n" not in str(exc) and str(exc)
        return
    body = [row for row in csv.reader(io.StringIO(text)) if row and not row[0].startswith("#")][1:]
    for row in body:
        assert all(cell == "-" or math.isfinite(float(cell)) for cell in row[2:]), row


# --- full and read-only filesystems ---------------------------------------------------------------


@pytest.mark.needs_root
@pytest.mark.parametrize("state", ["read-only", "full", "too small for the export"])
def test_export_onto_a_filesystem_that_cannot_take_it(tmp_path, state):
    size = "2m" if state == "too small for the export" else "1m"
    with tmpfs(size, readonly=state == "read-only") as mountpoint:
        if state == "full":
            fill(mountpoint)
        before = snapshot(mountpoint)
        result = run_cli("export", "--out", str(mountpoint / "export"), cwd=tmp_path)
        expected = {
            "read-only": "Read-only file system",
            "full": "No space left",
            "too small for the export": "No space left",
        }
        assert_user_error(result, str(mountpoint), expected[state])
        assert snapshot(mountpoint) == before


OLD_PROFILES = sorted((TESTS / "data" / "profiles").glob("*.json"))


@pytest.mark.needs_root
@pytest.mark.parametrize("state", ["read-only", "full", "too small for the figures"])
def test_plot_onto_a_filesystem_that_cannot_take_the_figures_writes_none(tmp_path, state):
    # Four figures of about 50 KB each; the probe of 64 KB fits in 150 KB, they do not.
    with tmpfs("150k" if state == "too small for the figures" else "1m", readonly=state == "read-only") as mountpoint:
        if state == "full":
            fill(mountpoint)
        before = snapshot(mountpoint)
        result = run_cli("plot", *map(str, OLD_PROFILES), "--out", str(mountpoint / "figures"), cwd=tmp_path)
        assert_user_error(result, str(mountpoint), "Read-only" if state == "read-only" else "No space left")
        assert snapshot(mountpoint) == before


@pytest.mark.needs_root
@pytest.mark.parametrize("state", ["read-only", "full"])
def test_profile_refuses_an_unwritable_out_before_measuring(good_export, tmp_path, state):
    with tmpfs("1m", readonly=state == "read-only") as mountpoint:
        if state == "full":
            fill(mountpoint)
        before = snapshot(mountpoint)
        result = run_cli(
            "profile",
            "--target",
            "host",
            "--meter",
            "none",
            "--artifacts",
            str(good_export),
            "--out",
            str(mountpoint / "profiles"),
            *QUICK,
            cwd=tmp_path,
        )
        assert_user_error(result, str(mountpoint), "Read-only" if state == "read-only" else "No space left")
        assert "idle window" not in result.stdout
        assert snapshot(mountpoint) == before


@pytest.mark.needs_root
def test_energy_into_a_read_only_folder_leaves_the_profile_as_it_was(tmp_path):
    (tmp_path / "log.csv").write_text(generic_log(GOOD_POWER))
    with tmpfs("1m") as mountpoint:
        (mountpoint / "p.json").write_text(json.dumps(measured_profile()))
        subprocess.run(["mount", "-o", "remount,ro", str(mountpoint)], check=True)
        before = snapshot(mountpoint)
        result = run_cli("energy", str(mountpoint / "p.json"), "--meter", f"csv:{tmp_path / 'log.csv'}", cwd=tmp_path)
        assert_user_error(result, str(mountpoint), "Read-only file system")
        assert snapshot(mountpoint) == before


# --- found by reading the code ------------------------------------------------------------------------


def test_a_new_file_gets_the_umask_without_the_process_umask_being_swapped(tmp_path, monkeypatch):
    """os.umask can only swap the mask: between the two calls, a thread creating a
    file would get mode 0o666."""
    from sg2vec_edge.util.files import staged

    mask = int(next(line for line in open("/proc/self/status") if line.startswith("Umask:")).split()[1], 8)
    monkeypatch.setattr(os, "umask", lambda value: pytest.fail("the process umask was swapped"))
    path = Path(staged(tmp_path, "x", ".t-"))
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask


def test_a_file_is_hashed_in_chunks_not_read_whole(tmp_path, monkeypatch):
    from sg2vec_edge.util.files import HASH_CHUNK, file_sha256

    data = os.urandom(3 * HASH_CHUNK + 17)
    (tmp_path / "big.pkl").write_bytes(data)
    monkeypatch.setattr(Path, "read_bytes", lambda self: pytest.fail("read whole into memory"))
    assert file_sha256(tmp_path / "big.pkl") == hashlib.sha256(data).hexdigest()


def test_an_untrained_export_whose_seed_or_config_was_altered_is_refused(untrained_export, tmp_path):
    from sg2vec_edge.models import registry

    export = tmp_path / "export"
    shutil.copytree(untrained_export[0], export)
    _materialize(tmp_path, frames_dataset("ds", [7, 7]))
    import onnx

    from sg2vec_edge.runtimes.artifacts import METADATA_KEY

    model = onnx.load(str(export / "dpm.onnx"))
    entry = next(p for p in model.metadata_props if p.key == METADATA_KEY)
    facts = json.loads(entry.value)
    facts["weights"]["seed"] = "zero"
    entry.value = json.dumps(facts)
    onnx.save(model, str(export / "dpm.onnx"))
    result = run_cli("evaluate", "export/dpm.onnx", "--data", "ds", cwd=tmp_path)
    assert_user_error(result, 'gives the untrained weights\' seed as "zero", not a whole number')
    with pytest.raises(UserError, match=r"a configuration no sg2vec can have \(fc_dim must be a whole number"):
        registry.get("sg2vec").config({"fc_dim": 10**9})  # before a module of 10^9 units is allocated
    with pytest.raises(UserError, match="no sg2vec can have"):
        registry.get("sg2vec").config({"num_layers": -1, "colour": "red"})


def test_an_old_manifest_entry_that_is_a_link_out_of_the_folder_is_not_kept(tmp_path):
    from sg2vec_edge.exporters.pipeline import MANIFEST_SCHEMA, _previous_entries
    from sg2vec_edge.util.files import file_sha256

    (tmp_path / "outside.onnx").write_bytes(b"x")
    out = tmp_path / "export"
    out.mkdir()
    (out / "sg2vec.onnx").symlink_to(tmp_path / "outside.onnx")
    (out / "dpm.onnx").write_bytes(b"y")
    entries = [{"model": m, "file": f"{m}.onnx", "sha256": file_sha256(out / f"{m}.onnx")} for m in ("sg2vec", "dpm")]
    (out / "manifest.json").write_text(json.dumps({"schema": MANIFEST_SCHEMA, "artifacts": entries, "models": {}}))
    _, kept = _previous_entries(out, set())
    assert [a["file"] for a in kept] == ["dpm.onnx"]


def test_a_new_dataset_folder_has_the_permissions_of_a_new_folder(tmp_path):
    from sg2vec_edge.datasets.format import write_dataset
    from sg2vec_edge.scenegraph.vocabulary import SG_COLLISION

    mask = int(next(line for line in open("/proc/self/status") if line.startswith("Umask:")).split()[1], 8)
    write_dataset(tmp_path / "ds", [], SG_COLLISION, 15, {})
    assert (tmp_path / "ds").stat().st_mode & 0o777 == 0o777 & ~mask  # not mkdtemp's 0700


@pytest.mark.needs_root
def test_a_late_error_of_simulate_is_the_only_line_on_stderr(tmp_path):
    with tmpfs("68k") as mountpoint:  # room for the 64 KB probe, not for 20 clips of a 4 KB page or more each
        result = run_in_new_interpreter(
            "simulate", "--clips", "20", "--seed", "1", "--workers", "2", "--out", str(mountpoint / "ds")
        )
        assert_user_error(result, f"cannot write the dataset {mountpoint / 'ds'}: No space left on device")
        assert snapshot(mountpoint) == {}
