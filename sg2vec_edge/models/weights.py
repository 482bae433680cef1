"""Weights for the models: a checkpoint mapped onto the dense modules, or seeded
initial weights that are plainly marked untrained.

Checkpoints are ``torch.save(state_dict)`` pickles, loaded with
``weights_only=True``: a pickle that tries to run code is refused, not run.
"""

from __future__ import annotations

import hashlib
import io
import json
import pickle
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from ..data import bundled
from ..errors import CheckpointError, UserError, first_line
from ..scenegraph.extraction import DEPARTURES, METRIC_DEPARTURE, Rules, paper_text_departures
from ..util.files import file_sha256, path_kind
from . import registry
from .config import Sg2vecConfig

DEFAULT_SEED = 0


@dataclass(frozen=True)
class Weights:
    """A model's state_dict plus where it came from (recorded in the manifest)."""

    model: str
    state_dict: dict
    source: dict
    config: Sg2vecConfig | None = None  # None for a model without one (DPM)
    notices: tuple[str, ...] = field(default=())

    def build(self):
        """The module in eval mode with these weights loaded exactly."""
        config = self.config.as_dict() if self.config else None
        return registry.get(self.model).build(config, self.state_dict)


def _bundled_files(model: str):
    folder = bundled("weights")
    return folder / f"{model}.pt", folder / f"{model}-metrics.json", folder / f"{model}-held-out.json"


def held_out_summary(evaluation: dict) -> dict:
    """What a manifest says of the shipped weights on clips training never saw (an
    ``sg2vec-edge evaluate`` result)."""
    metrics = evaluation["metrics"]
    return {
        "clips": evaluation["clips"],
        "simulation_seed": evaluation["seed"],
        "horizon_frames": evaluation["horizon_frames"],
        "horizon_s": evaluation.get("horizon_s"),
        "frame_roc_auc": metrics["roc_auc"],
        "clip_level": metrics["clip_level"],
        "by_horizon": metrics["by_horizon"],
        "baselines": evaluation["baselines"],
        # The model's own intervals and its paired difference from the file it was scored against, if any.
        "intervals": _own_intervals(evaluation),
    }


def _own_intervals(evaluation: dict) -> dict | None:
    bootstrap = evaluation.get("bootstrap")
    if not bootstrap:
        return None
    against = (evaluation.get("against") or {}).get("model")
    return {
        "draws": bootstrap["draws"],
        "level": bootstrap["level"],
        "figures": bootstrap["intervals"]["model"],
        "minus": {against: bootstrap["differences"]["model - against"]} if against else {},
    }


def training_summary(metrics: dict) -> dict:
    """What a manifest says of how weights were trained: the data and its simulator,
    the seeds, the commit, and the cross-validated metrics (from a metrics file of
    ``sg2vec-edge train``)."""
    provenance = metrics["dataset"]["provenance"]
    rules = Rules.from_dict(provenance.get("scene_graph_rules"))
    return {
        "command": metrics.get("command"),
        "mode": metrics["mode"],
        "settings": metrics["settings"],
        "data": {
            "clips": metrics["dataset"]["clips"],
            "collision_clips": metrics["dataset"]["collision_clips"],
            "index_sha256": metrics["dataset"]["index_sha256"],
            "source": provenance.get("source"),
            "simulator": provenance.get("simulator"),
            "simulation_seed": provenance.get("seed"),
            "horizon_s": provenance.get("horizon_s"),
            "scene_graphs": provenance.get("scene_graphs"),
            # The rules' unit, range and view; a dataset that records none was made by the paper's text.
            "scene_graph_rules": rules.as_dict(),
            "view": provenance.get("view"),
            "lane_change_time_constant_s": provenance.get("lane_change_time_constant_s"),
            "departures_from_public_code": [
                *provenance.get("departures_from_public_code", ()),
                *DEPARTURES,
                *([METRIC_DEPARTURE] if rules.unit == "m" else []),
            ],
            "departures_from_paper_text": paper_text_departures(rules),
        },
        "training_seed": metrics["settings"]["seed"],
        "sg2vec_edge": metrics["sg2vec_edge"],
        "versions": metrics["versions"],
        "cross_validation": {
            "folds": metrics["settings"]["folds"],
            "pooled": metrics["pooled"],
            "fold_mean": metrics["fold_mean"],
        },
        "final_best_epoch": metrics["final"]["best_epoch"],
    }


def bundled_weights(model: str) -> Weights:
    """The weights shipped in the package, trained by ``sg2vec-edge train`` on
    simulated highway-env clips; the manifest says how."""
    import torch

    checkpoint, metrics_file, held_out_file = _bundled_files(model)
    data = checkpoint.read_bytes()
    state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    metrics = json.loads(metrics_file.read_text())
    # None only while the weights' own evaluation is being made, from an export of them.
    held_out = held_out_summary(json.loads(held_out_file.read_text())) if held_out_file.is_file() else None
    at_impact = held_out_file.with_name(f"{model}-held-out-h0.json")  # clips that end at the impact
    held_out_h0 = held_out_summary(json.loads(at_impact.read_text())) if at_impact.is_file() else None
    config = registry.get(model).config(metrics["sg2vec_config"])
    source = {
        "kind": "bundled",
        "file": f"sg2vec_edge/data/weights/{model}.pt",
        "sha256": hashlib.sha256(data).hexdigest(),
        "description": "trained by sg2vec-edge train on simulated highway-env lane-change clips "
        "(not the paper's CARLA clips)",
        "training": {**training_summary(metrics), "held_out": held_out, "held_out_horizon_0": held_out_h0},
    }
    return Weights(model, state, source, config)


def default_weights(model: str, config=None, seed: int = DEFAULT_SEED) -> Weights:
    """PyTorch's initialisation after ``torch.manual_seed(seed)``, plainly marked
    untrained; ``config`` the model's (its default if None; a model without one
    takes none)."""
    import torch

    entry = registry.get(model)
    config = entry.config() if config is None or entry.config_class is None else config
    torch.manual_seed(seed)
    module = entry.new(config)
    source = {
        "kind": "untrained",
        "seed": seed,
        "description": f"UNTRAINED: PyTorch's default initialisation after torch.manual_seed({seed}); "
        "its predictions mean nothing. Leave out --untrained for the bundled trained weights.",
    }
    return Weights(model, module.state_dict(), source, config)


def _read(path: Path) -> dict:
    import torch

    kind = path_kind(path, "--checkpoint")
    if kind != "file":
        raise CheckpointError(
            f"checkpoint {path} "
            + ("does not exist" if kind == "missing" else "is not a file: give a torch.save() file")
        )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # pickle-protocol chatter; the outcome is reported below
            loaded = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        detail = str(exc).partition("WeightsUnpickler error:")[2]
        reason = detail.strip().splitlines()[0].split(" was not an allowed global")[0] if detail.strip() else "?"
        raise CheckpointError(
            f"refused to load {path}: the weights-only loader met something other than tensors ({reason[:120]}), "
            "so it is no torch.save() file or it holds pickled objects that could run code; "
            "save a plain state_dict with torch.save(model.state_dict(), path)"
        ) from exc
    except Exception as exc:  # noqa: BLE001 - on a foreign file torch.load raises IndexError, KeyError, ...
        raise CheckpointError(f"cannot read {path} as a torch.save() file: {first_line(exc)}") from exc
    if not isinstance(loaded, dict) or not all(isinstance(k, str) for k in loaded):
        raise CheckpointError(f"{path} holds a {type(loaded).__name__}, not a state_dict (a dict of tensors)")
    if not all(isinstance(v, torch.Tensor) for v in loaded.values()):
        raise CheckpointError(f"{path} is a dict but not a state_dict: some values are not tensors")
    broken = sorted(k for k, v in loaded.items() if v.is_floating_point() and not torch.isfinite(v).all())
    if broken:
        raise CheckpointError(
            f"{path} holds NaN or infinite values in {', '.join(broken)}: a diverged or corrupted training run; "
            "export a checkpoint from before it diverged"
        )
    return loaded


# Trained layers hold values of order 1; far past it, float32 arithmetic overflows to
# NaN in a few layers, and the NaN would be blamed on the inputs.
MAX_WEIGHT = 1e10


def _match(state: dict, expected: dict, path: Path) -> None:
    """Refuse a checkpoint unless keys, shapes and types match exactly (every mismatch
    listed) and its values are ones a trained layer holds."""
    problems = []
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing:
        problems.append("missing " + ", ".join(missing))
    if unexpected:
        problems.append("unexpected " + ", ".join(unexpected))
    for key in sorted(set(state) & set(expected)):
        if tuple(state[key].shape) != tuple(expected[key].shape):
            problems.append(f"{key} is {list(state[key].shape)}, expected {list(expected[key].shape)}")
    if problems:
        raise CheckpointError(f"{path} does not fit the model: " + "; ".join(problems))
    # Each tensor as the model holds it: an integer, complex or double checkpoint cast on
    # loading would export other weights than it holds (int64 ones truncated, complex ones
    # halved) with no sign but agreement figures that read as an export fault.
    other = sorted(f"{key} ({str(state[key].dtype).removeprefix('torch.')})" for key in expected
                   if state[key].dtype != expected[key].dtype)  # fmt: skip
    if other:
        wanted = ", ".join(sorted({str(v.dtype).removeprefix("torch.") for v in expected.values()}))
        raise CheckpointError(
            f"{path} holds {', '.join(other[:3])}{' ...' if len(other) > 3 else ''}, not the model's own types "
            f"({wanted}): save the state_dict of the model as trained"
        )
    huge = sorted(
        k for k in expected if state[k].is_floating_point() and state[k].numel() and state[k].abs().max() > MAX_WEIGHT
    )
    if huge:
        raise CheckpointError(
            f"{path} holds values past {MAX_WEIGHT:g} in {', '.join(huge[:3])}{' ...' if len(huge) > 3 else ''}: no "
            "trained layer does (the bundled weights stay within 1.01); a corrupted or rescaled checkpoint"
        )


def _check_model(path: Path, state: dict, expected: dict, model: str) -> None:
    """Refuse a state_dict that shares no module with ``model`` (another model's, or
    none at all), before any message blames a known bug of the public code."""
    modules = sorted({k.split(".")[0] for k in expected})
    if not any(k.split(".")[0] in modules for k in state):
        raise CheckpointError(
            f"{path} holds none of {model}'s weights ({', '.join(m + '.*' for m in modules)}): "
            f"give a {model} checkpoint, or the --model it is for"
        )


def load_checkpoint(path: str | Path, model: str, pooling_ratio: float | None = None) -> Weights:
    """A checkpoint in this project's layout or the public code's, mapped by the
    model's ``CheckpointLayout``; the manifest records it by file name and sha256."""
    path = Path(path)
    entry = registry.get(model)
    layout = entry.checkpoint
    state = _read(path)
    unused = sorted(k for k in state if layout.unused and k.startswith(layout.unused))
    notices = (layout.unused_notice.format(count=len(unused)),) if unused else ()
    public = bool(unused) or any(layout.prefixes and k.startswith(layout.prefixes) for k in state)
    mapped = {}
    for key, value in state.items():
        if key in unused:
            continue
        for prefix in layout.prefixes:
            key = key.removeprefix(prefix)
        for old, new in layout.renames:
            key = key.replace(old, new)
        mapped[key] = value
    default = entry.new(entry.config()).state_dict()
    _check_model(path, mapped, default, model)
    if not any(k.startswith(layout.trained) for k in mapped):
        raise CheckpointError(f"{path} {layout.bug}")
    ratio = Sg2vecConfig.pooling_ratio if pooling_ratio is None else pooling_ratio
    config = layout.config_from(mapped, path, ratio) if layout.config_from else None
    _match(mapped, entry.new(config).state_dict() if config else default, path)
    source = {
        "kind": "checkpoint",
        "file": path.name,
        "sha256": file_sha256(path),
        "layout": layout.layouts[0] if public else layout.layouts[1],
    }
    return Weights(model, mapped, source, config, notices)


def choose_weights(
    models: tuple[str, ...], pooling_ratio: float | None = None, checkpoint: Path | None = None, untrained: bool = False
) -> tuple[Weights, ...]:
    """The weights ``export`` writes: a checkpoint's (one model), seeded untrained
    ones, or the bundled trained ones (the default). ``pooling_ratio`` None: the
    model's default, the paper's; the bundled weights take only the ratio they were
    trained with."""
    if checkpoint:
        return (load_checkpoint(checkpoint, models[0], pooling_ratio),)
    if untrained:
        overrides = {} if pooling_ratio is None else {"pooling_ratio": pooling_ratio}
        return tuple(default_weights(m, registry.get(m).config(**overrides)) for m in models)
    weights = tuple(bundled_weights(m) for m in models)
    for w in weights:
        if pooling_ratio is not None and w.config is not None and w.config.pooling_ratio != pooling_ratio:
            raise UserError(
                f"the bundled {w.model} was trained with pooling ratio {w.config.pooling_ratio}, not {pooling_ratio}: "
                "leave out --pooling-ratio, or give a --checkpoint trained with it (or --untrained)"
            )
    return weights
