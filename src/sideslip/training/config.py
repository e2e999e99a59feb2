"""Training configuration: one frozen dataclass, nothing global.

A preset is a named :class:`TrainConfig`; :func:`resolve` picks one from a table of them and
applies overrides. The tables belong to what is trained: the observers name theirs in the
registry (:mod:`sideslip.observers.learned_presets`), so this module knows no observer.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError


@dataclass(frozen=True)
class TrainConfig:
    """How a network is trained (not what it is: layer sizes live with the observer)."""

    #: Passes over the training samples.
    epochs: int = 30
    #: Rows, chunks or windows per optimiser step (whatever the loop trains on).
    batch_size: int = 64
    #: Adam step size.
    lr: float = 1e-3
    #: L2 regularisation rate λ. Implemented as Adam's (coupled) ``weight_decay``: λ·θ is added
    #: to the gradient of every parameter, i.e. the loss MSE + (λ/2)·Σθ².
    weight_decay: float = 1e-5
    #: Seed of the initialisation, the shuffling and the chunk offsets.
    seed: int = 0
    #: Intra-op threads while training (1: small nets are faster on one thread).
    num_threads: int = 1
    #: Stop when the validation loss has not improved for this many epochs (None: never; the
    #: best-validation weights are restored when it stops).
    early_stopping_patience: int | None = None
    #: Global gradient-norm clip (None: none). Used by the sequence loops.
    grad_clip: float | None = None
    #: Training budget in sample-steps (samples × epochs); the number of epochs is reduced
    #: to fit it on large data sets (None: no budget). Used by the sequence loops, whose
    #: epochs are costly.
    max_samples_seen: int | None = None
    #: Show a tqdm progress bar with the loss.
    progress: bool = True

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1:
            raise ConfigError(f"epochs and batch_size must be ≥ 1, got {self.epochs}, "
                              f"{self.batch_size}")
        if not self.lr > 0 or self.weight_decay < 0:
            raise ConfigError(f"lr must be > 0 and weight_decay ≥ 0, got {self.lr}, "
                              f"{self.weight_decay}")
        if self.num_threads < 1:
            raise ConfigError(f"num_threads must be ≥ 1, got {self.num_threads}")
        if self.max_samples_seen is not None and self.max_samples_seen < 1:
            raise ConfigError("max_samples_seen must be None or ≥ 1")
        if self.early_stopping_patience is not None and self.early_stopping_patience < 1:
            raise ConfigError("early_stopping_patience must be None or ≥ 1")

    def replace(self, **changes: Any) -> TrainConfig:
        return dataclasses.replace(self, **changes)

    def epochs_for(self, n_train: int) -> int:
        """Epochs to run on ``n_train`` training samples: :attr:`epochs`, reduced to fit
        :attr:`max_samples_seen` (at least 1)."""
        if self.max_samples_seen is None:
            return self.epochs
        return max(1, min(self.epochs, self.max_samples_seen // max(n_train, 1)))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


TRAIN_FIELDS = frozenset(f.name for f in dataclasses.fields(TrainConfig))

#: Settings of earlier versions that no longer select anything, with the values that meant
#: what training does now; configurations (saved artifacts among them) may still carry them.
RETIRED_FIELDS: dict[str, tuple[Any, ...]] = {
    # the MLP training kernel: "numba"/"auto" were the compiled epoch that always runs now;
    # "numpy" was a loop stepping from Python with exact float32 tanh, removed
    "mlp_kernel": ("auto", "numba"),
}


def drop_retired(config: dict[str, Any]) -> dict[str, Any]:
    """``config`` without the :data:`RETIRED_FIELDS`; ConfigError where one asks for
    something that no longer exists."""
    for key, ok in RETIRED_FIELDS.items():
        if key in config and config[key] not in ok:
            raise ConfigError(f"{key}={config[key]!r} is no longer available (training always "
                              f"runs the compiled float32 kernel); remove {key} from the "
                              "configuration")
    return {k: v for k, v in config.items() if k not in RETIRED_FIELDS}


def resolve(presets: dict[str, TrainConfig], preset: str,
            overrides: dict[str, Any]) -> TrainConfig:
    """The preset ``preset`` with the training fields of ``overrides`` applied."""
    try:
        base = presets[preset]
    except KeyError:
        raise ConfigError(f"unknown training preset {preset!r}; available: "
                          f"{', '.join(presets)}") from None
    return base.replace(**{k: v for k, v in overrides.items() if k in TRAIN_FIELDS})
