"""Training of a causal sequence model with a mean and a log-σ output on windows.

The model maps standardised features (batch, time, f) to (batch, time, 2): the standardised
mean μ and log σ of the target at every step. Each epoch cuts every training sequence into
windows of ``window_len`` steps at a random offset (:func:`~.sequences.make_chunks`); the first
``burn_in`` steps of a window (the model's history there is padding, never seen at inference)
are left out of the loss, which is, over the masked-in steps,

    MSE(μ, y) + mean(log σ + (y − sg(μ))² / (2σ²))

— the squared error trains the mean (the protocol's accuracy), the Gaussian negative
log-likelihood (a proper scoring rule) trains σ on the errors of the mean with the mean's
gradient stopped (sg), so that σ cannot buy likelihood by moving the mean. Adam with coupled
L2 (``weight_decay``), optional gradient-norm clip; validation: the masked MSE of μ over whole
sequences, which picks the epoch kept when ``early_stopping_patience`` is set. The loop is
:func:`~.sequences.train_sequence`'s.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from ..errors import ConfigError
from .config import TrainConfig
from .loop import TrainHistory
from .sequences import SequenceData, sequence_mse, train_sequence


def _loss(out: torch.Tensor, y: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    mu, log_sigma = out[..., 0], out[..., 1]
    w = torch.clamp(torch.sum(m), min=1.0)
    mse = torch.sum(m * (mu - y) ** 2) / w
    r2 = (y - mu.detach()) ** 2
    nll = torch.sum(m * (log_sigma + 0.5 * r2 * torch.exp(-2.0 * log_sigma))) / w
    return mse + nll


def _identity_forward(model: torch.nn.Module, x: torch.Tensor) -> torch.Tensor:
    out: torch.Tensor = model(x)
    return out


def _mean_forward(model: torch.nn.Module, x: torch.Tensor) -> torch.Tensor:
    out: torch.Tensor = model(x)[..., 0]
    return out


def window_mse(model: torch.nn.Module, seqs: Sequence[SequenceData]) -> float:
    """Masked MSE of the mean output over whole sequences (from zero history)."""
    return sequence_mse(model, seqs, _mean_forward)


def train_windows(model: torch.nn.Module, train: Sequence[SequenceData],
                  validation: Sequence[SequenceData] | None, config: TrainConfig, *,
                  window_len: int, burn_in: int, rng: np.random.Generator | None = None,
                  desc: str = "training") -> TrainHistory:
    """Train ``model`` (module docstring) on windows of the training sequences: the loop of
    :func:`~.sequences.train_sequence` with this module's loss and validation."""
    if burn_in >= window_len:
        raise ConfigError(f"window_len ({window_len}) must exceed burn_in ({burn_in})")
    return train_sequence(model, train, validation, config, chunk_len=window_len,
                          burn_in=burn_in, rng=rng, desc=desc, forward=_identity_forward,
                          loss=_loss, validate=window_mse)
