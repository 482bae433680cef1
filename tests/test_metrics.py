"""The paper's metrics against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sg2vec_edge.training.metrics import ClipPredictions, clip_metrics

NAN = math.nan


def test_frame_metrics_and_time_of_prediction_by_hand():
    clips = [
        # A collision clip of 4 frames (impact at its last): first alarm at frame 2.
        ClipPredictions(1, 3, np.array([0.1, 0.4, 0.8, 0.9])),
        # A collision clip never predicted: its alarm is its length, 3.
        ClipPredictions(1, None, np.array([0.2, 0.3, 0.45])),
        # A safe clip with one false alarm.
        ClipPredictions(0, None, np.array([0.05, 0.6, 0.35])),
    ]
    m = clip_metrics(clips)
    # Frames: labels 1,1,1,1,1,1,1,0,0,0; decisions 0,0,1,1,0,0,0,0,1,0.
    tp, fn, fp, tn = 2, 5, 1, 2
    assert m["frames"] == 10
    assert m["accuracy"] == pytest.approx((tp + tn) / 10)
    mcc = (tp * tn - fp * fn) / math.sqrt((tp + fp) * (tp + fn) * (tn + fp) * (tn + fn))
    assert m["mcc"] == pytest.approx(mcc)
    # AUC: the share of (collision, safe) frame pairs ranked right, ties counting half.
    positives = [0.1, 0.4, 0.8, 0.9, 0.2, 0.3, 0.45]
    negatives = [0.05, 0.6, 0.35]
    pairs = [1.0 if p > n else 0.5 if p == n else 0.0 for p in positives for n in negatives]
    assert m["roc_auc"] == pytest.approx(sum(pairs) / len(pairs))
    atp = m["time_of_prediction"]
    assert atp["atp_frames"] == pytest.approx((2 + 3) / 2)
    assert atp["mean_clip_frames"] == pytest.approx(3.5)
    assert atp["atp_ratio"] == pytest.approx(2.5 / 3.5)
    assert atp["frames_before_impact"] == pytest.approx(1.0)  # only the first clip knows its impact: 3 - 2
    assert atp["detected_share"] == pytest.approx(0.5)
    # Clips by their last frame: 0.9, 0.45 (collision) against 0.35 (safe): both above.
    assert m["clip_level"]["roc_auc_last_frame"] == pytest.approx(1.0)
    # By their highest frame: 0.9 and 0.45 against 0.6: one of two pairs right.
    assert m["clip_level"]["roc_auc_max"] == pytest.approx(0.5)


def test_frames_without_a_prediction_are_left_out():
    clips = [
        ClipPredictions(1, 5, np.array([NAN, NAN, 0.7, 0.8, 0.9, 0.9])),
        ClipPredictions(0, None, np.array([NAN, 0.2])),
    ]
    m = clip_metrics(clips)
    assert m["frames"] == 5
    assert m["accuracy"] == 1.0 and m["roc_auc"] == 1.0 and m["mcc"] == pytest.approx(1.0)
    assert m["time_of_prediction"]["atp_frames"] == 2.0


def test_one_class_only_has_no_auc_and_no_time_of_prediction_without_collisions():
    m = clip_metrics([ClipPredictions(0, None, np.array([0.2, 0.7]))])
    assert m["roc_auc"] is None and m["time_of_prediction"] is None
    assert m["clip_level"]["roc_auc_last_frame"] is None
    assert m["accuracy"] == 0.5
