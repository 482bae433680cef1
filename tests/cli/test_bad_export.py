"""Bad inputs of ``export`` and ``check``: target files of the wrong types or impossible
opsets, checkpoints and exported files that are not what they claim: each exits 2 with
one line and leaves everything as it was (``bad_inputs.refused``)."""

from __future__ import annotations

import pytest
from bad_inputs import host_target, names_too_long, refused

# Each case: (id, files to create in the scratch folder: name -> text or bytes, argv, the line).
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
    *names_too_long("export", "check"),
]


@pytest.mark.parametrize("files,argv,message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_each_bad_input_of_export_exits_2_with_one_line_and_leaves_everything_as_it_was(
    default_export, tmp_path, files, argv, message
):
    refused(default_export[0], tmp_path, files, argv, message)
