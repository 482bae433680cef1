"""Training by the paper's protocol: it learns a separable set, its folds are over clips,
and what it writes exports and evaluates."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from conftest import assert_user_error, run_cli

from sg2vec_edge.datasets.format import Clip, Dataset, write_dataset
from sg2vec_edge.models import registry
from sg2vec_edge.models.sg2vec import Sg2vec
from sg2vec_edge.models.weights import load_checkpoint
from sg2vec_edge.scenegraph.extraction import CAR, RoadObject, frame_graph
from sg2vec_edge.scenegraph.vocabulary import SG_COLLISION
from sg2vec_edge.training.protocol import Settings, _batch, _clip_tensors, optimizer_for, sg2vec_log_probs, train


def approaching_clip(rng, collision: bool, frames: int = 12) -> list:
    """A car in the next lane; in a collision clip it closes in to touch the ego."""
    start = rng.uniform(18, 24)
    end = 0.5 if collision else start + rng.uniform(-3, 3)
    return [
        frame_graph([RoadObject(CAR, float(x), 11.0 if not collision else float(x) / 2, 1)])
        for x in np.linspace(start, end, frames)
    ]


def separable(count: int = 24, seed: int = 0) -> Dataset:
    rng = np.random.default_rng(seed)
    clips = []
    for number in range(count):
        collision = number % 3 == 0
        clips.append(
            Clip(f"c{number}", int(collision), 11 if collision else None, approaching_clip(rng, collision), None)
        )
    return Dataset(None, clips, SG_COLLISION.as_dict(), 15, {})


@pytest.mark.slow
def test_sg2vec_learns_a_separable_set_beyond_chance():
    _, metrics = train(
        separable(), Settings("sg2vec", folds=2, epochs=40, patience=40, batch=2, threads=1), progress=lambda _: None
    )
    pooled = metrics["pooled"]
    assert pooled["roc_auc"] > 0.65  # early frames of both kinds look alike
    assert pooled["clip_level"]["roc_auc_last_frame"] > 0.9
    for fold in metrics["folds"]:
        test = set(fold["test_clips"])
        assert len(test) == 12 and sum(int(i) % 3 == 0 for i in test) == 4  # stratified over clips


def test_five_frames_mode_restarts_the_lstm_over_each_frames_last_five():
    torch.manual_seed(0)
    model = Sg2vec().eval()
    clip = approaching_clip(np.random.default_rng(1), True)
    x, mask, adjacency, _ = _batch([_clip_tensors(Clip("x", 1, None, clip, None), 12)])
    with torch.no_grad():
        got = sg2vec_log_probs(model, x, mask, adjacency, "5-frames")[0]
        embedded = model.embed(x[0], mask[0], adjacency[0])
        for t in (0, 3, 7, 11):
            h = c = torch.zeros(1, 20)
            for k in range(max(0, t - 4), t + 1):
                want, h, c = model.step(embedded[k : k + 1], h, c)
            torch.testing.assert_close(got[t], want[0])


@pytest.mark.slow
def test_train_writes_a_checkpoint_that_exports_and_evaluates(tmp_path):
    dataset = separable(12)
    write_dataset(tmp_path / "ds", dataset.clips, SG_COLLISION, 15, {"source": "test"})
    result = run_cli(
        "train", "--model", "sg2vec", "--data", str(tmp_path / "ds"), "--folds", "2", "--epochs", "2",
        "--threads", "1", "--out", str(tmp_path / "run"),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "2-fold pooled: accuracy" in result.stdout
    metrics = json.loads((tmp_path / "run" / "sg2vec-metrics.json").read_text())
    # The record names folders, never the machine's paths.
    assert metrics["command"] == (
        "sg2vec-edge train --model sg2vec --data ds --mode full --folds 2 --seed 0 --epochs 2 --windows-per-clip 3 "
        "--threads 1 --out run"
    )
    assert metrics["dataset"]["folder"] == "ds" and str(tmp_path) not in json.dumps(metrics)
    assert metrics["dataset"]["clips"] == 12
    assert len(metrics["folds"]) == 2 and metrics["final"]["best_epoch"] in (1, 2)
    weights = load_checkpoint(tmp_path / "run" / "sg2vec.pt", "sg2vec")
    assert weights.source["layout"].startswith("sg2vec-edge")
    again = run_cli("train", "--model", "sg2vec", "--data", str(tmp_path / "ds"), "--out", str(tmp_path / "run"))
    assert_user_error(again, "already exists")

    export = run_cli(
        "export", "--model", "sg2vec", "--checkpoint", str(tmp_path / "run" / "sg2vec.pt"), "--out", str(tmp_path / "x")
    )
    assert export.returncode == 0, export.stderr
    evaluate = ("evaluate", str(tmp_path / "x" / "sg2vec.onnx"), "--data", str(tmp_path / "ds"))
    # The manifest names the checkpoint by file name and sha256 only: not beside the
    # file nor in the current folder, it must be named.
    assert_user_error(run_cli(*evaluate), "from checkpoint sg2vec.pt", "pass that checkpoint with --checkpoint")
    checkpoint = ("--checkpoint", str(tmp_path / "run" / "sg2vec.pt"))
    evaluated = run_cli(*evaluate, *checkpoint, "--out", str(tmp_path / "e.json"))
    assert evaluated.returncode == 0, evaluated.stderr
    report = json.loads((tmp_path / "e.json").read_text())
    assert report["agreement"]["decisions_agree"] == 1.0 and report["agreement"]["frames"] == 12 * 12
    assert report["agreement"]["max_abs_diff_p_collision"] < 1e-5
    assert report["metrics"]["frames"] == 12 * 12


def test_dpm_training_runs_on_windows_and_tests_every_one(tmp_path):
    rng = np.random.default_rng(0)
    clips = [Clip(f"c{i}", i % 2, None, None, rng.integers(0, 256, (7, 64, 64), dtype=np.uint8)) for i in range(8)]
    _, metrics = train(
        Dataset(None, clips, SG_COLLISION.as_dict(), 15, {}),
        Settings("dpm", folds=2, epochs=1, windows_per_clip=2, batch=4, threads=1, validation_share=0.5),
        progress=lambda _: None,
    )
    assert metrics["pooled"]["frames"] == 8 * 3  # windows end on frames 4, 5, 6 of each clip


@pytest.mark.parametrize("model,paper", [("sg2vec", 5e-5), ("dpm", 1e-4)])
def test_training_steps_at_the_papers_learning_rate(model, paper):
    """Adam's first step moves every parameter by the learning rate itself, whatever
    its gradient (m / sqrt(v) is the gradient's sign): one step of the optimizer that
    training builds shows the rate it really uses, which must be the paper's."""
    entry = registry.get(model)
    module = entry.new(entry.config())
    before = [p.detach().clone() for p in module.parameters()]
    optimizer = optimizer_for(module, Settings(model))
    sum((p * torch.linspace(0.5, 5, p.numel()).reshape(p.shape)).sum() for p in module.parameters()).backward()
    optimizer.step()
    moved = torch.cat([(p.detach() - b).abs().flatten() for p, b in zip(module.parameters(), before)])
    assert moved.min().item() == pytest.approx(paper, rel=1e-3) and moved.max().item() == pytest.approx(paper, rel=1e-3)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--model", "sg2vec", "--data", "/nonexistent"], "has no dataset.json"),
        (["--model", "sg2vec", "--data", ".", "--folds", "1"], "must be at least 2"),
    ],
)
def test_train_refuses_bad_input_in_one_line(tmp_path, args, message):
    assert_user_error(run_cli("train", *args, "--out", str(tmp_path / "run")), message)
    assert not (tmp_path / "run").exists()


def test_evaluate_the_default_dpm_against_pytorch(default_export, tmp_path):
    rng = np.random.default_rng(5)
    clips = [Clip(f"c{i}", i % 2, None, None, rng.integers(0, 256, (7, 64, 64), dtype=np.uint8)) for i in range(2)]
    write_dataset(tmp_path / "ds", clips, SG_COLLISION, 15, {})
    result = run_cli("evaluate", str(default_export[0] / "dpm.onnx"), "--data", str(tmp_path / "ds"))
    assert result.returncode == 0, result.stderr
    assert "dpm (dpm.onnx" in result.stdout and "decisions agree with PyTorch on 100.00% of 6 frames" in result.stdout
    assert_user_error(
        run_cli("evaluate", str(default_export[0] / "dpm.onnx"), "--data", str(tmp_path / "ds"), "--mode", "5-frames"),
        "--mode 5-frames is an sg2vec mode",
    )
    assert_user_error(
        run_cli("evaluate", str(default_export[0] / "sg2vec.onnx"), "--data", str(tmp_path / "ds")),
        "has no scene graphs for sg2vec",
    )


def test_evaluate_finds_the_recorded_checkpoint_by_name_or_by_a_01_path(tmp_path, monkeypatch):
    """Manifests name a checkpoint by file name and sha256; those of 0.1 by its path."""
    import hashlib

    from sg2vec_edge.training.evaluation import _checkpoint_file

    artifact = tmp_path / "export" / "sg2vec.onnx"
    artifact.parent.mkdir()
    checkpoint = tmp_path / "runs" / "sg2vec.pt"
    checkpoint.parent.mkdir()
    checkpoint.write_bytes(b"weights")
    digest = hashlib.sha256(b"weights").hexdigest()
    monkeypatch.chdir(tmp_path)
    assert _checkpoint_file({"path": str(checkpoint), "sha256": digest}, artifact) == checkpoint  # 0.1
    assert _checkpoint_file({"file": "sg2vec.pt", "sha256": digest}, artifact) is None  # not beside, not here
    monkeypatch.chdir(checkpoint.parent)
    assert _checkpoint_file({"file": "sg2vec.pt", "sha256": digest}, artifact).resolve() == checkpoint
    assert _checkpoint_file({"file": "sg2vec.pt", "sha256": "0" * 64}, artifact) is None  # changed since
