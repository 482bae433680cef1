"""The paper's metrics against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sg2vec_edge.datasets.format import Clip
from sg2vec_edge.scenegraph.padding import scene_graph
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


def test_clips_told_apart_k_frames_before_their_end_by_hand():
    clips = [
        ClipPredictions(1, 4, np.array([0.1, 0.2, 0.9])),  # ends 2 frames before its impact
        ClipPredictions(1, None, np.array([0.6, 0.7, 0.8, 0.7])),
        ClipPredictions(0, None, np.array([0.5, 0.3, 0.2])),
    ]
    rows = clip_metrics(clips, fps=2.0)["by_horizon"]  # 0, 0.5, 1 and 1.5 s are 0, 1, 2 and 3 frames
    assert [r["frames_before_end"] for r in rows] == [0, 1, 2, 3]
    # k = 0: 0.9 and 0.7 against 0.2; k = 1: 0.2 and 0.8 against 0.3; k = 2: 0.1 and 0.7 against 0.5.
    assert [r["roc_auc"] for r in rows[:3]] == [pytest.approx(1.0), pytest.approx(0.5), pytest.approx(0.5)]
    assert (rows[3]["clips"], rows[3]["roc_auc"]) == (1, None)  # only the 4-frame clip reaches 3 frames back


def test_the_rise_towards_the_impact_averages_clips_by_frames_before_it():
    clips = [
        ClipPredictions(1, 4, np.array([0.1, 0.2, 0.9])),  # frames 2, 3, 4 before the impact
        ClipPredictions(1, 2, np.array([0.3, 0.5, 0.7])),  # frames 0, 1, 2 before it
        ClipPredictions(1, None, np.array([0.99])),  # no impact frame: not in the rise
        ClipPredictions(1, 0, np.array([0.7, 0.01, 0.01])),  # goes on past its impact: those frames are in none
        ClipPredictions(0, None, np.array([0.2, NAN, 0.4])),
    ]
    rise = clip_metrics(clips)["rise"]
    before = rise["collision_by_frames_before_impact"]
    assert before[:5] == [pytest.approx(0.7), pytest.approx(0.5), pytest.approx((0.9 + 0.3) / 2), 0.2, 0.1]
    assert len(before) == 60
    assert before[5] is None
    assert rise["safe_by_frames_before_end"][:3] == [0.4, None, 0.2]


def test_zero_parameter_rules_score_frames_by_the_closest_proximity_and_the_node_count():
    from sg2vec_edge.scenegraph.extraction import CAR, RoadObject, frame_graph
    from sg2vec_edge.scenegraph.vocabulary import ROADSCENE2VEC, SG_COLLISION
    from sg2vec_edge.training.baselines import baselines, rule_scores

    near_coll = frame_graph([RoadObject(CAR, 3.0, 0.0)])  # 3 ft ahead
    near = frame_graph([RoadObject(CAR, 12.0, 0.0), RoadObject(CAR, 200.0, 0.0)])  # 12 ft, and one far ahead
    empty = frame_graph([])
    clips = [
        Clip("a", 1, None, [empty, near, near_coll], None),
        Clip("b", 0, None, [near, near, near], None),
        Clip("c", 0, None, None, np.zeros((5, 64, 64), np.uint8)),  # frames only: no rule scores it
    ]
    vocabulary = SG_COLLISION.as_dict()
    proximity = rule_scores(clips, vocabulary, "closest_proximity")
    assert [p.p_collision.tolist() for p in proximity] == [[0.0, 2.0, 5.0], [2.0, 2.0, 2.0]]  # near is 2
    assert [p.p_collision.tolist() for p in rule_scores(clips, vocabulary, "node_count")] == [[5, 7, 6], [7, 7, 7]]
    scores = baselines(clips, vocabulary, 15.0)
    # Frames 0, 2, 5 against 2, 2, 2: of the 9 pairs, 3 lost, 3 tied (a half each), 3 won.
    assert scores["closest_proximity"]["frame_roc_auc"] == pytest.approx(4.5 / 9)
    assert scores["closest_proximity"]["clip_roc_auc_last_frame"] == pytest.approx(1.0)
    assert scores["node_count"]["clip_roc_auc_last_frame"] == pytest.approx(0.0)
    # The same relations under another vocabulary's ids score the same.
    renumbered = {**ROADSCENE2VEC.as_dict()}
    moved = [ROADSCENE2VEC.relations.index(SG_COLLISION.relations[r]) for r in range(12)]
    again = [
        Clip(
            c.name,
            c.label,
            None,
            [scene_graph(g.node_features, g.edge_index, np.array(moved)[g.edge_type]) for g in c.graphs],
            None,
        )
        for c in clips[:2]
    ]
    assert [p.p_collision.tolist() for p in rule_scores(again, renumbered, "closest_proximity")] == [
        [0.0, 2.0, 5.0],
        [2.0, 2.0, 2.0],
    ]
    assert baselines(clips[2:], vocabulary, 15.0) is None
