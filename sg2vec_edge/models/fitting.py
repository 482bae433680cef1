"""How each kind of query is trained (torch's side of ``train``): sg2vec's stream of
scene graphs (its clips padded and batched, trained exactly as it is exported:
``Sg2vec.embed`` and ``Sg2vec.step``, in full-history or 5-frames mode) and DPM's
windows of frames (drawn at random from each training clip per epoch, tested on all of
them). A fitting, made once per dataset, runs an epoch and predicts clips' p(collision)
per frame (NaN where no query ends); each registry entry names its own
(``ModelEntry.fitting``), and ``training.protocol`` runs the protocol over it."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..scenegraph.padding import pad_graph
from .config import DPM_FRAMES, HISTORY_FRAMES
from .queries import scored, windows


class FitSettings(Protocol):
    """What a fitting reads of ``train``'s settings."""

    mode: str  # sg2vec: "full" or "5-frames"
    batch: int  # clips (sg2vec) or windows (DPM) per step
    windows_per_clip: int  # DPM: windows drawn from each clip per epoch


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


def _descend(optimizer, loss) -> None:
    """One step of ``optimizer`` down ``loss``'s gradient."""
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()


class StreamFitting:
    """A graph stream (sg2vec): whole clips per step, through the exported module's
    own embedding and LSTM step."""

    validation_stride = 1

    def __init__(self, clips, config, settings: FitSettings):
        self.tensors = [_clip_tensors(c, config.num_relations) for c in clips]
        self.settings = settings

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
            _descend(optimizer, torch.nn.functional.nll_loss(log_probs[valid], labels[valid], weight=weights))

    def predict(self, model, clips, indices, stride: int = 1) -> list[np.ndarray]:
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
                    predictions.append(scored(frames, np.arange(len(frames)), clips[i].name))
        return predictions


# ---- DPM ----------------------------------------------------------------------------


class WindowFitting:
    """Frame windows (DPM): windows drawn at random from each clip per step."""

    # Validation scores every third window: a pass over all of them costs half an epoch.
    validation_stride = 3

    def __init__(self, clips, config, settings: FitSettings):
        self.settings = settings  # DPM's shape is fixed: no config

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
            _descend(optimizer, torch.nn.functional.nll_loss(log_probs, labels, weight=weights))

    def predict(self, model, clips, indices, stride: int = 1) -> list[np.ndarray]:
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
                predictions.append(p)
        return predictions
