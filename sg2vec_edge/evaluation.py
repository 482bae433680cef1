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

from pathlib import Path

import numpy as np

from .artifacts import DPM_FRAMES, read_facts
from .errors import GraphError, UserError
from .metrics import ClipPredictions, clip_metrics


def _dpm_probabilities(runtime, clip) -> np.ndarray:
    from .frames import windows

    p = np.full(clip.length, np.nan)
    for end in range(DPM_FRAMES - 1, clip.length):
        p[end] = float(runtime.run({"frames": windows(clip.images, [end])})["probs"][0, 1])
    return p


def predict(artifact: Path, facts: dict, clips, mode: str, module=None) -> list[ClipPredictions]:
    """p(collision) per frame of each clip, from the artifact (or ``module`` fed the
    artifact's inputs)."""
    from .exporters.specs import dpm_spec
    from .runner import ClipRunner
    from .runtimes import TorchModuleRuntime, open_artifact

    if facts["model"] == "sg2vec":
        runner = ClipRunner(artifact, module)
    else:
        spec = dpm_spec()
        names = spec.input_names, spec.output_names
        runtime = open_artifact(artifact, *names) if module is None else TorchModuleRuntime(module, *names)
    predictions = []
    for clip in clips:
        if facts["model"] == "sg2vec":
            try:
                p = np.exp(runner.run_clip(clip.graphs, mode)[:, 1].astype(np.float64))
            except GraphError as exc:
                raise UserError(f"clip {clip.name}: {exc}") from None
        else:
            p = _dpm_probabilities(runtime, clip)
        predictions.append(ClipPredictions(clip.label, clip.impact_frame, p))
    return predictions


def _usable(dataset, model: str):
    part = "graphs" if model == "sg2vec" else "images"
    clips = [c for c in dataset.clips if getattr(c, part) is not None]
    if not clips:
        raise UserError(
            f"{dataset.folder} has no {'scene graphs' if model == 'sg2vec' else 'frames'} for {model}: "
            "give a dataset that has them"
        )
    if model == "dpm" and all(c.length < DPM_FRAMES for c in clips):
        raise UserError(f"{dataset.folder}: every clip is shorter than the {DPM_FRAMES} frames of one DPM window")
    return clips


def reference_weights(facts: dict, checkpoint: Path | None):
    """The weights a file was exported from, as the manifest records them."""
    from .checkpoints import bundled_weights, default_weights, load_checkpoint
    from .models import Sg2vecConfig

    model, source = facts["model"], facts["weights"]
    ratio = facts.get("pooling_ratio", Sg2vecConfig.pooling_ratio)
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
        config = Sg2vecConfig(**facts["config"]) if model == "sg2vec" else None
        return default_weights(model, config, source["seed"])
    path = Path(source.get("path", ""))
    from .artifacts import file_sha256

    if not path.is_file() or file_sha256(path) != source.get("sha256"):
        raise UserError(
            f"the file was exported from checkpoint {path}, which is gone or has changed since: "
            "pass that checkpoint with --checkpoint, or --no-reference to skip the comparison with PyTorch"
        )
    return load_checkpoint(path, model, ratio)


def evaluate(
    artifact: Path, dataset, mode: str = "full", checkpoint: Path | None = None, reference: bool = True
) -> dict:
    facts = read_facts(artifact)
    model = facts["model"]
    if model == "dpm" and mode != "full":
        raise UserError("--mode 5-frames is an sg2vec mode: DPM always sees one 5-frame window")
    clips = _usable(dataset, model)
    vocab = facts.get("vocabulary") or {}
    if model == "sg2vec" and vocab:
        names = [dataset.vocabulary.get(k) for k in ("relations", "node_types")]
        if names != [vocab.get("relations"), vocab.get("node_types")]:
            raise UserError(
                f"{dataset.folder} uses the {dataset.vocabulary.get('name')} vocabulary but {artifact} was made for "
                f"{vocab.get('name')}: the ids mean different things; use a dataset in the model's vocabulary"
            )
    predictions = predict(artifact, facts, clips, mode)
    result = {
        "artifact": str(artifact),
        "model": model,
        "mode": mode,
        "dataset": str(dataset.folder),
        "clips": len(clips),
        "metrics": clip_metrics(predictions),
        "agreement": None,
    }
    if reference:
        eager = reference_weights(facts, checkpoint).build()
        expected = predict(artifact, facts, clips, mode, eager)
        got = np.concatenate([p.p_collision for p in predictions])
        want = np.concatenate([p.p_collision for p in expected])
        keep = ~np.isnan(want)
        result["agreement"] = {
            "frames": int(keep.sum()),
            "decisions_agree": float(np.mean((got[keep] > 0.5) == (want[keep] > 0.5))),
            "max_abs_diff_p_collision": float(np.max(np.abs(got[keep] - want[keep]))),
        }
    return result
