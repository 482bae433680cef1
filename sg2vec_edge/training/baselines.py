"""Zero-parameter rules that score a clip's frames from its scene graphs alone, so
that a model's figures can be read against what needs no learning: where a rule
tells the clips apart as well as the model, the dataset gives its labels away.

- ``closest_proximity``: the closest proximity relation in the frame (none 0,
  visible 1, near 2, very_near 3, super_near 4, near_coll 5), found by the
  vocabulary's relation names, so any vocabulary's ids serve;
- ``node_count``: how many nodes the frame has (more road users in view).

Both are scored by ``metrics.anticipation``, as the models are.
"""

from __future__ import annotations

import numpy as np

from .metrics import ClipPredictions, anticipation

# Nearest last: a rule's score is the position of the closest one plus one.
PROXIMITY_NAMES = ("visible", "near", "very_near", "super_near", "near_coll")


def _closest_proximity(vocabulary: dict):
    ranks = np.zeros(len(vocabulary["relations"]))
    for rank, name in enumerate(PROXIMITY_NAMES, start=1):
        if name in vocabulary["relations"]:
            ranks[vocabulary["relations"].index(name)] = rank
    return lambda graph: float(ranks[graph.edge_type].max(initial=0.0))


def _node_count(vocabulary: dict):
    return lambda graph: float(graph.num_nodes)


RULES = {"closest_proximity": _closest_proximity, "node_count": _node_count}


def rule_scores(clips, vocabulary: dict, rule: str) -> list[ClipPredictions]:
    """The rule's score for every frame of each clip (clips with scene graphs)."""
    score = RULES[rule](vocabulary)
    return [
        ClipPredictions(c.label, c.impact_frame, np.array([score(g) for g in c.graphs], np.float64))
        for c in clips
        if c.graphs is not None
    ]


def baselines(clips, vocabulary: dict, fps: float | None) -> dict | None:
    """Each rule's AUCs on the clips, or None where they have no scene graphs."""
    if not any(c.graphs is not None for c in clips):
        return None
    return {rule: anticipation(rule_scores(clips, vocabulary, rule), fps) for rule in RULES}
