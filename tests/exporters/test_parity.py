"""The export's parity check: exact artifacts pass at any weight scale, corrupted
files are refused, weak checks are reported, knife-edge inputs are drawn again."""

from __future__ import annotations

import json
import math

import mutations
import numpy as np
import onnx
import pytest
import torch
from conftest import FEATURES, assert_user_error, export, public_reference, run_cli
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from sg2vec_edge.exporters.onnx_export import export_onnx
from sg2vec_edge.exporters.parity import EPS32, PYTORCH32, ambiguous_top_k, check_parity, verify
from sg2vec_edge.exporters.pipeline import PARITY_SEED, spec_for
from sg2vec_edge.models import rgcn, sagpool
from sg2vec_edge.models import sg2vec as sg2vec_module
from sg2vec_edge.models.weights import bundled_weights, default_weights, load_checkpoint
from sg2vec_edge.scenegraph.padding import DEFAULT_MAX_NODES
from sg2vec_edge.targets import load_target

ARTIFACT_RUNTIMES = {"torchscript", "onnxruntime (optimizations off)", "onnxruntime (all optimizations)"}


def test_saturated_checkpoints_export_and_record_the_float64_comparison(pyg_exports):
    for num_features in FEATURES:
        parity = json.loads((pyg_exports[num_features] / "manifest.json").read_text())["models"]["sg2vec"]["parity"]
        assert parity["failures"] == [] and parity["weak"] == []
        assert parity["reference"].startswith("pytorch float64")
        assert set(parity["max_abs_diff"]) == ARTIFACT_RUNTIMES | {PYTORCH32}
        # Weights this large put float32 PyTorch itself about 1e-6 off float64.
        assert max(q["max_abs_diff"][PYTORCH32] for q in parity["quantities"].values()) > 5e-7


def test_a_dpm_whose_float32_rounding_exceeds_1e_5_exports(tmp_path):
    """Weights 4x the initialisation: float32 PyTorch itself is about 1e-5 off float64
    at raw 0-255 inputs, which a fixed 1e-5 gate refused."""
    state = {
        k: v * 4 if v.is_floating_point() and "running" not in k else v
        for k, v in default_weights("dpm").state_dict.items()
    }
    torch.save(state, tmp_path / "dpm4.pt")
    out = export(tmp_path / "export", "--model", "dpm", "--checkpoint", str(tmp_path / "dpm4.pt"))
    parity = json.loads((out / "manifest.json").read_text())["models"]["dpm"]["parity"]
    assert parity["failures"] == []
    assert max(q["max_abs_diff"][PYTORCH32] for q in parity["quantities"].values()) > 1e-6


def test_the_untrained_dpm_check_is_reported_weak_and_probed(untrained_export, default_export):
    out, result = untrained_export
    parity = json.loads((out / "manifest.json").read_text())["models"]
    dpm = parity["dpm"]["parity"]
    assert [q for q, v in dpm["quantities"].items() if v["weak"]] == ["probs"]
    assert {q: v["kind"] for q, v in dpm["quantities"].items()} == {
        "probs": "output",
        "first_layer": "probe",
        "second_layer": "probe",
        "features": "probe",
        "scores": "probe",
    }
    assert len(dpm["weak"]) == 1 and dpm["weak"][0].startswith("probs spans only")
    assert "dpm: weak check: probs spans only" in result.stdout
    sg2vec = json.loads((default_export[0] / "manifest.json").read_text())["models"]["sg2vec"]["parity"]
    assert sg2vec["weak"] == []
    assert set(sg2vec["quantities"]) == {"log_probs", "h1", "c1"}


class _Constant:
    """A stand-in runtime that answers every case with the same outputs."""

    def __init__(self, **outputs):
        self.outputs = {k: np.asarray(v, np.float64) for k, v in outputs.items()}

    def run(self, case):
        return self.outputs


@pytest.mark.parametrize(
    "oracle,fp32,artifact",
    [
        ([0.5, np.nan], [0.5, np.nan], [0.5, np.nan]),  # the model itself is NaN: all three agree
        ([0.5, 0.5], [0.5, np.inf], [0.5, np.inf]),  # float32 overflows where float64 does not
        ([0.5, 0.5], [0.5, 0.5], [0.5, np.nan]),
    ],
)
def test_a_non_finite_value_never_passes(oracle, fp32, artifact):
    report = check_parity(
        _Constant(out=oracle), {PYTORCH32: _Constant(out=fp32), "artifact": _Constant(out=artifact)}, [{}, {}]
    )
    assert report.failures


# --- Corrupted files must be refused -----------------------------------------------


def _refused(module, spec, model: onnx.ModelProto, path) -> list[str]:
    onnx.save(model, path)
    report, problems = verify(module, spec, onnx_path=path, seed=PARITY_SEED)
    assert problems == []
    return list(report.failures)


@pytest.fixture(scope="module")
def sg2vec_flavours(default_export, px2_export, pyg_checkpoints):
    """flavour -> (module, spec, exported ONNX): the bundled default for host, a
    saturated checkpoint for px2."""
    flavours = {}
    for name, weights, folder in (
        ("host", bundled_weights("sg2vec"), default_export[0]),
        ("px2", load_checkpoint(pyg_checkpoints[8], "sg2vec"), px2_export),
    ):
        flavours[name] = (weights.build(), spec_for(weights, DEFAULT_MAX_NODES), onnx.load(str(folder / "sg2vec.onnx")))
    return flavours


@pytest.mark.parametrize("flavour", ["host", "px2"])
def test_the_exported_sg2vec_passes_its_own_check(sg2vec_flavours, flavour, tmp_path):
    module, spec, model = sg2vec_flavours[flavour]
    assert _refused(module, spec, model, tmp_path / "same.onnx") == []


SG2VEC_MUTATIONS = {
    **{
        f"{name} x1.01": (lambda m, n=name: mutations.scaled_weight(m, n, 1.01))
        for name in ("fc1.weight", "fc2.weight")
    },
    # Each layer's relation and root transforms, stacked into one constant [(R + 1) * F_in, F_out].
    **{
        f"{name} x1.01": (lambda m, s=shape: mutations.scaled_shape(m, s, 1.01))
        for name, shape in (
            ("conv.0 stacked", (104, 64)),
            ("conv.1 stacked", (832, 64)),
            ("pool1.gnn stacked", (13, 128)),
        )
    },
    "src and dst swapped": mutations.swapped_src_dst,
    **{f"relation {r} dropped": (lambda m, r=r: mutations.dropped_relation(m, r, 12)) for r in (0, 4, 11)},
}


@pytest.mark.parametrize("flavour", ["host", "px2"])
@pytest.mark.parametrize("mutation", sorted(SG2VEC_MUTATIONS))
def test_a_corrupted_sg2vec_file_is_refused(sg2vec_flavours, flavour, mutation, tmp_path):
    module, spec, model = sg2vec_flavours[flavour]
    if flavour == "px2" and mutation.startswith("pool1."):
        pytest.skip("a saturated scorer's scale changes no output: tanh stays 1.0 and the ranks hold")
    failures = _refused(module, spec, SG2VEC_MUTATIONS[mutation](model), tmp_path / "mutant.onnx")
    assert failures, mutation
    assert all("differs from float64" in f for f in failures)


def _baked_k(score, mask, ratio):
    """The legacy exporter's classic bug: k as a Python number from the traced sample
    (a full graph: ceil(ratio * N_max)) instead of from the mask."""
    k = math.ceil(ratio * score.size(-1))
    return sagpool.positive(k - _rank(score, mask)) * mask


def _rank(score, mask):
    index = torch.arange(score.size(-1), dtype=score.dtype)
    earlier = sagpool.positive(index.unsqueeze(0) - index.unsqueeze(1))
    diff = score.unsqueeze(-1) - score.unsqueeze(-2)
    above = sagpool.positive(diff)
    return ((above + (1.0 - above - sagpool.positive(-diff)) * earlier) * mask.unsqueeze(-1)).sum(-2)


def _padded_sources_counted(adjacency, node_mask):
    """Degrees over every source slot, padded ones included (their columns still zeroed)."""
    return rgcn.relational_adjacency(adjacency, torch.ones_like(node_mask)) * node_mask.unsqueeze(1)


@pytest.mark.parametrize("flavour", ["host", "px2"])
@pytest.mark.parametrize("bug", ["k baked in for N_max nodes", "padded sources counted in the degree"])
def test_a_sg2vec_exported_with_a_graph_bug_is_refused(sg2vec_flavours, flavour, bug, monkeypatch, tmp_path):
    module, spec, _ = sg2vec_flavours[flavour]
    if bug.startswith("k baked"):
        monkeypatch.setattr(sagpool, "top_k_mask", _baked_k)
    else:
        monkeypatch.setattr(sg2vec_module, "relational_adjacency", _padded_sources_counted)
    sample = tuple(torch.ones(shape) for _, shape in spec.inputs)  # a full graph, n = N_max
    model = export_onnx(module, sample, spec, load_target(flavour).onnx)
    monkeypatch.undo()
    assert _refused(module, spec, model, tmp_path / "mutant.onnx"), bug


DPM_MUTATIONS = {
    **{
        f"{name} x1.01": (lambda m, n=name: mutations.scaled_weight(m, n, 1.01))
        for name in ("convlstm2.conv_stride.weight", "convlstm3.conv.bias", "linear1.weight")
    },
    # The first layer's 5x5 convolution over the frame: its input share, a constant of its own after export.
    "convlstm1 input convolution x1.01": lambda m: mutations.scaled_shape(m, (32, 1, 5, 5), 1.01),
    "frames newest first": mutations.reversed_frames,
}


@pytest.mark.parametrize("mutation", sorted(DPM_MUTATIONS))
def test_a_corrupted_dpm_file_is_refused(untrained_export, mutation, tmp_path):
    weights = default_weights("dpm")
    module, spec = weights.build(), spec_for(weights, 32)
    model = onnx.load(str(untrained_export[0] / "dpm.onnx"))
    assert _refused(module, spec, model, tmp_path / "same.onnx") == []
    failures = _refused(module, spec, DPM_MUTATIONS[mutation](model), tmp_path / "mutant.onnx")
    # The untrained DPM's probabilities hardly move: the probes (each ConvLSTM's
    # output, the pre-softmax scores) must.
    assert any(f" {probe} differs" in f for f in failures for probe in spec.probe_names), failures


def test_a_px2_dpm_with_a_perturbed_convolution_is_refused(px2_export, tmp_path):
    weights = bundled_weights("dpm")  # px2_export's DPM
    module, spec = weights.build(), spec_for(weights, 32)
    model = onnx.load(str(px2_export / "dpm.onnx"))
    assert _refused(module, spec, model, tmp_path / "same.onnx") == []
    assert _refused(module, spec, mutations.scaled_shape(model, (32, 1, 5, 5), 1.01), tmp_path / "mutant.onnx")


# --- Knife edges -------------------------------------------------------------------


def _pooled(rng, n):
    return rng.normal(size=(n, 4))


@settings(max_examples=200, deadline=None)
@given(st.integers(2, 40), st.sampled_from([0.25, 0.5, 0.75]), st.integers(0, 2**32 - 1))
def test_well_separated_scores_are_never_a_knife_edge(n, ratio, seed):
    rng = np.random.default_rng(seed)
    z64 = rng.permutation(n) * rng.uniform(0.1, 100) + rng.uniform(-50, 50)  # distinct, spaced
    z32 = z64.astype(np.float32)
    assert not ambiguous_top_k(z64, z32, _pooled(rng, n), ratio)


@settings(max_examples=200, deadline=None)
@given(st.integers(2, 40), st.sampled_from([0.25, 0.5]), st.integers(0, 2**32 - 1), st.floats(0, 4))
def test_a_tie_at_the_boundary_is_a_knife_edge_unless_the_tied_rows_are_equal(n, ratio, seed, ulps):
    rng = np.random.default_rng(seed)
    k = int(np.ceil(np.float32(ratio) * np.float32(n)))
    assume(k < n)  # with every node kept there is no boundary
    order = rng.permutation(n)
    z64 = np.empty(n)
    z64[order] = (n - np.arange(n)) * 10.0  # descending by rank: k-th at 10 (n - k + 1)
    z64[order[k]] = z64[order[k - 1]] * (1 - ulps * EPS32)  # the (k+1)-th within a few ulps
    z32 = z64.astype(np.float32)
    pooled = _pooled(rng, n)
    assert ambiguous_top_k(z64, z32, pooled, ratio)
    pooled[order[k]] = pooled[order[k - 1]]  # symmetric nodes: either choice sums the same
    assert not ambiguous_top_k(z64, z32, pooled, ratio)


def test_knife_edge_cases_are_drawn_again_and_counted():
    weights = default_weights("sg2vec")
    spec = spec_for(weights, 32)
    seen = set()

    def first_draw_of_each_size(case):  # a knife edge on the first draw of each n
        n = int(case["node_mask"].sum())
        fresh = n not in seen
        seen.add(n)
        return fresh

    cases, redrawn = spec.parity_inputs(np.random.default_rng(0), first_draw_of_each_size)
    assert redrawn == len(cases) == 8


@pytest.mark.parametrize("max_nodes", [1, 2, 4, 6])
def test_parity_inputs_fit_a_small_n_max(max_nodes):
    spec = spec_for(default_weights("sg2vec"), max_nodes)
    cases, _ = spec.parity_inputs(np.random.default_rng(0), lambda case: False)
    counts = [int(c["node_mask"].sum()) for c in cases]
    assert len(counts) == 8 and min(counts) == 1 and max(counts) == max_nodes


def test_a_scorer_that_ties_every_node_is_refused_with_the_reason(tmp_path):
    """A constant scorer: every node ties, so every top-k is decided by rounding alone."""
    reference = public_reference(8)
    state = reference.state_dict()
    state["pool1.gnn.weight"].zero_()
    state["pool1.gnn.root"].zero_()
    state["pool1.gnn.bias"].fill_(1.0)
    torch.save(state, tmp_path / "tied.pt")
    result = run_cli(
        "export", "--model", "sg2vec", "--checkpoint", str(tmp_path / "tied.pt"), "--out", str(tmp_path / "out")
    )
    assert_user_error(result, "within float32 noise of a tie", "pool1.gnn")
    assert not (tmp_path / "out").exists()
