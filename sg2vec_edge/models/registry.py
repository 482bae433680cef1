"""One entry per model, and the lookup every other room asks instead of branching on a
model's name (after optimum's ``TasksManager``): its configuration, how its modules are
built, its export spec, the facts its artifacts carry and their readers use, how its
queries are built (``queries``) and trained (``fitting``), its checkpoints' layout, and its training defaults.

Adding a model means adding an entry here (and its modules). Torch is imported only
when a module is built, so that a board timing exported files can read the registry.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..errors import CheckpointError, UserError, first_line
from ..scenegraph.vocabulary import vocabulary_for
from .config import DPM_FRAMES, DPM_SIZE, Sg2vecConfig
from .fitting import StreamFitting, WindowFitting
from .queries import FrameWindows, GraphStream
from .specs import ModelSpec, dpm_spec, sg2vec_spec


@dataclass(frozen=True)
class TrainingDefaults:
    """What ``train`` uses where the command line says nothing."""

    learning_rate: float  # the paper's, for Adam
    epochs: int
    weight_decay: float  # Adam's L2 penalty
    patience: int  # epochs without a better validation AUC before stopping
    batch: int  # clips (a graph stream) or windows per step
    threads: int  # torch threads


@dataclass(frozen=True)
class CheckpointLayout:
    """How a ``torch.save(state_dict)`` of the public code maps onto this project's
    module, and the public code's known bug that leaves a checkpoint unusable."""

    trained: str  # the prefix of the layers the public code never trains or saves
    bug: str  # why a checkpoint without them cannot be exported faithfully
    layouts: tuple[str, str]  # how the manifest names the public layout, and this project's
    unused: tuple[str, ...] = ()  # modules the public code builds but never calls: dropped with a notice
    unused_notice: str = ""  # {count}: how many tensors were dropped
    prefixes: tuple[str, ...] = ()  # the public code's prefixes, stripped
    renames: tuple[tuple[str, str], ...] = ()  # the public code's key parts, renamed
    # (state_dict, its path, pooling ratio) -> the configuration the tensors' shapes imply
    config_from: Callable[[dict, Path, float], object] | None = None


@dataclass(frozen=True)
class ModelEntry:
    name: str
    label: str  # how tables and messages name it
    queries: GraphStream | FrameWindows
    fitting: type[StreamFitting] | type[WindowFitting]  # how train runs its epochs and predicts clips
    training: TrainingDefaults
    checkpoint: CheckpointLayout
    # Whole-number facts an artifact's readers use (the clip runner, the profiler, the C++
    # harness), each under the flat metadata key a C++ program reads it by: key -> dotted
    # manifest key.
    reader_facts: dict[str, str]
    # Where the graph itself holds each of those facts: dotted manifest key -> (tensor,
    # axis), so that a file whose embedded facts disagree with its shapes is refused.
    shaped_facts: dict[str, tuple[str, int]]
    new: Callable[[object], object]  # config -> a freshly initialised torch module
    spec: Callable[[object, int], ModelSpec]  # (config, N_max) -> the export spec
    facts: Callable[[object, int], dict]  # (config, N_max) -> the manifest's model-specific facts
    config_class: type | None = None

    def mode(self, mode: str) -> str:
        """``mode`` if this model has it (sg2vec's LSTM history); one line if not."""
        if mode not in self.queries.modes:
            owners = " or ".join(e.name for e in MODELS if mode in e.queries.modes)
            raise UserError(f"--mode {mode} is an {owners} mode: {self.label} always sees {self.queries.per_query}")
        return mode

    def config(self, values: dict | None = None, **overrides):
        """The model's configuration from ``values`` (a manifest's or metrics file's
        ``config``) and ``overrides``; None for a model that has none."""
        if self.config_class is None:
            return None
        try:
            return self.config_class(**{**(values or {}), **overrides})
        except (TypeError, ValueError) as exc:  # an unknown key, or a value no model has
            raise UserError(
                f"a configuration no {self.label} can have ({first_line(exc)}): the file that gives it was "
                "altered; export or train it again"
            ) from None

    def build(self, config: dict | None, state_dict: dict):
        """The module in eval mode with ``state_dict`` loaded exactly (strict)."""
        module = self.new(self.config(config))
        module.load_state_dict(state_dict, strict=True)
        return module.eval()


# ---- sg2vec ----------------------------------------------------------------------------


def _new_sg2vec(config: Sg2vecConfig):
    from .sg2vec import Sg2vec  # torch: only where a module is built, never on a board timing ONNX files

    return Sg2vec(config)


def _sg2vec_spec(config: Sg2vecConfig, max_nodes: int) -> ModelSpec:
    vocab = vocabulary_for(config.num_features, config.num_relations)
    num_types = len(vocab.node_types) if vocab else config.num_features
    return sg2vec_spec(
        max_nodes, config.num_features, config.num_relations, num_types, config.lstm_dim, config.pooling_ratio
    )


def _sg2vec_facts(config: Sg2vecConfig, max_nodes: int) -> dict:
    vocab = vocabulary_for(config.num_features, config.num_relations)
    return {
        "n_max": max_nodes,
        "R": config.num_relations,
        "F": config.num_features,
        "pooling_ratio": config.pooling_ratio,
        "config": config.as_dict(),
        "vocabulary": vocab.as_dict() if vocab else None,
        "vocabulary_source": (
            f"inferred from F={config.num_features}, R={config.num_relations}"
            if vocab
            else "unknown: no known vocabulary has this F and R"
        ),
        "adjacency": "adjacency[0, r, dst, src] = number of edges src -> dst of relation r",
    }


def _sg2vec_config_from(state: dict, path: Path, pooling_ratio: float) -> Sg2vecConfig:
    """F and R from ``conv.0.weight`` [R, F, 64]; the ratio is no tensor, so it is given."""
    weight = state.get("conv.0.weight")
    if weight is None or weight.dim() != 3:
        raise CheckpointError(f"{path} has no conv.0.weight of shape [R, F, 64]; is it an sg2vec checkpoint?")
    num_relations, num_features = weight.shape[:2]
    try:
        return Sg2vecConfig(
            num_features=int(num_features), num_relations=int(num_relations), pooling_ratio=pooling_ratio
        )
    except ValueError as exc:
        raise CheckpointError(f"{path}: its conv.0.weight gives {exc}: is it an sg2vec checkpoint?") from None


SG2VEC = ModelEntry(
    name="sg2vec",
    label="sg2vec",
    queries=GraphStream(),
    fitting=StreamFitting,
    # One thread: a second does not speed up its small graphs.
    training=TrainingDefaults(learning_rate=5e-5, epochs=100, weight_decay=5e-4, patience=20, batch=8, threads=1),
    checkpoint=CheckpointLayout(
        trained="conv.",
        bug=(
            "has no conv.* weights: it comes from AICPS/sg-collision-prediction, whose MR-GCN layers sit in a plain "
            "Python list and are never trained or saved, so no faithful sg2vec can be built from it; retrain with "
            "the layers in an nn.ModuleList (as roadscene2vec fixed in its issue #10) and export that checkpoint"
        ),
        layouts=("pyg (public sg2vec code)", "sg2vec-edge (same names as the public PyG code)"),
        unused=("attn.", "lstm_decoder."),  # an attention block and a second LSTM
        unused_notice="ignored {count} tensors of modules the public sg2vec code never uses (attn, lstm_decoder)",
        config_from=_sg2vec_config_from,
    ),
    reader_facts={"n_max": "n_max", "num_relations": "R", "num_features": "F", "lstm_dim": "config.lstm_dim"},
    shaped_facts={
        "n_max": ("node_features", 1),
        "F": ("node_features", 2),
        "R": ("adjacency", 1),
        "config.lstm_dim": ("h0", 2),
    },
    new=_new_sg2vec,
    spec=_sg2vec_spec,
    facts=_sg2vec_facts,
    config_class=Sg2vecConfig,
)


# ---- DPM -------------------------------------------------------------------------------


def _new_dpm(config: None):
    from .dpm import DPM  # torch: as for sg2vec

    return DPM()


def _dpm_facts(config: None, max_nodes: int) -> dict:
    return {
        "frames": {
            "count": DPM_FRAMES,
            "height": DPM_SIZE,
            "width": DPM_SIZE,
            "channels": 1,
            "order": "oldest first",
            "values": "raw grayscale 0-255, not normalized",
        }
    }


DPM = ModelEntry(
    name="dpm",
    label="DPM",
    queries=FrameWindows(),
    fitting=WindowFitting,
    training=TrainingDefaults(learning_rate=1e-4, epochs=6, weight_decay=5e-4, patience=3, batch=16, threads=2),
    checkpoint=CheckpointLayout(
        trained="convlstm",
        bug=(
            "has no ConvLSTM weights: it comes from the public DPM code, whose camera pipeline sits in a plain "
            "Python list and is never trained or saved, so no faithful DPM can be built from it; retrain with the "
            "ConvLSTM stack registered as a module and export that checkpoint"
        ),
        layouts=("public DPM code (camera_models.0.*)", "sg2vec-edge"),
        prefixes=("camera_models.0.",),  # its camera list as a ModuleList
        renames=((".cell_list.0.", "."),),
    ),
    reader_facts={},
    shaped_facts={},
    new=_new_dpm,
    spec=lambda config, max_nodes: dpm_spec(),
    facts=_dpm_facts,
)


# In the order every listing uses (tables, --model choices, ``all``). The paper
# compares sg2vec with its baseline DPM: the table's ratios are of these two.
MODELS = (SG2VEC, DPM)
NAMES = tuple(entry.name for entry in MODELS)
PROPOSED, BASELINE = SG2VEC, DPM


def get(name: str) -> ModelEntry:
    for entry in MODELS:
        if entry.name == name:
            return entry
    raise UserError(f"unknown model '{name}': choose one of {', '.join(NAMES)}")
