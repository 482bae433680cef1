"""Bootstrap intervals (``sg2vec_edge.training.bootstrap``): its weighted AUC is
scikit-learn's on the clips repeated, its draws keep the labels' counts, a paired
difference of a model with itself is exactly zero, and an interval holds its figure."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.metrics import roc_auc_score

from sg2vec_edge.training.bootstrap import _draws, _Weighted, intervals
from sg2vec_edge.training.metrics import ClipPredictions, clip_metrics


def clips_of(rng, count: int = 40, signal: float = 0.3) -> list[ClipPredictions]:
    """Clips of 20 to 30 frames, every third a collision whose scores run ``signal`` higher,
    rounded to 0.05 so that ties occur."""
    out = []
    for i in range(count):
        label = int(i % 3 == 0)
        p = np.clip(rng.random(int(rng.integers(20, 31))) * 0.7 + signal * label, 0, 1)
        out.append(ClipPredictions(label, None, np.round(p * 20) / 20))
    return out


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), weights=st.lists(st.integers(0, 3), min_size=40, max_size=40))
def test_the_weighted_auc_is_scikit_learns_on_the_clips_repeated(seed, weights):
    clips = clips_of(np.random.default_rng(seed))
    w = np.array(weights, float)
    w[0] = w[1] = 1.0  # one collision clip and one safe clip at least
    labels = np.concatenate([np.full(len(c.p_collision), c.label) for c in clips])
    owners = np.concatenate([np.full(len(c.p_collision), i) for i, c in enumerate(clips)])
    scores = np.concatenate([c.p_collision for c in clips])
    scores[::7] = np.nan  # frames no query ends on are left out
    keep = ~np.isnan(scores)
    repeated = np.repeat(np.flatnonzero(keep), w[owners[keep]].astype(int))
    want = roc_auc_score(labels[repeated], scores[repeated])
    assert _Weighted(scores, labels, owners).auc(w) == pytest.approx(want, abs=1e-12)


def test_each_draw_keeps_the_number_of_collision_and_safe_clips():
    labels = np.array([1, 0, 0, 1, 0, 0, 0])
    for weights in _draws(labels, 50, seed=3):
        assert weights[labels == 1].sum() == 2 and weights[labels == 0].sum() == 5


def test_the_point_figures_are_clip_metrics_and_the_intervals_hold_them():
    clips = clips_of(np.random.default_rng(0), count=60, signal=0.1)
    result = intervals({"model": clips}, fps=15, draws=300)
    figures = result["intervals"]["model"]
    metrics = clip_metrics(clips, 15)
    assert figures["frame_roc_auc"]["value"] == pytest.approx(metrics["roc_auc"])
    assert figures["clip_roc_auc_last_frame"]["value"] == pytest.approx(metrics["clip_level"]["roc_auc_last_frame"])
    assert figures["clip_roc_auc_max"]["value"] == pytest.approx(metrics["clip_level"]["roc_auc_max"])
    assert figures["clip_roc_auc_1_s_before_end"]["value"] == pytest.approx(metrics["by_horizon"][2]["roc_auc"])
    assert figures["atp_ratio"]["value"] == pytest.approx(metrics["time_of_prediction"]["atp_ratio"])
    for figure in figures.values():
        low, high = figure["interval"]
        assert low <= figure["value"] <= high and high - low > 0


def test_a_paired_difference_cancels_what_the_clips_share():
    rng = np.random.default_rng(1)
    clips = clips_of(rng, count=60)
    # A second model: the first's scores, a little noise added; and the first against itself.
    noisy = [
        ClipPredictions(c.label, None, np.clip(c.p_collision + rng.normal(0, 0.02, len(c.p_collision)), 0, 1))
        for c in clips
    ]
    result = intervals({"a": clips, "b": noisy, "same": clips}, 15, 300, pairs=(("a", "b"), ("a", "same")))
    assert result["differences"]["a - same"]["frame_roc_auc"] == {"value": 0.0, "interval": [0.0, 0.0]}
    paired = result["differences"]["a - b"]["frame_roc_auc"]["interval"]
    alone = result["intervals"]["a"]["frame_roc_auc"]["interval"]
    assert paired[1] - paired[0] < (alone[1] - alone[0]) / 4  # far narrower than either model's own


def test_a_figure_the_clips_do_not_define_is_none_not_nan():
    clips = [ClipPredictions(i % 2, None, np.full(5, 0.1 + 0.5 * (i % 2))) for i in range(10)]
    figures = intervals({"model": clips}, 15, 20)["intervals"]["model"]
    assert figures["clip_roc_auc_1.5_s_before_end"] == {"value": None, "interval": None}  # 5 frames, not 23
    assert figures["frame_roc_auc"]["value"] == 1.0


def test_runs_on_other_clips_are_a_bug_not_a_figure():
    rng = np.random.default_rng(2)
    with pytest.raises(ValueError, match="different clips"):
        intervals({"a": clips_of(rng, 12), "b": clips_of(rng, 9)}, 15, 10)


def test_a_rules_scores_have_aucs_but_no_time_of_prediction():
    clips = clips_of(np.random.default_rng(3), count=30)
    ranks = [ClipPredictions(c.label, None, c.p_collision * 5) for c in clips]  # an order, not probabilities
    result = intervals({"model": clips, "rule": ranks}, 15, 20, pairs=(("model", "rule"),), scores=("rule",))
    assert "atp_ratio" not in result["intervals"]["rule"] and "atp_ratio" in result["intervals"]["model"]
    assert "atp_ratio" not in result["differences"]["model - rule"]
    assert result["differences"]["model - rule"]["frame_roc_auc"]["value"] == 0.0  # the same order
