"""Training by the paper's protocol: it learns a separable set, its folds are over clips,
and what it writes exports and evaluates."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from conftest import assert_user_error, run_cli
from separable_clips import approaching_clip, separable

from sg2vec_edge.datasets.format import Clip, Dataset, write_dataset
from sg2vec_edge.models import registry
from sg2vec_edge.models.fitting import _batch, _clip_tensors, sg2vec_log_probs
from sg2vec_edge.models.sg2vec import Sg2vec
from sg2vec_edge.models.weights import load_checkpoint
from sg2vec_edge.scenegraph.vocabulary import SG_COLLISION
from sg2vec_edge.training.protocol import Settings, optimizer_for, train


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
        "--threads", "1", "--copies-meant", "--out", str(tmp_path / "run"),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "2-fold pooled: accuracy" in result.stdout
    metrics = json.loads((tmp_path / "run" / "sg2vec-metrics.json").read_text())
    # The record names folders, never the machine's paths.
    assert metrics["command"] == (
        "sg2vec-edge train --model sg2vec --data ds --mode full --folds 2 --seed 0 --epochs 2 --windows-per-clip 3 "
        "--threads 1 --out run --copies-meant"
    )
    assert metrics["dataset"]["folder"] == "ds" and str(tmp_path) not in json.dumps(metrics)
    assert metrics["dataset"]["clips"] == 12
    assert len(metrics["folds"]) == 2 and metrics["final"]["best_epoch"] in (1, 2)
    weights = load_checkpoint(tmp_path / "run" / "sg2vec.pt", "sg2vec")
    assert weights.source["layout"].startswith("sg2vec-edge")
    again = run_cli(
        "train", "--model", "sg2vec", "--data", str(tmp_path / "ds"), "--copies-meant", "--out", str(tmp_path / "run")
    )
    assert_user_error(again, "already exists")

    export = run_cli(
        "export", "--model", "sg2vec", "--checkpoint", str(tmp_path / "run" / "sg2vec.pt"), "--out", str(tmp_path / "x")
    )
    assert export.returncode == 0, export.stderr
    evaluate = ("evaluate", str(tmp_path / "x" / "sg2vec.onnx"), "--data", str(tmp_path / "ds"), "--copies-meant")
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


@pytest.mark.parametrize("model", ["sg2vec", "dpm"])
def test_training_decays_the_weights_as_the_public_trainer(model):
    """Adam's L2 penalty adds decay * p to each gradient: with a zero loss, one step
    moves every parameter against its own sign by the learning rate."""
    entry = registry.get(model)
    module = entry.new(entry.config())
    before = [p.detach().clone() for p in module.parameters()]
    optimizer = optimizer_for(module, Settings(model))
    assert optimizer.param_groups[0]["weight_decay"] == 5e-4
    sum((p * 0).sum() for p in module.parameters()).backward()
    optimizer.step()
    for p, b in zip(module.parameters(), before):
        moved = (p.detach() - b)[b != 0]
        assert (torch.sign(moved) == -torch.sign(b[b != 0])).all()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--model", "sg2vec", "--data", "/nonexistent"], "has no dataset.json"),
        (["--model", "sg2vec", "--data", ".", "--folds", "1"], "1 fold tests on nothing"),
        (["--model", "sg2vec", "--data", ".", "--validation-share", "0.6"], "--validation-share"),
        (["--model", "sg2vec", "--data", ".", "--weight-decay", "-1"], "--weight-decay"),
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


def graphs_and_frames(count: int = 12, seed: int = 0) -> list[Clip]:
    """Clips with both models' inputs: the separable graphs and noise frames."""
    rng = np.random.default_rng(seed)
    return [
        Clip(c.name, c.label, c.impact_frame, c.graphs, rng.integers(0, 256, (c.length, 64, 64), dtype=np.uint8))
        for c in separable(count, seed).clips
    ]


def test_train_without_folds_fits_once_on_a_validation_share_it_is_given(tmp_path):
    write_dataset(tmp_path / "ds", separable(12).clips, SG_COLLISION, 15, {"source": "test"})
    result = run_cli(
        "train", "--model", "sg2vec", "--data", str(tmp_path / "ds"), "--folds", "0", "--epochs", "2",
        "--validation-share", "0.4", "--weight-decay", "1e-3", "--threads", "1", "--copies-meant",
        "--out", str(tmp_path / "run"),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "fold pooled" not in result.stdout
    assert "final fit: validation frame AUC" in result.stdout
    assert "(5 validation clips, 2 of them collisions)" in result.stdout
    metrics = json.loads((tmp_path / "run" / "sg2vec-metrics.json").read_text())
    assert metrics["folds"] == [] and metrics["pooled"] is None and metrics["fold_mean"] is None
    assert metrics["settings"]["weight_decay"] == 1e-3 and metrics["final"]["validation_clips"] == 5
    assert "--folds 0" in metrics["command"] and "--weight-decay 0.001 --validation-share 0.4" in metrics["command"]


def test_evaluate_gives_intervals_and_the_paired_difference_against_another_file(default_export, tmp_path):
    clips = graphs_and_frames(12)
    write_dataset(tmp_path / "ds", clips, SG_COLLISION, 15, {"horizon_s": 1.0})
    export = default_export[0]
    result = run_cli(
        "evaluate", str(export / "sg2vec.onnx"), "--data", str(tmp_path / "ds"), "--against", str(export / "dpm.onnx"),
        "--bootstrap", "40", "--no-reference", "--out", str(tmp_path / "e.json"),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "collision clips ending 1 s before the impact; the model trained at horizon 1 s" in result.stdout
    assert "95% intervals over 40 draws of the clips, stratified by label:" in result.stdout
    assert "  sg2vec minus dpm, paired: frame AUC" in result.stdout
    report = json.loads((tmp_path / "e.json").read_text())
    assert report["against"]["model"] == "dpm" and report["horizon_s"] == 1.0
    assert set(report["bootstrap"]["intervals"]) == {"model", "against", "rule closest_proximity", "rule node_count"}
    difference = report["bootstrap"]["differences"]["model - against"]["frame_roc_auc"]
    want = report["metrics"]["roc_auc"] - report["against"]["metrics"]["roc_auc"]
    assert difference["value"] == pytest.approx(want) and difference["interval"][0] <= want <= difference["interval"][1]
    assert "NaN" not in (tmp_path / "e.json").read_text()


@pytest.mark.parametrize("seed", [0, 1000])
def test_evaluate_on_the_bundled_weights_own_episodes_says_so(default_export, tmp_path, seed):
    """The bundled weights record the simulation seed of their training clips (0): a
    dataset of that seed holds the same episodes, so its figures are not held out."""
    source = "highway-env lane-change episodes (sg2vec_edge.datasets.simulation)"
    write_dataset(tmp_path / "ds", graphs_and_frames(12), SG_COLLISION, 15, {"source": source, "seed": seed})
    result = run_cli("evaluate", str(default_export[0] / "sg2vec.onnx"), "--data", str(tmp_path / "ds"),
                     "--no-reference", "--copies-meant")  # fmt: skip
    assert result.returncode == 0, result.stderr
    warned = [line for line in result.stderr.splitlines() if "these figures are not held out" in line]
    if seed == 0:
        assert warned == [
            f"warning: {tmp_path / 'ds'} holds the simulated episodes of seed 0, whose first 1000 the weights were "
            "trained on: these figures are not held out; simulate held-out clips with another --seed"
        ]
    else:
        assert warned == []


def test_evaluate_refuses_a_bootstrap_of_one_label(default_export, tmp_path):
    clips = [c for c in graphs_and_frames(12) if c.label == 0]
    write_dataset(tmp_path / "ds", clips, SG_COLLISION, 15, {})
    evaluated = run_cli(
        "evaluate", str(default_export[0] / "sg2vec.onnx"), "--data", str(tmp_path / "ds"), "--bootstrap", "10"
    )
    assert_user_error(evaluated, "clips of one label only")


@pytest.mark.parametrize("model", ["sg2vec", "dpm"])
def test_the_bundled_training_record_says_the_rules_view_and_departures(model):
    from sg2vec_edge.models.weights import bundled_weights

    training = bundled_weights(model).source["training"]
    data = training["data"]
    assert data["scene_graph_rules"] == {"distance_unit": "m", "range_m": 100.0, "view": "cone"}
    assert data["view"] == "forward" and data["horizon_s"] == 1.0 and data["clips"] >= 1000
    assert any("metres" in d for d in data["departures_from_paper_text"])
    assert any("100 m" in d for d in data["departures_from_paper_text"])
    assert any("lanes' bounds" in d for d in data["departures_from_public_code"])
    assert training["held_out"]["horizon_s"] == 1.0 and training["held_out_horizon_0"]["horizon_s"] == 0.0
    figures = training["held_out"]["intervals"]["figures"]
    low, high = figures["frame_roc_auc"]["interval"]
    assert low <= training["held_out"]["frame_roc_auc"] <= high
