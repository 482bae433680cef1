"""Weights for the models: a checkpoint mapped onto the dense modules, or seeded
initial weights that are plainly marked untrained.

Checkpoints are ``torch.save(state_dict)`` pickles, loaded with
``weights_only=True``: a pickle that tries to run code is refused, not run.
"""

from __future__ import annotations

import hashlib
import pickle
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from .artifacts import file_sha256
from .errors import CheckpointError, first_line
from .models import DPM, Sg2vec, Sg2vecConfig

DEFAULT_SEED = 0

# Modules the public sg2vec code builds but never calls (an attention block and a
# second LSTM): dropped with a notice.
_SG2VEC_UNUSED = ("attn.", "lstm_decoder.")
# Prefixes of the public DPM code when its camera list is a ModuleList.
_DPM_PUBLIC_PREFIXES = ("camera_models.0.",)

_SG2VEC_CONV_BUG = (
    "has no conv.* weights: it comes from AICPS/sg-collision-prediction, whose MR-GCN layers sit in a plain "
    "Python list and are never trained or saved, so no faithful sg2vec can be built from it; retrain with the "
    "layers in an nn.ModuleList (as roadscene2vec fixed in its issue #10) and export that checkpoint"
)
_DPM_CELL_BUG = (
    "has no ConvLSTM weights: it comes from the public DPM code, whose camera pipeline sits in a plain Python "
    "list and is never trained or saved, so no faithful DPM can be built from it; retrain with the ConvLSTM "
    "stack registered as a module and export that checkpoint"
)


@dataclass(frozen=True)
class Weights:
    """A model's state_dict plus where it came from (recorded in the manifest)."""

    model: str
    state_dict: dict
    source: dict
    sg2vec_config: Sg2vecConfig | None = None
    notices: tuple[str, ...] = field(default=())

    def build(self):
        config = self.sg2vec_config.as_dict() if self.sg2vec_config else None
        return build_model(self.model, config, self.state_dict)


def build_model(model: str, sg2vec_config: dict | None, state_dict: dict):
    """The model in eval mode with ``state_dict`` loaded exactly (strict)."""
    module = Sg2vec(Sg2vecConfig(**sg2vec_config)) if model == "sg2vec" else DPM()
    module.load_state_dict(state_dict, strict=True)
    return module.eval()


def _bundled_files(model: str):
    from importlib.resources import files

    folder = files("sg2vec_edge.data") / "weights"
    return folder / f"{model}.pt", folder / f"{model}-metrics.json"


def training_summary(metrics: dict) -> dict:
    """What a manifest says of how weights were trained: the data and its simulator,
    the seeds, the commit, and the cross-validated metrics (from a metrics file of
    ``sg2vec-edge train``)."""
    provenance = metrics["dataset"]["provenance"]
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
    import io
    import json

    import torch

    checkpoint, metrics_file = _bundled_files(model)
    data = checkpoint.read_bytes()
    state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    metrics = json.loads(metrics_file.read_text())
    config = Sg2vecConfig(**metrics["sg2vec_config"]) if model == "sg2vec" else None
    source = {
        "kind": "bundled",
        "file": f"sg2vec_edge/data/weights/{model}.pt",
        "sha256": hashlib.sha256(data).hexdigest(),
        "description": "trained by sg2vec-edge train on simulated highway-env lane-change clips "
        "(not the paper's CARLA clips)",
        "training": training_summary(metrics),
    }
    return Weights(model, state, source, config)


def default_weights(model: str, sg2vec_config: Sg2vecConfig | None = None, seed: int = DEFAULT_SEED) -> Weights:
    import torch

    config = (sg2vec_config or Sg2vecConfig()) if model == "sg2vec" else None
    torch.manual_seed(seed)
    module = Sg2vec(config) if config else DPM()
    source = {
        "kind": "untrained",
        "seed": seed,
        "description": f"UNTRAINED: PyTorch's default initialisation after torch.manual_seed({seed}); "
        "its predictions mean nothing. Leave out --untrained for the bundled trained weights.",
    }
    return Weights(model, module.state_dict(), source, config)


def _read(path: Path) -> dict:
    import torch

    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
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


def _match(state: dict, expected: dict, path: Path) -> None:
    """Refuse a checkpoint unless keys and shapes match exactly; list every mismatch."""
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


def _source(path: Path, layout: str) -> dict:
    return {"kind": "checkpoint", "path": str(path), "sha256": file_sha256(path), "layout": layout}


def _check_model(path: Path, state: dict, expected: dict, model: str) -> None:
    """Refuse a state_dict that shares no module with ``model`` (another model's, or
    none at all), before any message blames a known bug of the public code."""
    modules = sorted({k.split(".")[0] for k in expected})
    if not any(k.split(".")[0] in modules for k in state):
        raise CheckpointError(
            f"{path} holds none of {model}'s weights ({', '.join(m + '.*' for m in modules)}): "
            f"give a {model} checkpoint, or the --model it is for"
        )


def load_sg2vec(path: Path, pooling_ratio: float) -> Weights:
    state = _read(path)
    notices = []
    unused = sorted(k for k in state if k.startswith(_SG2VEC_UNUSED))
    if unused:
        notices.append(
            f"ignored {len(unused)} tensors of modules the public sg2vec code never uses (attn, lstm_decoder)"
        )
    state = {k: v for k, v in state.items() if k not in unused}
    _check_model(path, state, Sg2vec(Sg2vecConfig()).state_dict(), "sg2vec")
    if not any(k.startswith("conv.") for k in state):
        raise CheckpointError(f"{path} {_SG2VEC_CONV_BUG}")
    if "conv.0.weight" not in state or state["conv.0.weight"].dim() != 3:
        raise CheckpointError(f"{path} has no conv.0.weight of shape [R, F, 64]; is it an sg2vec checkpoint?")
    num_relations, num_features = state["conv.0.weight"].shape[:2]
    config = Sg2vecConfig(num_features=int(num_features), num_relations=int(num_relations), pooling_ratio=pooling_ratio)
    _match(state, Sg2vec(config).state_dict(), path)
    layout = "pyg (public sg2vec code)" if unused else "sg2vec-edge (same names as the public PyG code)"
    return Weights("sg2vec", state, _source(path, layout), config, tuple(notices))


def load_dpm(path: Path) -> Weights:
    state = _read(path)
    public = any(k.startswith(_DPM_PUBLIC_PREFIXES) for k in state)
    mapped = {}
    for key, value in state.items():
        for prefix in _DPM_PUBLIC_PREFIXES:
            key = key.removeprefix(prefix)
        mapped[key.replace(".cell_list.0.", ".")] = value
    expected = DPM().state_dict()
    _check_model(path, mapped, expected, "dpm")
    if not any(k.startswith("convlstm") for k in mapped):
        raise CheckpointError(f"{path} {_DPM_CELL_BUG}")
    _match(mapped, expected, path)
    layout = "public DPM code (camera_models.0.*)" if public else "sg2vec-edge"
    return Weights("dpm", mapped, _source(path, layout))


def load_checkpoint(path: str | Path, model: str, pooling_ratio: float = Sg2vecConfig.pooling_ratio) -> Weights:
    path = Path(path)
    return load_sg2vec(path, pooling_ratio) if model == "sg2vec" else load_dpm(path)
