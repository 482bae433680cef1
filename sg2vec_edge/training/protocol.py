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

Before any work, the clips the model cannot use are named (or skipped, when asked);
during the run other libraries' warnings are kept as the run's own.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import time
import warnings
from collections import Counter
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from .. import __version__
from ..datasets.format import INDEX
from ..errors import DatasetError, UserError
from ..models import registry
from ..models.config import DPM_FRAMES, HISTORY_FRAMES
from ..models.queries import windows
from ..scenegraph.padding import pad_graph
from ..util.files import cannot, check_writable, create_folder, file_sha256, write_all
from ..util.versions import installed, library_versions, source_commit
from ..util.workers import Workers, per_process, run_tasks
from .baselines import baselines
from .metrics import ClipPredictions, clip_metrics, frame_metrics, scored

DEFAULT_VALIDATION = 0.15  # the share of the training clips that chooses the epoch


@dataclass(frozen=True)
class Settings:
    model: str
    mode: str = "full"
    folds: int = 5
    seed: int = 0
    # None: the model's default (its registry entry's ``training``)
    epochs: int | None = None
    patience: int | None = None
    batch: int | None = None  # clips (sg2vec) or windows (dpm) per step
    validation_share: float = DEFAULT_VALIDATION
    weight_decay: float | None = None
    windows_per_clip: int = 3
    threads: int | None = None
    skip_unusable: bool = False  # train on the clips the model can use, skipping the others
    learning_rate: float | None = None  # None: the paper's (the registry entry's)

    def resolved(self) -> Settings:
        defaults = registry.get(self.model).training
        given = {
            k: getattr(self, k) for k in ("epochs", "patience", "batch", "threads", "learning_rate", "weight_decay")
        }
        return Settings(**{**asdict(self), **{k: getattr(defaults, k) if v is None else v for k, v in given.items()}})


# ---- sg2vec -------------------------------------------------------------------------


def _clip_tensors(clip, num_relations: int):
    """A clip's frames padded to its largest graph: x [T, N, F], mask [T, N], adjacency [T, R, N, N]."""
    import torch

    nodes = max(g.num_nodes for g in clip.graphs)
    padded = [pad_graph(g, nodes, num_relations) for g in clip.graphs]
    return tuple(
        torch.from_numpy(np.concatenate([getattr(p, k) for p in padded]))
        for k in ("node_features", "node_mask", "adjacency")
    )


def _batch(items):
    """Clips of different lengths and sizes as one batch: [B, T, N, ...] and the time
    mask [B, T]. Time steps past a clip's end hold a one-node graph, so no frame is
    empty; their outputs are masked out."""
    import torch

    steps = max(x.shape[0] for x, _, _ in items)
    nodes = max(x.shape[1] for x, _, _ in items)
    batch, features, relations = len(items), items[0][0].shape[2], items[0][2].shape[1]
    x = torch.zeros(batch, steps, nodes, features)
    mask = torch.zeros(batch, steps, nodes)
    mask[:, :, 0] = 1.0
    adjacency = torch.zeros(batch, steps, relations, nodes, nodes)
    valid = torch.zeros(batch, steps, dtype=torch.bool)
    for b, (cx, cm, ca) in enumerate(items):
        t, n = cx.shape[:2]
        x[b, :t, :n], mask[b, :t, :n], adjacency[b, :t, :, :n, :n] = cx, cm, ca
        valid[b, :t] = True
    return x, mask, adjacency, valid


def sg2vec_log_probs(model, x, mask, adjacency, mode: str):
    """log_probs [B, T, 2] of every frame of a batch of clips."""
    import torch

    batch, steps, nodes = mask.shape
    embedded = model.embed(
        x.reshape(batch * steps, nodes, -1), mask.reshape(batch * steps, nodes), adjacency.flatten(0, 1)
    ).reshape(batch, steps, -1)
    state = model.config.lstm_dim
    if mode == "full":
        h = c = embedded.new_zeros(batch, state)
        outputs = []
        for t in range(steps):
            log_probs, h, c = model.step(embedded[:, t], h, c)
            outputs.append(log_probs)
        return torch.stack(outputs, dim=1)
    # 5-frames: for every frame t at once, a fresh pass over frames t-4 .. t (fewer at a clip's start).
    h = c = embedded.new_zeros(batch * steps, state)
    times = torch.arange(steps)
    for offset in range(1 - HISTORY_FRAMES, 1):
        source = (times + offset).clamp(min=0)
        log_probs, h_next, c_next = model.step(embedded[:, source].reshape(batch * steps, -1), h, c)
        take = (times + offset >= 0).repeat(batch).unsqueeze(1)
        h, c = torch.where(take, h_next, h), torch.where(take, c_next, c)
    return log_probs.reshape(batch, steps, 2)


class _StreamTask:
    """A graph stream (sg2vec): whole clips per step, through the exported module's
    own embedding and LSTM step."""

    def __init__(self, dataset, settings: Settings):
        entry = registry.get(settings.model)
        self.config = self.config_for(dataset, settings)
        self.new_model = lambda: entry.new(self.config)
        self.tensors = [_clip_tensors(c, self.config.num_relations) for c in dataset.clips]
        self.settings = settings

    @staticmethod
    def config_for(dataset, settings: Settings):
        """The model's shape for the dataset's vocabulary."""
        return registry.get(settings.model).config(
            num_features=len(dataset.vocabulary["node_types"]) + len(dataset.vocabulary["extra_features"]),
            num_relations=len(dataset.vocabulary["relations"]),
        )

    def frame_labels(self, clips, indices) -> np.ndarray:
        return np.concatenate([np.full(clips[i].length, clips[i].label) for i in indices])

    def epoch(self, model, optimizer, clips, indices, weights, rng):
        import torch

        model.train()
        order = rng.permutation(indices)
        for start in range(0, len(order), self.settings.batch):
            chosen = order[start : start + self.settings.batch]
            x, mask, adjacency, valid = _batch([self.tensors[i] for i in chosen])
            labels = torch.tensor([clips[i].label for i in chosen]).unsqueeze(1).expand_as(valid)
            log_probs = sg2vec_log_probs(model, x, mask, adjacency, self.settings.mode)
            loss = torch.nn.functional.nll_loss(log_probs[valid], labels[valid], weight=weights)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()

    validation_stride = 1

    def predict(self, model, clips, indices, stride: int = 1) -> list[ClipPredictions]:
        import torch

        model.eval()
        predictions = []
        with torch.no_grad():
            for start in range(0, len(indices), 32):
                chosen = indices[start : start + 32]
                x, mask, adjacency, valid = _batch([self.tensors[i] for i in chosen])
                p = sg2vec_log_probs(model, x, mask, adjacency, self.settings.mode)[..., 1].exp()
                for b, i in enumerate(chosen):
                    frames = p[b, valid[b]].double().numpy()
                    predictions.append(
                        ClipPredictions(
                            clips[i].label, clips[i].impact_frame, scored(frames, np.arange(len(frames)), clips[i].name)
                        )
                    )
        return predictions


# ---- DPM ----------------------------------------------------------------------------


class _WindowTask:
    """Frame windows (DPM): windows drawn at random from each clip per step."""

    def __init__(self, dataset, settings: Settings):
        entry = registry.get(settings.model)
        self.config = None
        self.new_model = lambda: entry.new(None)
        self.settings = settings

    @staticmethod
    def config_for(dataset, settings: Settings):
        return None  # DPM's shape is fixed

    def frame_labels(self, clips, indices) -> np.ndarray:
        return np.concatenate([np.full(clips[i].length - DPM_FRAMES + 1, clips[i].label) for i in indices])

    def epoch(self, model, optimizer, clips, indices, weights, rng):
        import torch

        model.train()
        drawn = [
            (i, int(end))
            for i in indices
            for end in rng.choice(
                np.arange(DPM_FRAMES - 1, clips[i].length),
                size=min(self.settings.windows_per_clip, clips[i].length - DPM_FRAMES + 1),
                replace=False,
            )
        ]
        order = rng.permutation(len(drawn))
        for start in range(0, len(order), self.settings.batch):
            chosen = [drawn[k] for k in order[start : start + self.settings.batch]]
            if len(chosen) < 2:
                continue  # BatchNorm needs two samples
            frames = torch.from_numpy(np.concatenate([windows(clips[i].images, [end]) for i, end in chosen]))
            labels = torch.tensor([clips[i].label for i, _ in chosen])
            log_probs = torch.log_softmax(model.scores(frames), dim=-1)
            loss = torch.nn.functional.nll_loss(log_probs, labels, weight=weights)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()

    # Validation scores every third window: a pass over all of them costs half an epoch.
    validation_stride = 3

    def predict(self, model, clips, indices, stride: int = 1) -> list[ClipPredictions]:
        import torch

        model.eval()
        predictions = []
        with torch.no_grad():
            for i in indices:
                clip = clips[i]
                p = np.full(clip.length, np.nan)
                ends = np.arange(DPM_FRAMES - 1, clip.length, stride)
                for start in range(0, len(ends), 64):
                    chunk = ends[start : start + 64]
                    chunk_p = model(torch.from_numpy(windows(clip.images, chunk)))[:, 1].double().numpy()
                    p[chunk] = scored(chunk_p, chunk, clip.name)
                predictions.append(ClipPredictions(clip.label, clip.impact_frame, p))
        return predictions


# How each kind of query trains, by what of a clip it reads.
_TASKS = {"graphs": _StreamTask, "images": _WindowTask}


# ---- the clips a model can use, and other libraries' words ---------------------------
#
# A clip without what the model reads (sg2vec's scene graphs, DPM's frames), or shorter
# than one of its queries (DPM's 5-frame window), is refused before any work with the
# others named, or skipped when the user asks (``--skip-unusable``), the skip recorded
# with the results. Other libraries' warnings during a run (scikit-learn on a split of
# one class, torch) are caught instead of printed between the run's lines, so that
# stderr ends with the one-line error when there is one, and kept as the run's own when
# it succeeds. ``evaluation`` uses both.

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


# Installed packages whose import name is not the one a user knows them by.
KNOWN_AS = {"sklearn": "scikit-learn"}
# What Python's default filters hide from a program's user: notes for developers.
DEVELOPERS_WARNINGS = (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning)


def _source(filename: str) -> str:
    """The package a warning came from: the folder under site-packages, else the file."""
    parts = Path(filename).parts
    for marker in ("site-packages", "dist-packages"):
        if marker in parts[:-1]:
            name = parts[parts.index(marker) + 1]
            return KNOWN_AS.get(name, name)
    return Path(filename).stem


@contextlib.contextmanager
def recorded_warnings():
    """The warnings raised inside (those for developers aside), caught, not printed;
    the list yielded gets one line per distinct warning when the block ends without an
    error (after one they are dropped: the error is what the user needs)."""
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")  # each one counted, not only the first of its line
        for category in DEVELOPERS_WARNINGS:
            warnings.filterwarnings("ignore", category=category)
        yield notes
    counts = Counter(
        (_source(w.filename), w.category.__name__, (str(w.message).strip().splitlines() or [""])[0]) for w in caught
    )
    notes.extend(
        f"{source}: {category}: {message}" + (f" ({count} times)" if count > 1 else "")
        for (source, category, message), count in counts.items()
    )


# ---- the protocol -------------------------------------------------------------------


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
    frame_labels = task.frame_labels(clips, fit_idx)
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
            task.epoch(model, optimizer, clips, fit_idx, weights, rng)
            validation = task.predict(model, clips, val_idx, task.validation_stride)
            scores = frame_metrics(validation)
            loss = _loss(validation, class_weights)
            history.append({"epoch": epoch, "validation_loss": loss, **scores})
            auc = -1.0 if scores["roc_auc"] is None else scores["roc_auc"]
            if best_auc is None or auc > best_auc:
                best, best_auc, best_epoch = copy.deepcopy(model.state_dict()), auc, epoch
            bar.set_postfix(val_loss=f"{loss:.3f}", val_auc=_text(scores["roc_auc"]), best=best_epoch)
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


def train(dataset, settings: Settings, progress=print, workers: Workers = Workers()) -> tuple[dict, dict]:
    """Cross-validate, then train on all clips the model can use, the folds and the
    final fit run by ``workers``: (state_dict, metrics)."""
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
        state_dict, metrics = _cross_validate(dataset, settings, positions, progress, workers)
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


def _task_for(shared):
    """The model's training task for ``shared`` = (dataset, settings, bars)."""
    dataset, settings, _ = shared
    return _TASKS[registry.get(settings.model).queries.part](dataset, settings)


def _run_job(shared, job: _Job):
    """A job as a worker runs it: (the test fold's predictions, or the final model's
    state_dict; what its training did; the warnings it raised)."""
    import torch

    dataset, settings, bars = shared
    torch.set_num_threads(settings.threads)
    with recorded_warnings() as notes:
        task = per_process(shared, _task_for)  # sg2vec's padded tensors take seconds
        final = job.fold is None
        describe = "all clips" if final else f"fold {job.fold + 1}/{settings.folds}"
        seed = settings.seed + (settings.folds if final else job.fold)
        model, fit = _fit(task, dataset.clips, job.fit, settings, seed, describe, bars)
        result = model.state_dict() if final else task.predict(model, dataset.clips, job.test)
    return result, fit, notes


def _cross_validate(dataset, settings: Settings, positions: list[int], progress, workers: Workers) -> tuple[dict, dict]:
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
        if jobs[index].fold is not None:
            metrics = format_metrics(clip_metrics(predictions, dataset.fps))
            progress(f"fold {index + 1}/{settings.folds}: {metrics} (epoch {fit['best_epoch']} of {fit['epochs_run']})")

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
    config = _TASKS[registry.get(settings.model).queries.part].config_for(dataset, settings)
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


def _text(value) -> str:
    return "n/a" if value is None else f"{value:.4f}"


def format_metrics(metrics: dict) -> str:
    """One line of ``metrics.clip_metrics``."""
    atp = metrics["time_of_prediction"]
    return f"accuracy {metrics['accuracy']:.4f}, ROC AUC {_text(metrics['roc_auc'])}, MCC {metrics['mcc']:.4f}" + (
        f", ATP {atp['atp_frames']:.2f} of {atp['mean_clip_frames']:.1f} frames ({atp['atp_ratio']:.4f})" if atp else ""
    )


def format_final_fit(final: dict) -> str:
    """What the final fit's validation chose (``metrics["final"]``), in a few words."""
    best = final["history"][final["best_epoch"] - 1]["roc_auc"]
    return (
        f"validation frame AUC {_text(best)} at epoch {final['best_epoch']} of {final['epochs_run']} "
        f"({final['validation_clips']} validation clips, {final['validation_collision_clips']} of them collisions)"
    )


def format_anticipation(metrics: dict, rules: dict | None) -> list[str]:
    """Lines of the AUCs a model is read by (over frames, over clips by the last frame
    and by the highest score, and k seconds before each clip's end), the
    zero-parameter rules' beside them."""
    level = metrics["clip_level"]

    def line(name: str, frame, last, highest, horizons) -> str:
        ahead = ", ".join(f"{h['seconds_before_end']:g} s {_text(h['roc_auc'])}" for h in horizons)
        return (
            f"{name}: frame AUC {_text(frame)}, clip AUC {_text(last)} (last frame) {_text(highest)} (highest); "
            f"clip AUC before the end: {ahead}"
        )

    lines = [
        line("  model", metrics["roc_auc"], level["roc_auc_last_frame"], level["roc_auc_max"], metrics["by_horizon"])
    ]
    for rule, scores in (rules or {}).items():
        lines.append(
            line(
                f"  rule {rule}",
                scores["frame_roc_auc"],
                scores["clip_roc_auc_last_frame"],
                scores["clip_roc_auc_max"],
                scores["by_horizon"],
            )
        )
    return lines


# How ``format_intervals`` names the bootstrap's figures.
FIGURE_NAMES = {
    "frame_roc_auc": "frame AUC",
    "clip_roc_auc_last_frame": "clip AUC (last frame)",
    "clip_roc_auc_max": "clip AUC (highest)",
    "atp_ratio": "ATP ratio",
}


def _figure_name(key: str) -> str:
    if key in FIGURE_NAMES:
        return FIGURE_NAMES[key]
    return "clip AUC " + key.removeprefix("clip_roc_auc_").replace("_s_before_end", " s before the end")


def format_intervals(bootstrap: dict, names: dict) -> list[str]:
    """Lines of a ``bootstrap.intervals`` result: each run's figures with their
    intervals, then each paired difference; ``names`` says what "model" and
    "against" are."""

    def named(run: str) -> str:
        return names.get(run) or run

    def figures(values: dict) -> str:
        return "; ".join(
            f"{_figure_name(k)} {v['value']:.3f} [{v['interval'][0]:.3f}, {v['interval'][1]:.3f}]"
            for k, v in values.items()
            if v["value"] is not None
        )

    level = f"{bootstrap['level']:.0%}"
    lines = [f"{level} intervals over {bootstrap['draws']} draws of the {bootstrap['resampled']}:"]
    lines += [f"  {named(run)}: {figures(values)}" for run, values in bootstrap["intervals"].items()]
    for pair, values in bootstrap["differences"].items():
        a, b = pair.split(" - ")
        lines.append(f"  {named(a)} minus {named(b)}, paired: {figures(values)}")
    return lines


def command_line(settings: Settings, data: Path, out: Path) -> str:
    """The ``train`` command of a run as the metrics file records it: the options given
    (``settings`` before defaults are resolved), its folders by name only, so that the
    record holds no path of the machine that trained."""
    options = {
        "model": settings.model,
        "data": Path(data).resolve().name,
        "mode": settings.mode,
        "folds": settings.folds,
        "seed": settings.seed,
        "epochs": settings.epochs,
        "patience": settings.patience,
        "windows-per-clip": settings.windows_per_clip,
        "threads": settings.threads,
        "learning-rate": settings.learning_rate,
        "weight-decay": settings.weight_decay,
        # Named only where it is not the default, so that the records of earlier runs keep their command.
        "validation-share": settings.validation_share if settings.validation_share != DEFAULT_VALIDATION else None,
        "out": Path(out).resolve().name,
    }
    flags = " --skip-unusable" if settings.skip_unusable else ""
    return "sg2vec-edge train " + " ".join(f"--{k} {v}" for k, v in options.items() if v is not None) + flags


def run_files(out: Path, model: str) -> tuple[Path, Path]:
    """The checkpoint and the metrics file a run writes into ``out``."""
    return out / f"{model}.pt", out / f"{model}-metrics.json"


def _renamed(temporary: str, path: Path) -> Path:
    try:
        os.replace(temporary, path)
    except OSError as exc:
        raise cannot("write", path, exc) from exc
    return path


def write_run(dataset, settings: Settings, out: Path, progress=print, workers: Workers = Workers()) -> dict:
    """Train, then write ``MODEL.pt`` (a state_dict in this project's layout) and
    ``MODEL-metrics.json`` into ``out``, both or neither; the metrics returned."""
    import torch

    files = run_files(out, settings.model)
    for path in files:
        if path.exists():
            raise UserError(f"{path} already exists: choose another --out, or remove it first")
    check_writable(out, "--out")
    made_by = {"version": __version__, "commit": source_commit()}  # before training: the code that trains
    state_dict, metrics = train(dataset, settings, progress, workers)
    metrics = {
        "schema": "sg2vec-edge.training/1",
        "command": command_line(settings, dataset.folder, out),
        "model": settings.model,
        "mode": settings.mode,
        "dataset": {
            "folder": Path(dataset.folder).resolve().name,
            "index_sha256": file_sha256(dataset.folder / INDEX),
            "clips": len(dataset.clips),
            "collision_clips": int(dataset.labels.sum()),
            "vocabulary": dataset.vocabulary,
            "provenance": dataset.provenance,
        },
        "versions": {**library_versions(), "scikit-learn": installed("scikit-learn")},
        "sg2vec_edge": made_by,
        **metrics,
    }
    checkpoint = io.BytesIO()
    torch.save(state_dict, checkpoint)
    try:
        created = create_folder(out)
    except OSError as exc:
        raise cannot("create", out, exc) from exc
    write_all(  # both files or neither
        out,
        [checkpoint.getvalue(), json.dumps(metrics, indent=1) + "\n"],
        lambda temporary, number: _renamed(temporary, files[number]),
        created,
        ".run-",
    )
    return metrics
