"""The paper's metrics, from per-frame predictions of clips: pure functions.

Every frame of a clip carries the clip's label (the paper's protocol), so accuracy,
ROC AUC and the Matthews correlation coefficient are computed over frames: accuracy
and MCC on argmax decisions, AUC the usual binary one on p(collision) (not the public
code's micro-averaged two-column AUC). The average time of prediction (ATP) is, for
each collision clip, the index of its first frame predicted as collision (its length
if none), averaged over collision clips; also as a ratio of their mean length, and as
frames of warning before the frame of impact where that is known.

Beside them, what anticipation needs: the ROC AUC over clips of the score k frames
before each clip's end (``by_horizon``: a collision clip that ends S seconds before
its impact is then scored S + k seconds ahead), and p(collision) averaged over clips
by frames before the impact (``rise``). The same functions score the zero-parameter
rules of ``baselines``, whose scores are not probabilities: AUCs need only an order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ClipPredictions:
    """A clip's label, impact frame and p(collision) per frame (NaN for a frame with
    no prediction, as the first four frames of a DPM clip, which no window ends on),
    or a rule's score per frame."""

    label: int
    impact_frame: int | None
    p_collision: np.ndarray


def frame_metrics(clips: list[ClipPredictions]) -> dict:
    from sklearn.metrics import accuracy_score, matthews_corrcoef, roc_auc_score

    labels = np.concatenate([np.full(len(c.p_collision), c.label) for c in clips])
    scores = np.concatenate([c.p_collision for c in clips])
    keep = ~np.isnan(scores)
    labels, scores = labels[keep], scores[keep]
    decisions = (scores > 0.5).astype(int)
    both = len(set(labels.tolist())) == 2
    return {
        "frames": int(labels.size),
        "accuracy": float(accuracy_score(labels, decisions)),
        "roc_auc": float(roc_auc_score(labels, scores)) if both else None,
        "mcc": float(matthews_corrcoef(labels, decisions)),
    }


def first_alarm(p_collision: np.ndarray) -> int:
    """The index of the first frame predicted as collision, or the clip's length."""
    alarms = np.flatnonzero(np.nan_to_num(p_collision, nan=0.0) > 0.5)
    return int(alarms[0]) if alarms.size else len(p_collision)


def time_of_prediction(clips: list[ClipPredictions]) -> dict | None:
    collisions = [c for c in clips if c.label == 1]
    if not collisions:
        return None
    alarms = [first_alarm(c.p_collision) for c in collisions]
    mean_length = float(np.mean([len(c.p_collision) for c in collisions]))
    # Frames of warning before the impact: none for a clip never alarmed, which may end before its impact.
    warned = [
        max(c.impact_frame - a, 0) if a < len(c.p_collision) else 0
        for c, a in zip(collisions, alarms)
        if c.impact_frame is not None
    ]
    return {
        "collision_clips": len(collisions),
        "atp_frames": float(np.mean(alarms)),
        "mean_clip_frames": mean_length,
        "atp_ratio": float(np.mean(alarms)) / mean_length,
        "frames_before_impact": float(np.mean(warned)) if warned else None,
        "detected_share": float(np.mean([a < len(c.p_collision) for c, a in zip(collisions, alarms)])),
    }


def clip_scores(clips: list[ClipPredictions]) -> dict:
    """ROC AUC over clips, each scored by its last frame's p(collision) or its
    highest one: how well whole clips are told apart."""
    from sklearn.metrics import roc_auc_score

    labels = [c.label for c in clips]
    if len(set(labels)) < 2:
        return {"clips": len(clips), "roc_auc_last_frame": None, "roc_auc_max": None}
    last = [c.p_collision[~np.isnan(c.p_collision)][-1] for c in clips]
    highest = [np.nanmax(c.p_collision) for c in clips]
    return {
        "clips": len(clips),
        "roc_auc_last_frame": float(roc_auc_score(labels, last)),
        "roc_auc_max": float(roc_auc_score(labels, highest)),
    }


# Seconds before a clip's end at which clips are told apart (``by_horizon``).
HORIZONS_S = (0.0, 0.5, 1.0, 1.5)
DEFAULT_FPS = 15.0  # where a dataset does not say (highway-env's rate)


def _auc(labels: list[int], scores: list[float]) -> float | None:
    from sklearn.metrics import roc_auc_score

    return float(roc_auc_score(labels, scores)) if len(set(labels)) == 2 else None


def frame_auc(clips: list[ClipPredictions]) -> float | None:
    labels = np.concatenate([np.full(len(c.p_collision), c.label) for c in clips])
    scores = np.concatenate([c.p_collision for c in clips])
    keep = ~np.isnan(scores)
    return _auc(labels[keep].tolist(), scores[keep].tolist())


def by_horizon(clips: list[ClipPredictions], fps: float | None) -> list[dict]:
    """For k of ``HORIZONS_S``: the ROC AUC over clips, each scored k seconds (in
    whole frames) before its last frame; clips without a score there are left out."""
    rows = []
    for seconds in HORIZONS_S:
        k = round(seconds * (fps or DEFAULT_FPS))
        scored_ = [(c.label, c.p_collision[-1 - k]) for c in clips if len(c.p_collision) > k]
        scored_ = [(label, s) for label, s in scored_ if not np.isnan(s)]
        rows.append(
            {
                "seconds_before_end": seconds,
                "frames_before_end": k,
                "clips": len(scored_),
                "roc_auc": _auc([label for label, _ in scored_], [s for _, s in scored_]),
            }
        )
    return rows


def rise(clips: list[ClipPredictions], frames: int = 60) -> dict:
    """Mean p(collision) over collision clips by frames before their impact (where
    the impact frame is known), and over safe clips by frames before their end, for 0
    to ``frames - 1`` frames: a model that anticipates rises towards the impact."""

    def means(series: list[np.ndarray]) -> list[float | None]:
        out = []
        for k in range(frames):
            values = [s[k] for s in series if len(s) > k and not np.isnan(s[k])]
            out.append(float(np.mean(values)) if values else None)
        return out

    collisions = []
    for c in clips:
        if c.label == 1 and c.impact_frame is not None:
            # Index j of the series is j frames before the impact, which may lie past the clip's
            # end; frames after the impact (a clip that goes on past it) are in none.
            t = np.arange(len(c.p_collision))
            keep = (t <= c.impact_frame) & (c.impact_frame - t < frames)
            before = np.full(frames, np.nan)
            before[c.impact_frame - t[keep]] = c.p_collision[keep]
            collisions.append(before)
    return {
        "collision_by_frames_before_impact": means(collisions),
        "safe_by_frames_before_end": means([c.p_collision[::-1] for c in clips if c.label == 0]),
    }


def anticipation(clips: list[ClipPredictions], fps: float | None) -> dict:
    """The AUCs a rule or a model is compared by: over frames, over clips by their
    last frame and their highest score, and by horizon."""
    level = clip_scores(clips)
    return {
        "frame_roc_auc": frame_auc(clips),
        "clip_roc_auc_last_frame": level["roc_auc_last_frame"],
        "clip_roc_auc_max": level["roc_auc_max"],
        "by_horizon": by_horizon(clips, fps),
    }


def clip_metrics(clips: list[ClipPredictions], fps: float | None = None) -> dict:
    """Frame metrics, the time of prediction, the clip-level AUCs, the AUC by horizon
    and the rise towards the impact together."""
    return {
        **frame_metrics(clips),
        "time_of_prediction": time_of_prediction(clips),
        "clip_level": clip_scores(clips),
        "by_horizon": by_horizon(clips, fps),
        "rise": rise(clips),
    }
