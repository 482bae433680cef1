"""The models' configurations and constants, without torch: a board that times
exported files reads them too, and has no torch."""

from __future__ import annotations

from dataclasses import asdict, dataclass

# The widest layer, the most layers, relations or features a configuration may give: far
# beyond the paper's (64 hidden, 2 layers, 12 relations), within what a board holds.
MAX_WIDTH = 4096


@dataclass(frozen=True)
class Sg2vecConfig:
    """The paper's configuration; F and R come from the checkpoint when one is given."""

    num_features: int = 8
    num_relations: int = 12
    hidden_dim: int = 64
    num_layers: int = 2
    pooling_ratio: float = 0.25  # the paper's; the public code defaults to 0.5
    fc_dim: int = 50
    lstm_dim: int = 20
    num_classes: int = 2

    def __post_init__(self):
        # A configuration read from a file (a manifest, a metrics file) is checked before
        # a module of it is built: a width of 10^9 would allocate terabytes.
        for name, value in asdict(self).items():
            if name == "pooling_ratio":
                if not (isinstance(value, (int, float)) and not isinstance(value, bool) and 0 < value <= 1):
                    raise ValueError(f"pooling_ratio must be in (0, 1], not {value!r}")
            elif not (isinstance(value, int) and not isinstance(value, bool) and 1 <= value <= MAX_WIDTH):
                raise ValueError(f"{name} must be a whole number from 1 to {MAX_WIDTH}, not {value!r}")

    def as_dict(self) -> dict:
        return asdict(self)


# sg2vec's "5-frames" mode: each frame's prediction is a fresh LSTM pass over its last five.
HISTORY_FRAMES = 5

# DPM's input: one window of DPM_FRAMES grayscale frames, DPM_SIZE x DPM_SIZE pixels,
# through ConvLSTMs of DPM_HIDDEN channels.
DPM_FRAMES = 5
DPM_SIZE = 64
DPM_HIDDEN = 8
DPM_INPUT = (1, DPM_FRAMES, 1, DPM_SIZE, DPM_SIZE)  # [batch, time, channel, height, width]
