"""The paper's metrics for an exported file on a dataset, and how often its decisions
agree with PyTorch's on the same weights, so that a user can confirm that export
changed no prediction.

sg2vec runs as it is deployed: one padded frame per query, the LSTM state carried
over a clip (full history) or restarted over each frame's last five frames
(5-frames). DPM runs one 5-frame window per query, for every frame from the fifth on.
The PyTorch side is the eager model built from the weights the file records (the
bundled ones, its checkpoint if the file is still there with the same sha256, or the
seeded untrained ones), fed the same inputs through the same loop.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..errors import GraphError, UserError
from ..models import registry
from ..models.queries import scored
from ..models.weights import bundled_weights, default_weights, load_checkpoint
from ..runtimes.artifacts import open_facts, read_facts
from ..util.files import file_sha256, read_input
from ..util.workers import Workers, per_process, run_tasks
from .baselines import RULES, baselines, rule_scores
from .bootstrap import intervals
from .clips import usable_clips
from .metrics import ClipPredictions, clip_metrics
from .notes import recorded_warnings


def _runtimes(shared) -> list:
    """The artifact's runtime, and PyTorch's model of ``weights`` fed the same inputs
    where there are weights, from ``shared`` = (file name, its bytes, facts, mode,
    weights): one thread each, so that a query's result is the same in any worker."""
    name, data, facts, _, weights = shared
    runtimes = [open_facts(name, facts, data=data, threads=1)]
    if weights is not None:
        runtimes.append(open_facts(name, facts, weights.build()))
    if "torch" in sys.modules:  # a TorchScript file or the reference model (an ONNX file alone needs none)
        sys.modules["torch"].set_num_threads(1)
    return runtimes


def _predict_clip(shared, clip):
    """p(collision) per frame of ``clip`` from each runtime, queried as the model is
    deployed; the warnings raised."""
    _, _, facts, mode, _ = shared
    queries = registry.get(facts["model"]).queries
    queried = np.arange(queries.min_frames - 1, clip.length)  # the frames a query ends on
    with recorded_warnings() as notes:
        predictions = []
        for runtime in per_process(shared, _runtimes):
            try:
                p = queries.p_collision(runtime.run, facts, getattr(clip, queries.part), mode)
            except GraphError as exc:
                raise UserError(f"clip {clip.name}: {exc}") from None
            scored(p[queried], queried, clip.name)
            predictions.append(ClipPredictions(clip.label, clip.impact_frame, p))
    return predictions, notes


def _checkpoint_file(source: dict, artifact: Path) -> Path | None:
    """The checkpoint a file was exported from, beside it or in the current folder,
    if one of that name still has the recorded sha256 (the manifest names it by file
    name only, so that it holds no path of the machine that exported it; an export of
    0.1 recorded its path, which is tried first)."""
    name = source.get("file") or Path(source.get("path", "")).name
    candidates = [Path(source["path"])] if source.get("path") else []
    candidates += [folder / name for folder in (artifact.parent, Path.cwd())] if name else []
    return next((p for p in candidates if p.is_file() and file_sha256(p) == source.get("sha256")), None)


def reference_weights(facts: dict, checkpoint: Path | None, artifact: Path):
    """The weights a file was exported from, as the manifest records them."""
    model, source = facts["model"], facts["weights"]
    entry = registry.get(model)
    ratio = facts.get("pooling_ratio")  # None: the model's default (a model without one takes none)
    if checkpoint is not None:
        return load_checkpoint(checkpoint, model, ratio)
    if source.get("kind") == "bundled":
        weights = bundled_weights(model)
        if weights.source["sha256"] != source.get("sha256"):
            raise UserError(
                f"the file was exported from other bundled {model} weights than this sg2vec-edge ships "
                "(another version): evaluate it with that version, or --no-reference"
            )
        return weights
    if source.get("kind") == "untrained":
        seed = source.get("seed")
        if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
            raise UserError(
                f"{artifact}: its metadata gives the untrained weights' seed as {json.dumps(seed)[:40]}, not a whole "
                "number 0 or more: the file was altered; export it again, or pass --no-reference"
            )
        try:
            config = entry.config(facts.get("config"))
        except UserError as exc:
            raise UserError(f"{artifact}: its metadata gives {exc}") from None
        return default_weights(model, config, seed)
    path = _checkpoint_file(source, artifact)
    if path is None:
        raise UserError(
            f"the file was exported from checkpoint {source.get('file') or source.get('path')} "
            f"(sha256 {str(source.get('sha256'))[:12]}...), "
            "which is neither beside it nor in this folder as it was: "
            "pass that checkpoint with --checkpoint, or --no-reference to skip the comparison with PyTorch"
        )
    return load_checkpoint(path, model, ratio)


def _usable_positions(dataset, models: list[str], skip_unusable: bool) -> tuple[list[int], list[dict]]:
    """The clips every model can use, and those skipped (with the first model's reason)."""
    usable, skipped = None, {}
    for model in models:
        positions, left = usable_clips(dataset, model, skip_unusable, "evaluate")
        usable = set(positions) if usable is None else usable & set(positions)
        for clip in left:
            skipped.setdefault(clip["name"], clip)
    return sorted(usable), list(skipped.values())


def _check_vocabulary(facts: dict, dataset, artifact: Path) -> None:
    vocab = facts.get("vocabulary") or {}
    if vocab:
        names = [dataset.vocabulary.get(k) for k in ("relations", "node_types")]
        if names != [vocab.get("relations"), vocab.get("node_types")]:
            raise UserError(
                f"{dataset.folder} uses the {dataset.vocabulary.get('name')} vocabulary but {artifact} was made for "
                f"{vocab.get('name')}: the ids mean different things; use a dataset in the model's vocabulary"
            )


def _trained_on(dataset, facts: dict) -> list[str]:
    """The warning where ``dataset``'s simulated episodes are the weights' own: a
    dataset of one seed holds the same episodes (each seeded by the dataset's seed and
    its index), so its first clips are training clips and its figures are not held out."""
    trained = ((facts.get("weights") or {}).get("training") or {}).get("data") or {}
    seed = dataset.provenance.get("seed")
    if (
        seed is None
        or trained.get("simulation_seed") != seed
        or trained.get("source") != dataset.provenance.get("source")
    ):
        return []
    return [
        f"{dataset.folder} holds the simulated episodes of seed {seed}, whose first {trained.get('clips')} the weights "
        "were trained on: these figures are not held out; simulate held-out clips with another --seed"
    ]


def _trained_horizon(facts: dict) -> float | None:
    """The horizon (s) of the clips the file's weights were trained on, where its metadata says."""
    training = (facts.get("weights") or {}).get("training") or {}
    return (training.get("data") or {}).get("horizon_s")


def _run(artifact: Path, facts: dict, clips, mode: str, weights, workers: Workers):
    """Every clip's predictions by the file (and by PyTorch, with ``weights``): the
    predictions, the agreement and the warnings."""
    shared = (artifact.name, read_input(artifact, "exported file"), facts, mode, weights)
    per_clip = run_tasks(_predict_clip, clips, workers, shared, describe=f"evaluate {artifact.name}", unit="clip")
    predictions = [runs[0] for runs, _ in per_clip]
    agreement = None
    if weights is not None:
        expected = [runs[1] for runs, _ in per_clip]
        got = np.concatenate([p.p_collision for p in predictions])
        want = np.concatenate([p.p_collision for p in expected])
        keep = ~np.isnan(want)
        agreement = {
            "frames": int(keep.sum()),
            "decisions_agree": float(np.mean((got[keep] > 0.5) == (want[keep] > 0.5))),
            "max_abs_diff_p_collision": float(np.max(np.abs(got[keep] - want[keep]))),
        }
    return predictions, agreement, [n for _, task in per_clip for n in task]


def evaluate(
    artifact: Path,
    dataset,
    mode: str = "full",
    checkpoint: Path | None = None,
    reference: bool = True,
    skip_unusable: bool = False,
    workers: Workers = Workers(),
    bootstrap: int = 0,
    against: Path | None = None,
) -> dict:
    """The metrics of ``artifact`` on the clips of ``dataset`` its model can use (with
    ``skip_unusable``; else every clip must be usable), and its agreement with PyTorch;
    the clips run by ``workers``. With ``bootstrap`` draws, an interval for every
    figure; with ``against`` (another exported file), its metrics on the same clips
    and the paired intervals of the differences (this file's figure minus its)."""
    facts = read_facts(artifact)
    mode = registry.get(facts["model"]).mode(mode)
    other = read_facts(against) if against is not None else None
    models = [facts["model"]] + ([other["model"]] if other else [])
    positions, skipped = _usable_positions(dataset, models, skip_unusable)
    clips = [dataset.clips[p] for p in positions]
    if bootstrap and len({c.label for c in clips}) < 2:
        raise UserError(
            f"{dataset.folder} has clips of one label only: --bootstrap draws collision and safe clips, give a "
            "dataset with both"
        )
    for file, file_facts in ((artifact, facts), (against, other)):
        if file_facts:
            _check_vocabulary(file_facts, dataset, file)
    # The weights to compare with are found (or refused) before the artifact runs.
    weights = reference_weights(facts, checkpoint, artifact) if reference else None
    other_mode = (mode if mode in registry.get(other["model"]).queries.modes else "full") if other else None
    with recorded_warnings() as notes:
        predictions, agreement, warned = _run(artifact, facts, clips, mode, weights, workers)
        result = {
            "artifact": str(artifact),
            "model": facts["model"],
            "mode": mode,
            "dataset": str(dataset.folder),
            # How the clips were made, where the dataset says (simulate's seed, and its horizon).
            "seed": dataset.provenance.get("seed"),
            "horizon_frames": dataset.provenance.get("horizon_frames"),
            "horizon_s": dataset.provenance.get("horizon_s"),
            "view": dataset.provenance.get("view"),
            "trained_horizon_s": _trained_horizon(facts),
            # The weights scored, by the sha256 the file records: a quoted figure is of these.
            "weights_sha256": (facts.get("weights") or {}).get("sha256"),
            "clips": len(clips),
            "skipped_clips": skipped,
            "metrics": clip_metrics(predictions, dataset.fps),
            "baselines": baselines(clips, dataset.vocabulary, dataset.fps),
            "agreement": agreement,
            "against": None,
            "bootstrap": None,
        }
        runs = {"model": predictions}
        if other:
            # Its agreement with PyTorch is its own evaluation's: here it is only scored.
            other_predictions, _, other_warned = _run(against, other, clips, other_mode, None, workers)
            warned += other_warned
            result["against"] = {
                "artifact": str(against),
                "model": other["model"],
                "mode": other_mode,
                "trained_horizon_s": _trained_horizon(other),
                "weights_sha256": (other.get("weights") or {}).get("sha256"),
                "metrics": clip_metrics(other_predictions, dataset.fps),
            }
            runs["against"] = other_predictions
        if bootstrap:
            if all(c.graphs is not None for c in clips):
                runs.update({f"rule {rule}": rule_scores(clips, dataset.vocabulary, rule) for rule in RULES})
            others = [name for name in runs if name != "model"]
            pairs = [("model", name) for name in others]
            if other:
                pairs += [("against", name) for name in others if name.startswith("rule ")]
            rules = tuple(name for name in runs if name.startswith("rule "))
            result["bootstrap"] = intervals(runs, dataset.fps, bootstrap, pairs=tuple(pairs), scores=rules)
    # The clips' own warnings first, in clip order, then this process's.
    return {**result, "warnings": list(dict.fromkeys(_trained_on(dataset, facts) + warned + notes))}
