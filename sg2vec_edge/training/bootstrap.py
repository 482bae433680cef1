"""Bootstrap intervals of the held-out figures, and of the difference between two
models scored on the same clips: pure functions of per-frame predictions.

The unit resampled is the clip, never the frame: a clip's frames share its label and
its scene, so resampling frames would treat 34 correlated frames as 34 independent
ones and give intervals far too narrow. The resampling is stratified by label (each
draw keeps the number of collision and safe clips, so every AUC is defined in every
draw, as pROC's stratified bootstrap does). An interval is the 2.5th and 97.5th
percentiles of the figure over the draws (the percentile method); a paired interval
draws the same clips for both models, so what the clips share cancels.

An AUC of a draw is computed with each clip weighted by how often it was drawn:
the Mann-Whitney statistic with ties counted half, which is what
``sklearn.metrics.roc_auc_score`` gives for the same frames repeated (a test holds the
two equal), in one pass over the frames sorted once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .metrics import DEFAULT_FPS, HORIZONS_S, ClipPredictions, first_alarm

LEVEL = 0.95
DEFAULT_SEED = 0


class _Weighted:
    """Scores and labels of frames, each belonging to a clip, sorted once: the AUC
    for any weighting of the clips."""

    def __init__(self, scores: np.ndarray, labels: np.ndarray, clips: np.ndarray):
        keep = ~np.isnan(scores)
        values, self.group = np.unique(scores[keep], return_inverse=True)
        self.groups = len(values)
        self.positive = labels[keep] == 1
        self.clip = clips[keep]

    def auc(self, clip_weights: np.ndarray) -> float:
        w = clip_weights[self.clip]
        pos = np.bincount(self.group, w * self.positive, self.groups)
        neg = np.bincount(self.group, w * ~self.positive, self.groups)
        if not (pos.any() and neg.any()):
            return math.nan  # one label only (clips too short for a horizon): no AUC
        below = np.cumsum(neg) - neg
        return float((pos * (below + 0.5 * neg)).sum() / (pos.sum() * neg.sum()))


def _clip_level(clips: list[ClipPredictions], pick) -> _Weighted:
    """One score per clip (``pick(p)``, NaN where it has none) as frames of their own."""
    scores = np.array([pick(c.p_collision) for c in clips], np.float64)
    return _Weighted(scores, np.array([c.label for c in clips]), np.arange(len(clips)))


def _at(k: int):
    def pick(p: np.ndarray) -> float:
        return p[-1 - k] if len(p) > k else np.nan

    return pick


def _last(p: np.ndarray) -> float:
    real = p[~np.isnan(p)]
    return real[-1] if real.size else np.nan


def _highest(p: np.ndarray) -> float:
    return np.nanmax(p) if (~np.isnan(p)).any() else np.nan


@dataclass(frozen=True)
class _Figures:
    """Every figure of a model's clips that an interval is given for, for any weighting."""

    aucs: dict[str, _Weighted]
    alarms: np.ndarray | None  # the first frame predicted as collision, per collision clip (ATP); None for scores
    lengths: np.ndarray
    collision: np.ndarray  # the clips' positions that are collision clips

    def values(self, weights: np.ndarray) -> dict[str, float]:
        out = {name: figure.auc(weights) for name, figure in self.aucs.items()}
        if self.alarms is not None:
            w = weights[self.collision]
            out["atp_ratio"] = float((w * self.alarms).sum() / (w * self.lengths).sum())
        return out


def _figures(clips: list[ClipPredictions], fps: float | None, probabilities: bool) -> _Figures:
    labels = np.concatenate([np.full(len(c.p_collision), c.label) for c in clips])
    owners = np.concatenate([np.full(len(c.p_collision), i) for i, c in enumerate(clips)])
    aucs = {
        "frame_roc_auc": _Weighted(np.concatenate([c.p_collision for c in clips]), labels, owners),
        "clip_roc_auc_last_frame": _clip_level(clips, _last),
        "clip_roc_auc_max": _clip_level(clips, _highest),
    }
    for seconds in HORIZONS_S:
        aucs[f"clip_roc_auc_{seconds:g}_s_before_end"] = _clip_level(clips, _at(round(seconds * (fps or DEFAULT_FPS))))
    collision = np.array([i for i, c in enumerate(clips) if c.label == 1], int)
    if not probabilities:  # a rule's scores: only an order, so no alarm at 0.5
        return _Figures(aucs, None, None, collision)
    return _Figures(
        aucs,
        np.array([first_alarm(clips[i].p_collision) for i in collision], np.float64),
        np.array([len(clips[i].p_collision) for i in collision], np.float64),
        collision,
    )


def _draws(labels: np.ndarray, draws: int, seed: int):
    """Per draw, how often each clip was drawn (stratified by label)."""
    rng = np.random.default_rng(seed)
    strata = [np.flatnonzero(labels == label) for label in (0, 1)]
    for _ in range(draws):
        weights = np.zeros(len(labels))
        for members in strata:
            np.add.at(weights, rng.choice(members, size=len(members)), 1.0)
        yield weights


def _summary(value: float, drawn: list[float]) -> dict:
    """A figure and its percentile interval (over the draws where it is defined), or
    None for a figure these clips do not define."""
    drawn = [v for v in drawn if not math.isnan(v)]
    if math.isnan(value) or not drawn:
        return {"value": None, "interval": None}
    low, high = np.percentile(drawn, [100 * (1 - LEVEL) / 2, 100 * (1 + LEVEL) / 2])
    return {"value": value, "interval": [float(low), float(high)]}


def _check_same_clips(runs: dict[str, list[ClipPredictions]]) -> np.ndarray:
    labels = {name: np.array([c.label for c in clips]) for name, clips in runs.items()}
    first = next(iter(labels.values()))
    if any(len(v) != len(first) or (v != first).any() for v in labels.values()):
        raise ValueError("bootstrap of predictions on different clips")
    return first


def intervals(
    runs: dict[str, list[ClipPredictions]],
    fps: float | None,
    draws: int,
    seed: int = DEFAULT_SEED,
    pairs: tuple[tuple[str, str], ...] = (),
    scores: tuple[str, ...] = (),
) -> dict:
    """For each run (a model's or a rule's predictions on the same clips, in the same
    order): the percentile interval of each figure over ``draws`` stratified draws of
    clips; for each pair (a, b), the interval of a's figure minus b's on the same draws.
    The runs named in ``scores`` give scores that only order the frames (a rule's), not
    probabilities: they have AUCs but no time of prediction."""
    labels = _check_same_clips(runs)
    figures = {name: _figures(clips, fps, name not in scores) for name, clips in runs.items()}
    samples: dict[str, list[dict[str, float]]] = {name: [] for name in runs}
    for weights in _draws(labels, draws, seed):
        for name, figure in figures.items():
            samples[name].append(figure.values(weights))
    point = {name: figure.values(np.ones(len(labels))) for name, figure in figures.items()}

    def summary(value: dict, drawn: list[dict]) -> dict:
        return {key: _summary(value[key], [d[key] for d in drawn]) for key in value}

    def minus(a: dict, b: dict) -> dict:
        return {key: a[key] - b[key] for key in a if key in b}

    return {
        "draws": draws,
        "seed": seed,
        "level": LEVEL,
        "resampled": "clips, stratified by label",
        "intervals": {name: summary(point[name], samples[name]) for name in runs},
        "differences": {
            f"{a} - {b}": summary(minus(point[a], point[b]), [minus(x, y) for x, y in zip(samples[a], samples[b])])
            for a, b in pairs
        },
    }
