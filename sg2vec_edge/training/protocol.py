"""Training and cross-validation of sg2vec and DPM by the paper's protocol.

Adam at the paper's learning rates (sg2vec 5e-5, DPM 1e-4) with the public trainer's
weight decay (5e-4), an NLL loss weighted by the "balanced" class weights of the
training frames, stratified k-fold over clips (never over windows: windows of one clip
overlap, and splitting them leaks the test fold into training, as the public DPM code
does), or none (``folds`` 0: the final fit alone, for a study that holds out clips of
its own). The epoch kept is chosen on a
stratified validation split of the training folds, never on the test fold: the one
with the highest validation ROC AUC over frames, with early stopping after
``patience`` epochs without a better one. (Not the lowest validation loss: on clips
whose collision cannot be read off their last frame, the class-weighted NLL of the
validation clips rises from the first epoch on while their AUC rises for several, so
the loss kept the untrained model.) After the folds, the same
procedure on all clips gives the checkpoint written out; the folds' metrics describe
that procedure.

sg2vec is trained exactly as it is exported: the same module, frame embeddings from
``Sg2vec.embed`` and the LSTM through ``Sg2vec.step``, in full-history mode (the state
carries over a whole clip) or in 5-frames mode (a fresh LSTM pass over each frame's
last five frames). DPM is trained on ``windows_per_clip`` windows drawn at random
from each training clip per epoch (a pass over every window of 300 clips would take
15 minutes on 2 cores) and tested on all of them.

Before any work, the clips the model cannot use are named (or skipped, when asked,
``clips``); during the run other libraries' warnings are kept as the run's own
(``notes``). What training does with each kind of query is the registry entry's ``fitting``
(``models/fitting.py``); the files a
run writes, in ``records``.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import asdict, dataclass, replace
from typing import Callable

import numpy as np

from ..errors import UserError
from ..models import registry
from ..util.workers import Workers, per_process, run_tasks
from .baselines import baselines
from .clips import usable_clips
from .metrics import ClipPredictions, clip_metrics, frame_metrics
from .notes import recorded_warnings
from .settings import Settings


def _loss(predictions: list[ClipPredictions], weights: np.ndarray) -> float:
    """The class-weighted NLL of predictions, as training minimises it."""
    labels = np.concatenate([np.full(len(c.p_collision), c.label) for c in predictions])
    p = np.concatenate([c.p_collision for c in predictions])
    keep = ~np.isnan(p)
    labels, p = labels[keep], np.clip(p[keep], 1e-12, 1 - 1e-12)
    nll = -np.where(labels == 1, np.log(p), np.log1p(-p))
    return float((weights[labels] * nll).sum() / weights[labels].sum())


def optimizer_for(model, settings: Settings):
    """Adam at the settings' learning rate (by default the paper's) and weight decay."""
    import torch

    resolved = settings.resolved()
    return torch.optim.Adam(model.parameters(), lr=resolved.learning_rate, weight_decay=resolved.weight_decay)


def _fit(task, clips, indices, settings: Settings, seed: int, describe: str, bars: bool):
    """Train on ``indices`` (a validation split of them chooses the epoch): the best
    model and what happened; ``bars``: a tqdm bar of its epochs."""
    import torch
    from sklearn.model_selection import train_test_split
    from sklearn.utils.class_weight import compute_class_weight
    from tqdm import tqdm

    labels = np.array([clips[i].label for i in indices])
    validation = max(2, math.ceil(settings.validation_share * len(indices)))  # one clip of each class at least
    fit_idx, val_idx = train_test_split(np.asarray(indices), test_size=validation, stratify=labels, random_state=seed)
    frame_labels = task.fitting.frame_labels(clips, fit_idx)
    class_weights = compute_class_weight("balanced", classes=np.array([0, 1]), y=frame_labels)
    weights = torch.tensor(class_weights, dtype=torch.float32)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = task.new_model()
    optimizer = optimizer_for(model, settings)
    best, best_auc, best_epoch, history = None, None, 0, []
    # Off where stderr is no terminal (disable=None): a log or a pipe would keep every
    # redraw above the run's last line; on a terminal it is cleared as it closes.
    epochs = range(1, settings.epochs + 1)
    with tqdm(epochs, desc=describe, unit="epoch", leave=False, disable=None if bars else True) as bar:
        for epoch in bar:
            task.fitting.epoch(model, optimizer, clips, fit_idx, weights, rng)
            validation = task.predict(model, clips, val_idx, task.fitting.validation_stride)
            scores = frame_metrics(validation)
            loss = _loss(validation, class_weights)
            history.append({"epoch": epoch, "validation_loss": loss, **scores})
            auc = -1.0 if scores["roc_auc"] is None else scores["roc_auc"]
            if best_auc is None or auc > best_auc:
                best, best_auc, best_epoch = copy.deepcopy(model.state_dict()), auc, epoch
            bar.set_postfix(val_loss=f"{loss:.3f}", val_auc=f"{auc:.4f}" if auc >= 0 else "n/a", best=best_epoch)
            if epoch - best_epoch >= settings.patience:
                break
    model.load_state_dict(best)
    return model.eval(), {
        "fit_clips": len(fit_idx),
        "validation_clips": len(val_idx),
        "validation_collision_clips": int(sum(clips[i].label for i in val_idx)),
        "class_weights": [float(w) for w in class_weights],
        "epochs_run": len(history),
        "best_epoch": best_epoch,
        "history": history,
    }


def _summary(per_fold: list[dict]) -> dict:
    summary = {}
    for key in ("accuracy", "roc_auc", "mcc"):
        values = [f["metrics"][key] for f in per_fold if f["metrics"][key] is not None]
        summary[key] = {"mean": float(np.mean(values)), "std": float(np.std(values))} if values else None
    return summary


# Told of each fold as it ends: (its index, its test clips' metrics, what its training did).
FoldDone = Callable[[int, dict, dict], None]


def train(
    dataset, settings: Settings, progress=print, workers: Workers = Workers(), fold_done: FoldDone | None = None
) -> tuple[dict, dict]:
    """Cross-validate, then train on all clips the model can use, the folds and the
    final fit run by ``workers``: (state_dict, metrics); ``fold_done`` is told of each
    fold as it ends."""
    settings = settings.resolved()
    positions, skipped = usable_clips(dataset, settings.model, settings.skip_unusable, "train")
    dataset = replace(dataset, clips=[dataset.clips[p] for p in positions])
    least = min(int((dataset.labels == label).sum()) for label in (0, 1))
    if least < 2 * max(settings.folds, 1):
        usable = f" usable by {registry.get(settings.model).label} ({len(skipped)} skipped)" if skipped else ""
        raise UserError(
            f"{dataset.folder} has {int(dataset.labels.sum())} collision and {int((dataset.labels == 0).sum())} safe "
            f"clips{usable}: {settings.folds}-fold cross-validation needs {2 * settings.folds} of each (in every fold "
            "one to test and one to validate); use more clips or fewer --folds"
        )
    with recorded_warnings() as notes:
        state_dict, metrics = _cross_validate(dataset, settings, positions, progress, workers, fold_done)
    # The tasks' own warnings first, in task order, then this process's.
    warned = list(dict.fromkeys(metrics.pop("task_warnings") + notes))
    return state_dict, {**metrics, "skipped_clips": skipped, "warnings": warned}


@dataclass(frozen=True)
class _Job:
    """One training of the protocol: fold ``fold``'s (tested on ``test``), or the final
    fit on every clip (``fold`` None)."""

    fold: int | None
    fit: np.ndarray
    test: np.ndarray | None


def model_config(dataset, model: str):
    """The model's shape for the dataset's vocabulary; None for a model of fixed shape."""
    vocabulary = dataset.vocabulary
    return registry.get(model).config(
        num_features=len(vocabulary["node_types"]) + len(vocabulary["extra_features"]),
        num_relations=len(vocabulary["relations"]),
    )


class _Task:
    """The model's fitting for ``shared`` = (dataset, settings, bars), and a fresh model
    of the dataset's shape."""

    def __init__(self, shared):
        dataset, settings, _ = shared
        entry = registry.get(settings.model)
        config = model_config(dataset, settings.model)
        self.new_model = lambda: entry.new(config)
        self.fitting = entry.fitting(dataset.clips, config, settings)

    def predict(self, model, clips, indices, stride: int = 1) -> list[ClipPredictions]:
        p = self.fitting.predict(model, clips, indices, stride)
        return [ClipPredictions(clips[i].label, clips[i].impact_frame, clip_p) for i, clip_p in zip(indices, p)]


def _run_job(shared, job: _Job):
    """A job as a worker runs it: (the test fold's predictions, or the final model's
    state_dict; what its training did; the warnings it raised)."""
    import torch

    dataset, settings, bars = shared
    torch.set_num_threads(settings.threads)
    with recorded_warnings() as notes:
        task = per_process(shared, _Task)  # sg2vec's padded tensors take seconds
        final = job.fold is None
        describe = "all clips" if final else f"fold {job.fold + 1}/{settings.folds}"
        seed = settings.seed + (settings.folds if final else job.fold)
        model, fit = _fit(task, dataset.clips, job.fit, settings, seed, describe, bars)
        result = model.state_dict() if final else task.predict(model, dataset.clips, job.test)
    return result, fit, notes


def _cross_validate(
    dataset, settings: Settings, positions: list[int], progress, workers: Workers, fold_done: FoldDone | None
) -> tuple[dict, dict]:
    """``train`` on clips the model can use, ``positions`` theirs in the dataset folder."""
    from sklearn.model_selection import StratifiedKFold

    clips, labels = dataset.clips, dataset.labels
    started = time.monotonic()
    jobs = []
    if settings.folds:
        splitter = StratifiedKFold(n_splits=settings.folds, shuffle=True, random_state=settings.seed)
        split = splitter.split(np.zeros(len(labels)), labels)
        jobs = [_Job(fold, fit, test) for fold, (fit, test) in enumerate(split)]
    jobs.append(_Job(None, np.arange(len(clips)), None))
    threads = f"{settings.threads} torch thread{'s' if settings.threads > 1 else ''}"
    what = f"{settings.folds} folds and the final fit" if settings.folds else "the final fit (no cross-validation)"
    progress(f"training {what} on {workers.describe()}, {threads} each")

    def finished(index: int, result) -> None:
        predictions, fit, _ = result
        if jobs[index].fold is not None and fold_done:
            fold_done(index, clip_metrics(predictions, dataset.fps), fit)

    results = run_tasks(
        _run_job, jobs, workers, (dataset, settings, workers.in_process), finished, "folds and final fit", "fit"
    )
    folds, pooled = [], []
    for job, (predictions, fit, _) in zip(jobs[:-1], results):
        pooled.extend(predictions)
        test_clips = [positions[i] for i in job.test]  # as the dataset folder numbers them
        folds.append(
            {"fold": job.fold, "test_clips": test_clips, "fit": fit, "metrics": clip_metrics(predictions, dataset.fps)}
        )
    state_dict, final, _ = results[-1]
    config = model_config(dataset, settings.model)
    metrics = {
        "settings": asdict(settings),
        "sg2vec_config": config.as_dict() if config else None,
        "folds": folds,
        "pooled": clip_metrics(pooled, dataset.fps) if folds else None,
        # The rules on the same clips, the pooled test clips being all of them.
        "baselines": baselines(clips, dataset.vocabulary, dataset.fps),
        "fold_mean": _summary(folds) if folds else None,
        "final": final,
        "task_warnings": [note for _, _, notes in results for note in notes],
        # How long and where: the only entries that differ between runs of the same options.
        "seconds": {"total": round(time.monotonic() - started, 1)},
        "ran_on": workers.describe() if not workers.cluster else "a Dask cluster",
    }
    return state_dict, metrics
