"""Every bad input: exit status 2, one line on stderr that says what to do, no
traceback, and nothing written."""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import pytest
import torch
from conftest import assert_user_error, public_reference, run_cli

from sg2vec_edge.models.weights import default_weights


def export_into(out: Path, *args: str):
    result = run_cli("export", "--out", str(out), *args)
    return result


def assert_nothing_written(out: Path):
    assert not out.exists() or not any(out.iterdir()), list(out.iterdir())


@pytest.fixture
def out(tmp_path) -> Path:
    return tmp_path / "export"


def save(tmp_path: Path, name: str, state) -> Path:
    path = tmp_path / name
    torch.save(state, path)
    return path


def test_checkpoint_without_convs_explains_the_public_code_bug(tmp_path, out):
    state = {k: v for k, v in public_reference(8).state_dict().items() if not k.startswith("conv.")}
    assert len(state) == 17  # what AICPS/sg-collision-prediction checkpoints hold
    result = export_into(out, "--model", "sg2vec", "--checkpoint", str(save(tmp_path, "buggy.pt", state)))
    assert_user_error(result, "no conv.* weights", "plain Python list", "ModuleList")
    assert_nothing_written(out)


def test_wrong_shapes_are_all_listed(tmp_path, out):
    state = public_reference(8).state_dict()
    state["fc1.weight"] = torch.zeros(50, 100)
    state["fc2.bias"] = torch.zeros(3)
    del state["lstm.bias_hh_l0"]
    result = export_into(out, "--model", "sg2vec", "--checkpoint", str(save(tmp_path, "shapes.pt", state)))
    assert_user_error(
        result,
        "missing lstm.bias_hh_l0",
        "fc1.weight is [50, 100], expected [50, 128]",
        "fc2.bias is [3], expected [2]",
    )
    assert_nothing_written(out)


@pytest.mark.parametrize("model", ["sg2vec", "dpm"])
@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_non_finite_weights_are_refused_naming_the_tensor(tmp_path, out, model, value):
    if model == "sg2vec":
        state, key = public_reference(8).state_dict(), "conv.0.root"
    else:
        state, key = default_weights("dpm").state_dict, "convlstm2.conv.weight"
    state = {k: v.clone() for k, v in state.items()}
    state[key].view(-1)[3] = value
    result = export_into(out, "--model", model, "--checkpoint", str(save(tmp_path, "diverged.pt", state)))
    assert_user_error(result, "NaN or infinite values in " + key)
    assert_nothing_written(out)


@pytest.mark.parametrize(
    "change,message",
    [
        (lambda v: v * 1e30, "holds values past 1e+10 in conv.0.root, conv.0.weight"),
        (lambda v: v.to(torch.complex64), "holds conv.0.bias (complex64), conv.0.root (complex64)"),
        (lambda v: v.to(torch.int64), "holds conv.0.bias (int64), conv.0.root (int64)"),
    ],
    ids=["scaled by 1e30", "complex64", "int64"],
)
def test_weights_of_another_type_or_scale_are_refused_naming_the_tensors(tmp_path, out, change, message):
    """Cast on loading, int64 weights were truncated and complex ones halved in silence,
    and a scale of 1e30 was blamed on the inputs."""
    state = {k: change(v) if v.is_floating_point() else v for k, v in default_weights("sg2vec").state_dict.items()}
    result = export_into(out, "--model", "sg2vec", "--checkpoint", str(save(tmp_path, "odd.pt", state)))
    assert_user_error(result, message)
    assert_nothing_written(out)


class _RunsCode:
    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_a_pickle_that_runs_code_is_refused_and_does_not_run(tmp_path, out):
    marker = tmp_path / "pwned"
    payload = _RunsCode()
    payload.marker = marker
    path = tmp_path / "evil.pt"
    with open(path, "wb") as handle:
        pickle.dump({"conv.0.weight": payload}, handle)
    result = export_into(out, "--model", "sg2vec", "--checkpoint", str(path))
    assert_user_error(result, "refused to load", "state_dict")
    assert not marker.exists()
    assert_nothing_written(out)


def test_a_torch_save_of_a_whole_module_is_refused(tmp_path, out):
    path = tmp_path / "module.pt"
    torch.save(torch.nn.Linear(2, 2), path)
    result = export_into(out, "--model", "sg2vec", "--checkpoint", str(path))
    assert_user_error(result, "refused to load")
    assert_nothing_written(out)


@pytest.mark.parametrize(
    "content,fragment",
    [(b"", "cannot read"), (b"not a checkpoint at all", "refused to load")],
)
def test_unreadable_checkpoints(tmp_path, out, content, fragment):
    path = tmp_path / "junk.pt"
    path.write_bytes(content)
    assert_user_error(export_into(out, "--model", "sg2vec", "--checkpoint", str(path)), fragment)
    assert_nothing_written(out)


def test_non_state_dicts(tmp_path, out):
    path = save(tmp_path, "list.pt", [torch.zeros(1)])
    assert_user_error(export_into(out, "--model", "dpm", "--checkpoint", str(path)), "not a state_dict")
    path = save(tmp_path, "ints.pt", {"a": 1})
    assert_user_error(export_into(out, "--model", "dpm", "--checkpoint", str(path)), "not a state_dict")
    assert_nothing_written(out)


def test_missing_checkpoint(tmp_path, out):
    assert_user_error(
        export_into(out, "--model", "sg2vec", "--checkpoint", str(tmp_path / "nope.pt")), "does not exist"
    )


def test_public_dpm_checkpoint_without_its_convlstm_stack(tmp_path, out):
    state = {
        "linear1.weight": torch.zeros(64, 10240),
        "linear1.bias": torch.zeros(64),
        "linear2.weight": torch.zeros(2, 64),
        "linear2.bias": torch.zeros(2),
    }
    result = export_into(out, "--model", "dpm", "--checkpoint", str(save(tmp_path, "dpm.pt", state)))
    assert_user_error(result, "no ConvLSTM weights", "plain Python list")


def test_an_sg2vec_checkpoint_given_as_dpm_and_back(tmp_path, pyg_checkpoints, out):
    # Not blamed on the public code's plain-list bug: it is simply another model's file.
    result = export_into(out, "--model", "dpm", "--checkpoint", str(pyg_checkpoints[8]))
    assert_user_error(result, "holds none of dpm's weights (bnorm3d_1.*", "or the --model it is for")
    dpm = save(tmp_path, "dpm.pt", default_weights("dpm").state_dict)
    result = export_into(out, "--model", "sg2vec", "--checkpoint", str(dpm))
    assert_user_error(result, "holds none of sg2vec's weights (conv.*, fc1.*")
    assert_nothing_written(out)


def test_checkpoint_needs_one_model(pyg_checkpoints, out):
    assert_user_error(export_into(out, "--checkpoint", str(pyg_checkpoints[8])), "--model sg2vec or --model dpm")
    assert_nothing_written(out)


@pytest.mark.parametrize(
    "args,fragment",
    [
        (
            ["--target", "tx9000"],
            "unknown target 'tx9000': choose one of agx-orin, agx-xavier, host, jetson-trt8, nano, orin-nano, orin-nx, px2, tx2, xavier-nx",
        ),
        (["--max-nodes", "0"], "must be at least 1"),
        (["--max-nodes", "many"], "not a whole number"),
        (["--max-nodes", "4096"], "4096 is more than 512"),
        (["--pooling-ratio", "1.5"], "must be in (0, 1]"),
        (["--model", "resnet"], "invalid choice: 'resnet'"),
    ],
)
def test_bad_arguments(out, args, fragment):
    assert_user_error(export_into(out, *args), fragment)
    assert_nothing_written(out)


def test_a_target_file_with_an_unknown_key_is_refused(tmp_path, out):
    target = tmp_path / "myboard.toml"
    target.write_text(
        'name = "myboard"\ndescription = "x"\narch = "aarch64"\nopset = 13\n[onnx]\nexporter = "legacy"\nopset = 13\n'
    )
    assert_user_error(export_into(out, "--target", str(target)), "unknown key(s) opset")


def test_an_export_that_fails_validation_writes_nothing_and_keeps_earlier_files(tmp_path):
    out = tmp_path / "export"
    out.mkdir()
    (out / "sg2vec.onnx").write_bytes(b"earlier artifact")
    target = tmp_path / "strict.toml"
    target.write_text(
        'name = "strict"\ndescription = "a board that imports Add only"\narch = "any"\n'
        '[onnx]\nexporter = "legacy"\nopset = 13\nallowed_ops = ["Add"]\n'
    )
    result = export_into(out, "--model", "sg2vec", "--target", str(target))
    assert_user_error(
        result, "sg2vec failed validation, nothing was written", "is not in the op list of strict's importer"
    )
    assert sorted(p.name for p in out.iterdir()) == ["sg2vec.onnx"]
    assert (out / "sg2vec.onnx").read_bytes() == b"earlier artifact"


def test_version_is_the_installed_package_s():
    from importlib import metadata

    result = run_cli("--version")
    assert result.returncode == 0 and result.stdout == f"sg2vec-edge {metadata.version('sg2vec-edge')}\n"
