"""The files a training run writes: ``MODEL.pt`` (a state_dict in this project's
layout) and ``MODEL-metrics.json`` (what ran, on what, and its metrics), both or
neither."""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

from .. import __version__
from ..datasets.format import INDEX
from ..errors import UserError
from ..util.files import cannot, check_writable, create_folder, file_sha256, write_all
from ..util.versions import installed, library_versions, source_commit
from ..util.workers import Workers
from .protocol import FoldDone, Settings, train


def run_files(out: Path, model: str) -> tuple[Path, Path]:
    """The checkpoint and the metrics file a run writes into ``out``."""
    return out / f"{model}.pt", out / f"{model}-metrics.json"


def _renamed(temporary: str, path: Path) -> Path:
    try:
        os.replace(temporary, path)
    except OSError as exc:
        raise cannot("write", path, exc) from exc
    return path


def write_run(
    dataset,
    settings: Settings,
    out: Path,
    command: str,
    progress=print,
    workers: Workers = Workers(),
    fold_done: FoldDone | None = None,
) -> dict:
    """Train, then write ``MODEL.pt`` (a state_dict in this project's layout) and
    ``MODEL-metrics.json`` into ``out``, both or neither; the metrics returned.
    ``command``: the command line the record says ran, as its caller gives it."""
    import torch

    files = run_files(out, settings.model)
    for path in files:
        if path.exists():
            raise UserError(f"{path} already exists: choose another --out, or remove it first")
    check_writable(out, "--out")
    made_by = {"version": __version__, "commit": source_commit()}  # before training: the code that trains
    state_dict, metrics = train(dataset, settings, progress, workers, fold_done)
    metrics = {
        "schema": "sg2vec-edge.training/1",
        "command": command,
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
        [checkpoint.getvalue(), json.dumps(metrics, indent=1, allow_nan=False) + "\n"],
        lambda temporary, number: _renamed(temporary, files[number]),
        created,
        ".run-",
    )
    return metrics
