"""Datasets that lack what a model needs, and what train and evaluate leave behind:
unusable clips are named before any work (and skipped only when asked), a run writes
its checkpoint and metrics together or neither, evaluate's --out is checked first,
and stderr holds no progress bar or library warning above the one-line error."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
import torch
from conftest import assert_user_error, run_cli, run_in_new_interpreter
from filesystems import fill, snapshot, tmpfs

from sg2vec_edge.datasets.format import Clip, write_dataset
from sg2vec_edge.models import registry
from sg2vec_edge.scenegraph.extraction import CAR, RoadObject, frame_graph
from sg2vec_edge.scenegraph.vocabulary import SG_COLLISION

QUICK = ("--folds", "2", "--epochs", "1", "--threads", "1")


def frames_clip(rng, name: str, label: int, frames: int = 7) -> Clip:
    return Clip(name, label, None, None, rng.integers(0, 256, (frames, 64, 64), dtype=np.uint8))


def graphs_clip(name: str, label: int, frames: int = 6) -> Clip:
    graphs = [frame_graph([RoadObject(CAR, float(x), 11.0, 1)]) for x in np.linspace(20, 5 if label else 20, frames)]
    return Clip(name, label, None, graphs, None)


def dpm_dataset(folder, extra=(), count: int = 8):
    """``count`` clips of seven frames, half of them collisions, then ``extra``."""
    rng = np.random.default_rng(0)
    clips = [frames_clip(rng, f"c{i}", i % 2) for i in range(count)] + [make(rng) for make in extra]
    write_dataset(folder, clips, SG_COLLISION, 15, {"source": "test"})
    return folder


def short(rng) -> Clip:
    return frames_clip(rng, "short", 1, frames=3)


def train(data, out, *args: str):
    return run_cli("train", "--model", "dpm", "--data", str(data), *QUICK, *args, "--out", str(out))


# --- clips a model cannot use ---------------------------------------------------------


def test_a_clip_too_short_for_a_dpm_window_is_named_before_any_work(tmp_path, default_export):
    data = dpm_dataset(tmp_path / "ds", [short])
    refused = train(data, tmp_path / "run")
    assert_user_error(
        refused,
        "1 of its 9 clips cannot be used by DPM: 1 has fewer frames than the 5 of one DPM window (short)",
        "give a dataset whose every clip has at least 5 frames, or pass --skip-unusable to train on the other 8",
    )
    assert refused.stdout == "" and not (tmp_path / "run").exists()
    evaluated = run_cli("evaluate", str(default_export[0] / "dpm.onnx"), "--data", str(data))
    assert_user_error(evaluated, "(short)", "pass --skip-unusable to evaluate on the other 8")
    assert evaluated.stdout == ""


@pytest.mark.parametrize("model", ["sg2vec", "dpm"])
def test_clips_without_the_models_inputs_are_named_before_any_work(tmp_path, default_export, model):
    rng = np.random.default_rng(1)
    frames = [frames_clip(rng, f"f{i}", i % 2) for i in range(5)]
    graphs = [graphs_clip(f"g{i}", i % 2) for i in range(2)]
    write_dataset(tmp_path / "ds", frames + graphs, SG_COLLISION, 15, {})
    lacking = {"sg2vec": "5 have no scene graphs (f0, f1, f2 and 2 more)", "dpm": "2 have no frames (g0, g1)"}[model]
    refused = run_cli("train", "--model", model, "--data", str(tmp_path / "ds"), *QUICK, "--out", str(tmp_path / "r"))
    assert_user_error(refused, f"of its 7 clips cannot be used by {registry.get(model).label}: {lacking}")
    evaluated = run_cli("evaluate", str(default_export[0] / f"{model}.onnx"), "--data", str(tmp_path / "ds"))
    assert_user_error(evaluated, lacking, "--skip-unusable")
    assert refused.stdout == evaluated.stdout == "" and not (tmp_path / "r").exists()


def test_skip_unusable_trains_and_evaluates_on_the_others_and_records_the_skip(tmp_path, default_export):
    data = dpm_dataset(tmp_path / "ds", [short])
    result = train(data, tmp_path / "run", "--skip-unusable")
    assert result.returncode == 0, result.stderr
    assert "skipped 1 clip the model cannot use (short): listed under skipped_clips in" in result.stdout
    metrics = json.loads((tmp_path / "run" / "dpm-metrics.json").read_text())
    skipped = [{"name": "short", "reason": "fewer frames than the 5 of one DPM window"}]
    assert metrics["skipped_clips"] == skipped
    assert metrics["settings"]["skip_unusable"] and metrics["command"].endswith("--out run --skip-unusable")
    assert metrics["dataset"]["clips"] == 9  # the folder's; the folds number clips as it does
    assert sorted(i for fold in metrics["folds"] for i in fold["test_clips"]) == list(range(8))
    assert metrics["pooled"]["frames"] == 8 * 3

    out = tmp_path / "e.json"
    evaluated = run_cli(
        "evaluate", str(default_export[0] / "dpm.onnx"), "--data", str(data), "--skip-unusable", "--out", str(out)
    )
    assert evaluated.returncode == 0, evaluated.stderr
    report = json.loads(out.read_text())
    assert report["clips"] == 8 and report["skipped_clips"] == skipped and report["metrics"]["frames"] == 8 * 3


def test_too_few_usable_clips_for_the_folds_are_refused_in_one_line(tmp_path):
    # Four collision clips, one of them too short: 2 folds need 2 x 2 of each class.
    data = dpm_dataset(tmp_path / "ds", [short], count=7)
    result = train(data, tmp_path / "run", "--skip-unusable")
    assert_user_error(
        result,
        "has 3 collision and 4 safe clips usable by DPM (1 skipped): 2-fold cross-validation needs 4 of each",
        "use more clips or fewer --folds",
    )
    assert result.stdout == "" and not (tmp_path / "run").exists()


# --- a checkpoint and its metrics, together or neither ----------------------------------


def checkpoint_pages() -> int:
    """4 KiB pages of DPM's checkpoint: a fresh one's, which a trained one's bytes equal."""
    buffer = io.BytesIO()
    torch.save(registry.get("dpm").new(None).state_dict(), buffer)
    return math.ceil(len(buffer.getvalue()) / 4096)


@pytest.mark.needs_root
def test_train_onto_a_filesystem_with_room_for_the_checkpoint_only_leaves_neither(tmp_path):
    data = dpm_dataset(tmp_path / "ds")
    with tmpfs(f"{4 * checkpoint_pages()}k") as mountpoint:
        before = snapshot(mountpoint)
        result = train(data, mountpoint / "run")
        assert snapshot(mountpoint) == before  # no dpm.pt without its metrics, no staged file, no run/
        assert_user_error(result, str(mountpoint), "No space left")


# --- evaluate's --out, checked before the evaluation ------------------------------------


def evaluate_dpm(default_export, data, out):
    return run_cli("evaluate", str(default_export[0] / "dpm.onnx"), "--data", str(data), "--out", str(out))


def test_evaluate_refuses_an_out_in_a_missing_folder_before_evaluating(tmp_path, default_export):
    result = evaluate_dpm(default_export, dpm_dataset(tmp_path / "ds"), tmp_path / "missing" / "e.json")
    assert_user_error(result, f"no folder {tmp_path / 'missing'}", "create it or choose another --out")
    assert result.stdout == "" and not (tmp_path / "missing").exists()  # evaluating prints its metrics


@pytest.mark.needs_root
@pytest.mark.parametrize("state", ["read-only", "full"])
def test_evaluate_refuses_an_unwritable_out_before_evaluating(tmp_path, default_export, state):
    data = dpm_dataset(tmp_path / "ds")
    with tmpfs("1m", readonly=state == "read-only") as mountpoint:
        if state == "full":
            fill(mountpoint)
        before = snapshot(mountpoint)
        result = evaluate_dpm(default_export, data, mountpoint / "e.json")
        assert_user_error(result, str(mountpoint), "Read-only" if state == "read-only" else "No space left")
        assert result.stdout == "" and snapshot(mountpoint) == before


# --- other programs' words on stderr ----------------------------------------------------


def test_train_in_a_new_interpreter_writes_nothing_on_stderr(tmp_path):
    result = run_in_new_interpreter(
        "train", "--model", "dpm", "--data", str(dpm_dataset(tmp_path / "ds")), *QUICK, "--out", "run", cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""  # no progress bar where stderr is not a terminal
    assert json.loads((tmp_path / "run" / "dpm-metrics.json").read_text())["warnings"] == []


@pytest.mark.needs_root
def test_a_late_error_is_the_only_line_on_stderr_in_a_new_interpreter(tmp_path):
    data = dpm_dataset(tmp_path / "ds")
    with tmpfs(f"{4 * checkpoint_pages()}k") as mountpoint:
        result = run_in_new_interpreter(
            "train", "--model", "dpm", "--data", str(data), *QUICK, "--out", str(mountpoint / "run"), cwd=tmp_path
        )
        assert_user_error(result, "No space left")
        assert "fold 1/2: accuracy" in result.stdout  # the error came after the training


def test_a_library_warning_becomes_the_runs_own(tmp_path, default_export):
    """Safe clips only, each predicted safe: scikit-learn warns of a single label while
    computing the MCC; that is one recorded line of the run, not the library's two."""
    # Dark uniform clips (two, not one clip twice): the bundled DPM gives p(collision) 0.49 on them.
    clips = [Clip(f"s{i}", 0, None, None, np.full((6, 64, 64), 30 + i, np.uint8)) for i in range(2)]
    write_dataset(tmp_path / "ds", clips, SG_COLLISION, 15, {})
    result = run_in_new_interpreter(
        "evaluate", str(default_export[0] / "dpm.onnx"), "--data", "ds", "--out", "e.json", cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr
    (line,) = result.stderr.splitlines()
    assert line.startswith("warning: scikit-learn: UserWarning: A single label was found in 'y_true' and 'y_pred'.")
    report = json.loads((tmp_path / "e.json").read_text())
    assert report["metrics"]["accuracy"] == 1.0  # every frame predicted safe, as the label is
    assert report["warnings"] == [line.removeprefix("warning: ")]
