"""Bad inputs of ``train`` and ``evaluate``: datasets, settings and exported files: each
exits 2 with one line and leaves everything as it was (``bad_inputs.refused``)."""

from __future__ import annotations

import numpy as np
import pytest
from bad_inputs import (
    dataset_arrays,
    dataset_files,
    dataset_folder,
    edited_dataset,
    forged_header_dataset,
    frames_dataset,
    names_too_long,
    refused,
)

# Each case: (id, files to create in the scratch folder: name -> text or bytes, argv, the line).
# The scratch folder already holds export/ (a good export of both models) and good.json.
CASES = [
    (
        "a learning rate of 0",
        {},
        ["train", "--model", "sg2vec", "--data", "ds", "--learning-rate", "0", "--out", "r"],
        "must be in (0, 1], got 0",
    ),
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
    (
        "a cluster address with a space",
        {},
        ["train", "--model", "dpm", "--data", "ds", "--cluster", "tcp://a b:8786", "--out", "r"],
        "is not a Dask scheduler address such as tcp://HOST:8786",
    ),
    # train and evaluate: clips the model cannot use, an --out that cannot be written,
    # each refused before any work
    (
        "train: a clip too short for a DPM window",
        frames_dataset("ds", [7] * 8 + [3]),
        ["train", "--model", "dpm", "--data", "ds", "--folds", "2", "--epochs", "1", "--out", "run"],
        "1 of its 9 clips cannot be used by DPM: 1 has fewer frames than the 5 of one DPM window (c8)",
    ),
    # datasets: a clip array of another dtype, a relation past the vocabulary, a box above the
    # horizon, a video FFmpeg cannot read
    (
        "dataset node_counts of float64",
        dataset_files("ds", node_counts=np.array([6.0])),
        ["train", "--model", "sg2vec", "--data", "ds", "--out", "run"],
        "00000.npz (clip c0): node_counts must hold integers, not float64",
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
    (
        "workers and a cluster",
        {},
        ["evaluate", "x.onnx", "--data", "ds", "--workers", "1", "--cluster", "tcp://h:1"],
        "not allowed with argument --workers",
    ),
    (
        "evaluate: --out into a missing folder",
        frames_dataset("ds", [7, 7]),
        ["evaluate", "export/dpm.onnx", "--data", "ds", "--out", "missing/e.json"],
        "no folder missing for missing/e.json",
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
        "a seed past what the splits take",
        {},
        ["train", "--model", "sg2vec", "--data", "ds", "--seed", str(2**32), "--out", "run"],
        "argument --seed: 4294967296 is more than 2147483647: scikit-learn's splits take seeds below 2**32",
    ),
    (
        "a mode DPM does not have",
        {},
        ["train", "--model", "dpm", "--mode", "5-frames", "--data", "ds", "--out", "r"],
        "--mode 5-frames is an sg2vec mode: DPM always sees one 5-frame window",
    ),
    # datasets that pass the reader's types but lie
    (
        "an impact frame of 2**63",
        edited_dataset("ds", impact_frame=2**63),
        ["train", "--model", "dpm", "--data", "ds", "--out", "r"],
        f"clip 1: its impact_frame {2**63} lies past its 3 frames and the 0 frames of horizon the provenance records",
    ),
    (
        "an impact frame far past the recorded horizon",
        edited_dataset("ds", impact_frame=10**6, provenance={"horizon_frames": 15}),
        ["evaluate", "export/dpm.onnx", "--data", "ds"],
        "its impact_frame 1000000 lies past its 3 frames and the 15 frames of horizon the provenance records "
        "(at most frame 17)",
    ),
    (
        "a provenance that is a list",
        edited_dataset("ds", provenance=["simulate"]),
        ["train", "--model", "dpm", "--data", "ds", "--out", "r"],
        "'provenance' must be an object or null, not list",
    ),
    (
        "a provenance that is a string",
        edited_dataset("ds", provenance="simulate"),
        ["evaluate", "export/dpm.onnx", "--data", "ds"],
        "'provenance' must be an object or null, not str",
    ),
    (
        "NaN in the dataset index",
        edited_dataset("ds", fps=float("nan")),
        ["train", "--model", "dpm", "--data", "ds", "--out", "r"],
        "dataset.json is not JSON: NaN is not a number JSON allows",
    ),
    (
        "every clip twice under another name",
        dataset_folder("ds", [dataset_arrays(), dataset_arrays()]),
        ["train", "--model", "sg2vec", "--data", "ds", "--folds", "0", "--out", "r"],
        "clips 'c0' and 'c1' hold the same scene graphs and frames: remove the copy, or give --copies-meant",
    ),
    *names_too_long("train", "evaluate"),
]


@pytest.mark.parametrize("files,argv,message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_each_bad_input_of_training_exits_2_with_one_line_and_leaves_everything_as_it_was(
    default_export, tmp_path, files, argv, message
):
    refused(default_export[0], tmp_path, files, argv, message)
