"""``sg2vec-edge export`` as a user runs it: files, manifest, parity with the public
PyG model through the ONNX and TorchScript files, target flavours, reproducibility."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from conftest import (
    FEATURES,
    SATURATED,
    assert_matches_pyg,
    export,
    public_reference,
    run_cli,
    run_in_new_interpreter,
)

import sg2vec_edge
from sg2vec_edge.runtimes.artifacts import read_facts
from sg2vec_edge.runtimes.clip_runner import ClipRunner
from sg2vec_edge.runtimes.onnx_runtime import OnnxRuntime
from sg2vec_edge.runtimes.torch_runtime import TorchModuleRuntime, load_torchscript
from sg2vec_edge.scenegraph.extraction import SKELETON
from sg2vec_edge.scenegraph.padding import DEFAULT_MAX_NODES, pad_graph
from sg2vec_edge.scenegraph.synthetic import random_clip
from sg2vec_edge.targets import load_target

FILES = ("sg2vec.onnx", "sg2vec.torchscript.pt", "dpm.onnx", "dpm.torchscript.pt")
SG2VEC_IO = (["node_features", "node_mask", "adjacency", "h0", "c0"], ["log_probs", "h1", "c1"])

# Road users beside the 5-node skeleton that fill a default export's N_max.
MAX_USERS = DEFAULT_MAX_NODES - len(SKELETON)


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_default_export_writes_every_artifact_of_the_bundled_weights(default_export):
    out, result = default_export
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES + ("manifest.json",))
    assert "UNTRAINED" not in result.stdout
    assert result.stderr == ""
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["schema"] == "sg2vec-edge.manifest/1"
    for name in ("sg2vec", "dpm"):
        weights = manifest["models"][name]["weights"]
        assert weights["kind"] == "bundled"
        assert weights["sha256"] == sha256(Path(sg2vec_edge.__file__).parent / "data" / "weights" / f"{name}.pt")
        training = weights["training"]
        assert training["data"]["simulator"]["highway-env"] and training["data"]["simulation_seed"] == 0
        assert training["sg2vec_edge"]["commit"]  # the code that trained them
        # Scored on held-out clips of other seeds rather than cross-validated (the study's --folds 0).
        assert training["cross_validation"]["folds"] == 0 and training["cross_validation"]["pooled"] is None
        held = training["held_out"]
        assert held["simulation_seed"] != training["data"]["simulation_seed"] and held["horizon_frames"] == 15
        assert training["held_out_horizon_0"]["horizon_frames"] == 0
        assert training["data"]["horizon_s"] == 1.0 and training["data"]["departures_from_public_code"]
        clips = training["data"]["clips"]
        assert f"{name}: bundled weights, trained on {clips} simulated highway-env clips, each collision" in result.stdout
        assert (
            f"on {held['clips']} held-out clips (horizon 1 s) ROC AUC {held['frame_roc_auc']:.3f} over frames"
            in result.stdout
        )
    assert manifest["models"]["sg2vec"]["params"] == 73_949
    assert manifest["models"]["dpm"]["params"] == 688_616
    sg2vec = manifest["models"]["sg2vec"]
    assert (sg2vec["n_max"], sg2vec["R"], sg2vec["F"], sg2vec["pooling_ratio"]) == (32, 12, 8, 0.25)
    assert sg2vec["vocabulary"]["relations"][1] == "near_coll"
    assert sg2vec["target"]["name"] == "host"
    for artifact in manifest["artifacts"]:
        path = out / artifact["file"]
        assert artifact["sha256"] == sha256(path)
        assert artifact["bytes"] == path.stat().st_size
    for model in manifest["models"].values():
        assert model["parity"]["failures"] == []
        assert set(model["parity"]["max_abs_diff"]) == {
            "pytorch float32",
            "torchscript",
            "onnxruntime (optimizations off)",
            "onnxruntime (all optimizations)",
        }


def test_artifact_sizes_are_near_the_papers_size_column(default_export):
    out, _ = default_export
    kb = {name: (out / name).stat().st_size / 1000 for name in FILES}
    # Paper: sg2vec 331 KB, DPM 2,764 KB (float32 weights 295.8 KB and 2,754 KB).
    assert 296 < kb["sg2vec.onnx"] < 331 * 1.1
    assert 296 < kb["sg2vec.torchscript.pt"] < 331 * 1.1
    assert 2_754 < kb["dpm.onnx"] < 2_764 * 1.05
    assert 2_754 < kb["dpm.torchscript.pt"] < 2_764 * 1.05


def test_onnx_files_pass_the_checker_and_load_in_onnx_runtime(default_export):
    out, _ = default_export
    for name in ("sg2vec.onnx", "dpm.onnx"):
        model = onnx.load(str(out / name))
        onnx.checker.check_model(model, full_check=True)
        assert model.opset_import[0].version == 18
        assert not any(i.data_location == onnx.TensorProto.EXTERNAL for i in model.graph.initializer)
        OnnxRuntime(out / name)
    inputs = [
        (i.name, [d.dim_value for d in i.type.tensor_type.shape.dim])
        for i in onnx.load(str(out / "sg2vec.onnx")).graph.input
    ]
    assert inputs == [
        ("node_features", [1, DEFAULT_MAX_NODES, 8]),
        ("node_mask", [1, DEFAULT_MAX_NODES]),
        ("adjacency", [1, 12, DEFAULT_MAX_NODES, DEFAULT_MAX_NODES]),
        ("h0", [1, 1, 20]),
        ("c0", [1, 1, 20]),
    ]


def test_every_artifact_carries_the_manifest_facts(default_export):
    out, _ = default_export
    manifest = json.loads((out / "manifest.json").read_text())
    for name in FILES:
        facts = read_facts(out / name)
        model = manifest["models"][facts["model"]]
        for key in ("params", "weights", "target", "versions", "parity"):
            assert facts[key] == model[key], key
        assert facts["artifact"]["file"] == name
    props = {p.key: p.value for p in onnx.load(str(out / "sg2vec.onnx")).metadata_props}
    assert (props["n_max"], props["num_relations"], props["num_features"]) == ("32", "12", "8")
    # As a C++ program reads them: torch::jit::load's extra files map, filled in by name.
    extra = {"manifest.json": "", "n_max": "", "num_relations": "", "lstm_dim": ""}
    torch.jit.load(str(out / "sg2vec.torchscript.pt"), _extra_files=extra)
    assert json.loads(extra["manifest.json"])["n_max"] == 32
    assert (extra["n_max"], extra["num_relations"], extra["lstm_dim"]) == (b"32", b"12", b"20")


@pytest.mark.parametrize("num_features", FEATURES)
@pytest.mark.parametrize("artifact", ["sg2vec.onnx", "sg2vec.torchscript.pt"])
def test_exported_files_equal_the_public_pyg_model(pyg_exports, num_features, artifact):
    """Saturated checkpoints, clips the export never saw (not its parity inputs)."""
    reference = public_reference(num_features, **SATURATED)
    runner = ClipRunner(pyg_exports[num_features] / artifact)
    rng = np.random.default_rng(100 + num_features)
    for _ in range(3):
        clip = random_clip(rng, frames=10, max_users=MAX_USERS, extra_columns=num_features - 8)
        assert_matches_pyg(runner.run_clip(clip), reference, clip)


@pytest.mark.parametrize("artifact", ["sg2vec.onnx", "sg2vec.torchscript.pt"])
def test_garbage_in_padded_slots_of_the_files_changes_nothing(pyg_exports, artifact):
    path = pyg_exports[8] / artifact
    runtime = (
        OnnxRuntime(path) if artifact.endswith(".onnx") else TorchModuleRuntime(load_torchscript(path), *SG2VEC_IO)
    )
    rng = np.random.default_rng(9)
    clip = random_clip(rng, frames=8, max_users=MAX_USERS)
    h = c = np.zeros((1, 1, 20), np.float32)
    rows = []
    for graph in clip:
        inputs = pad_graph(graph, DEFAULT_MAX_NODES, 12).inputs()
        n = graph.num_nodes
        inputs["node_features"][0, n:] = rng.uniform(-1e3, 1e3, inputs["node_features"][0, n:].shape)
        pad = np.ones(inputs["adjacency"].shape, dtype=bool)
        pad[0, :, :n, :n] = False
        inputs["adjacency"][pad] = rng.integers(0, 5, int(pad.sum()))
        out = runtime.run({**inputs, "h0": h, "c0": c})
        h, c = out["h1"], out["c1"]
        rows.append(out["log_probs"][0])
    assert_matches_pyg(np.stack(rows), public_reference(8, **SATURATED), clip)


def test_checkpoint_export_records_its_source_and_ignores_unused_modules(pyg_checkpoints, pyg_exports):
    manifest = json.loads((pyg_exports[12] / "manifest.json").read_text())
    weights = manifest["models"]["sg2vec"]["weights"]
    assert weights["kind"] == "checkpoint"
    assert weights["sha256"] == sha256(pyg_checkpoints[12])
    assert manifest["models"]["sg2vec"]["F"] == 12
    assert manifest["models"]["sg2vec"]["params"] == 77_277
    assert manifest["models"]["sg2vec"]["vocabulary"]["extra_features"] == [
        "relative_x",
        "relative_y",
        "relative_z",
        "distance",
    ]


def test_unused_module_notice_is_one_line(pyg_checkpoints, tmp_path):
    result = run_cli("export", "--model", "sg2vec", "--checkpoint", str(pyg_checkpoints[8]), "--out", str(tmp_path))
    notices = [line for line in result.stdout.splitlines() if "never uses" in line]
    assert result.returncode == 0 and len(notices) == 1


@pytest.mark.slow
def test_export_is_the_same_bytes_from_another_install_location(default_export, tmp_path):
    """The same weights, target and versions give the same files wherever sg2vec-edge is
    installed: the package copied into a deeper folder exports from there (its
    TorchScript child too) in a new interpreter, and every file equals the default
    export's, the manifest included, which names no path of either."""
    elsewhere = tmp_path / "another" / "install" / "location"
    package = Path(sg2vec_edge.__file__).parent
    shutil.copytree(package, elsewhere / "sg2vec_edge", ignore=shutil.ignore_patterns("__pycache__"))
    env = {"PYTHONPATH": str(elsewhere)}
    where = subprocess.run(
        [sys.executable, "-c", "import sg2vec_edge; print(sg2vec_edge.__file__)"],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        cwd=tmp_path,  # not the checkout, which Python would find first
    )
    assert where.stdout.startswith(str(elsewhere)), where.stdout + where.stderr
    result = run_in_new_interpreter("export", "--out", str(tmp_path / "again"), env=env, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    first = default_export[0]
    for name in FILES + ("manifest.json",):
        assert sha256(first / name) == sha256(tmp_path / "again" / name), name
    manifest = (first / "manifest.json").read_text()
    assert str(package.parent) not in manifest and str(elsewhere) not in manifest


def test_px2_flavour_is_opset_7_ir_3_with_only_tensorrt_4_ops(px2_export):
    allowed = set(load_target("px2").onnx.allowed_ops)
    for name in ("sg2vec.onnx", "dpm.onnx"):
        model = onnx.load(str(px2_export / name))
        onnx.checker.check_model(model, full_check=True)
        assert [(o.domain, o.version) for o in model.opset_import] == [("", 7)]
        assert model.ir_version == 3
        ops = {n.op_type for n in model.graph.node}
        assert ops <= allowed, ops - allowed
        assert not ops & {"LSTM", "Where", "Equal", "Less", "Greater", "TopK", "NonZero", "ConstantOfShape"}
        # IR 3: every initializer is also a graph input.
        assert {i.name for i in model.graph.initializer} <= {i.name for i in model.graph.input}


@pytest.mark.parametrize("num_features", FEATURES)
def test_px2_sg2vec_equals_the_public_pyg_model(px2_export, pyg_checkpoints, num_features, tmp_path):
    folder = px2_export
    if num_features != 8:
        folder = export(
            tmp_path, "--target", "px2", "--model", "sg2vec", "--checkpoint", str(pyg_checkpoints[num_features])
        )
    runner = ClipRunner(folder / "sg2vec.onnx")
    clip = random_clip(np.random.default_rng(77), frames=10, max_users=MAX_USERS, extra_columns=num_features - 8)
    assert_matches_pyg(runner.run_clip(clip), public_reference(num_features, **SATURATED), clip)


def test_px2_manifest_keeps_both_models(px2_export):
    manifest = json.loads((px2_export / "manifest.json").read_text())
    assert sorted(manifest["models"]) == ["dpm", "sg2vec"]
    assert sorted(a["file"] for a in manifest["artifacts"]) == sorted(FILES)


def test_jetson_trt8_flavour_is_opset_13(tmp_path):
    out = export(tmp_path, "--target", "jetson-trt8", "--model", "sg2vec", "--max-nodes", "20")
    model = onnx.load(str(out / "sg2vec.onnx"))
    onnx.checker.check_model(model, full_check=True)
    assert model.opset_import[0].version == 13
    assert "LSTM" not in {n.op_type for n in model.graph.node}
    assert model.graph.input[2].type.tensor_type.shape.dim[2].dim_value == 20


def test_five_frame_window_mode_restarts_the_state(pyg_exports):
    runner = ClipRunner(pyg_exports[8] / "sg2vec.onnx")
    clip = random_clip(np.random.default_rng(5), frames=8, max_users=10)
    windowed = runner.run_clip(clip, mode="5-frames")
    np.testing.assert_allclose(windowed[:5], runner.run_clip(clip[:5]), atol=1e-6)
    np.testing.assert_allclose(windowed[7], runner.run_clip(clip[3:8])[-1], atol=1e-6)


def test_torchscript_archive_is_a_valid_zip(default_export):
    out, _ = default_export
    with zipfile.ZipFile(out / "dpm.torchscript.pt") as archive:
        assert archive.testzip() is None


def test_dpm_files_equal_the_public_dpm_structure(tmp_path):
    from reference_dpm import PublicDPM

    torch.manual_seed(11)
    reference = PublicDPM()
    with torch.no_grad():  # weights large enough that the outputs move with the input
        for p in reference.parameters():
            p.mul_(2.0)
    reference.eval()
    checkpoint = tmp_path / "dpm.pt"
    torch.save(reference.state_dict(), checkpoint)
    out = export(tmp_path / "export", "--model", "dpm", "--checkpoint", str(checkpoint))
    frames = np.random.default_rng(3).integers(0, 256, (4, 1, 5, 1, 64, 64)).astype(np.float32)
    with torch.no_grad():
        expected = [reference(torch.from_numpy(f)).numpy() for f in frames]
    assert np.ptp([e[0, 1] for e in expected]) > 1e-3  # the check is not on a constant
    for runtime in (
        OnnxRuntime(out / "dpm.onnx"),
        TorchModuleRuntime(load_torchscript(out / "dpm.torchscript.pt"), ["frames"], ["probs"]),
    ):
        for f, want in zip(frames, expected):
            np.testing.assert_allclose(runtime.run({"frames": f})["probs"], want, atol=1e-5, rtol=0)


def test_the_runner_refuses_a_graph_larger_than_n_max(pyg_exports):
    from sg2vec_edge.errors import GraphError
    from sg2vec_edge.scenegraph.synthetic import random_frame

    runner = ClipRunner(pyg_exports[8] / "sg2vec.onnx")
    with pytest.raises(GraphError, match="N_max=32"):
        runner.step(random_frame(np.random.default_rng(0), 52))


def test_jetpack_5_flavour_is_legacy_opset_17_for_both_models(legacy_exports):
    out = legacy_exports[17]
    for name in ("sg2vec.onnx", "dpm.onnx"):
        model = onnx.load(str(out / name))
        onnx.checker.check_model(model, full_check=True)
        assert model.opset_import[0].version == 17
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["models"]["dpm"]["target"]["onnx"]["exporter"] == "legacy"
    assert manifest["models"]["dpm"]["parity"]["failures"] == []


def test_an_exporter_failure_is_one_line_naming_the_opset_and_leaves_nothing(tmp_path, monkeypatch):
    from sg2vec_edge.errors import ExportError
    from sg2vec_edge.exporters import pipeline
    from sg2vec_edge.models.weights import default_weights

    def broken(*args, **kwargs):  # as onnxscript fails on an opset it has no translation for
        raise RuntimeError("no translation of aten::lstm at this opset\nand 16 more lines")

    monkeypatch.setattr(pipeline, "export_onnx", broken)
    out = tmp_path / "new" / "export"
    request = pipeline.ExportRequest((default_weights("dpm"),), load_target("jetson-trt8"), out, 32)
    with pytest.raises(ExportError) as error:
        pipeline.run_export(request)
    assert str(error.value) == (
        "dpm: the legacy exporter failed at opset 13 (no translation of aten::lstm at this opset): "
        "nothing was written; choose another opset in the target file"
    )
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_the_bundled_dpm_responds_to_its_input(default_export):
    """Different windows give different probabilities (the untrained DPM's span 3e-5)."""
    from sg2vec_edge.scenegraph.synthetic import synthetic_frames

    runtime = OnnxRuntime(default_export[0] / "dpm.onnx")
    rng = np.random.default_rng(0)
    windows = [synthetic_frames(rng, 5, 64)[None, :, None] for _ in range(4)] + [
        np.full((1, 5, 1, 64, 64), 100.0, np.float32)
    ]
    p = [float(runtime.run({"frames": w.astype(np.float32)})["probs"][0, 1]) for w in windows]
    assert max(p) - min(p) > 1e-2, p
