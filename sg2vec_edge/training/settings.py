"""A training run's settings: what the command line gives, each None taking the
model's default from its registry entry (``resolved``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from ..models import registry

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
