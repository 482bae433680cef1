"""The clips a model can use: a clip without what the model reads (sg2vec's scene
graphs, DPM's frames), or shorter than one of its queries (DPM's 5-frame window), is
refused before any work with the others named, or skipped when the user asks
(``--skip-unusable``), the skip recorded with the results. ``protocol`` and
``evaluation`` use it."""

from __future__ import annotations

from ..errors import DatasetError
from ..models import registry

# Names shown of the clips that share a reason: enough to find them in dataset.json.
SHOWN = 3


def _reason(clip, entry: registry.ModelEntry) -> str | None:
    """Why ``entry``'s model cannot use ``clip``, or None if it can."""
    queries = entry.queries
    if getattr(clip, queries.part) is None:
        return f"no {queries.noun}"
    if clip.length < queries.min_frames:
        return f"fewer frames than the {queries.min_frames} of one {entry.label} window"
    return None


def first_names(names: list[str]) -> str:
    """The first few of ``names``, and how many more."""
    shown = ", ".join(names[:SHOWN])
    return shown + (f" and {len(names) - SHOWN} more" if len(names) > SHOWN else "")


def usable_clips(dataset, model: str, skip: bool, action: str) -> tuple[list[int], list[dict]]:
    """The positions in ``dataset.clips`` of the clips ``model`` can use, and the
    skipped ones (name and reason). An unusable clip without ``skip``, or no usable
    clip at all, is one line naming how many, the first few and why; ``action``
    ("train", "evaluate") is what the fix offers to do on the others."""
    entry = registry.get(model)
    queries = entry.queries
    reasons = [_reason(clip, entry) for clip in dataset.clips]
    usable = [position for position, reason in enumerate(reasons) if reason is None]
    if len(usable) == len(reasons):
        return usable, []
    by_reason: dict[str, list] = {}
    for clip, reason in zip(dataset.clips, reasons):
        if reason is not None:
            by_reason.setdefault(reason, []).append(clip)
    need = f"at least {queries.min_frames} {queries.noun}" if queries.min_frames > 1 else queries.noun
    if not usable and list(by_reason) == [f"no {queries.noun}"]:
        raise DatasetError(f"{dataset.folder} has no {queries.noun} for {entry.name}: give a dataset that has them")
    unusable = sum(len(clips) for clips in by_reason.values())
    why = "; ".join(
        f"{len(clips)} {'has' if len(clips) == 1 else 'have'} {reason} ({first_names([c.name for c in clips])})"
        for reason, clips in by_reason.items()
    )
    if not usable:
        raise DatasetError(
            f"{dataset.folder}: none of its {unusable} clips can be used by {entry.label}: {why}: "
            f"give a dataset whose clips have {need}"
        )
    if not skip:
        raise DatasetError(
            f"{dataset.folder}: {unusable} of its {len(dataset.clips)} clips cannot be used by {entry.label}: {why}: "
            f"give a dataset whose every clip has {need}, or pass --skip-unusable to {action} on the other {len(usable)}"
        )
    return usable, [{"name": c.name, "reason": r} for c, r in zip(dataset.clips, reasons) if r is not None]
