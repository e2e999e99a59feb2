"""Self-supervised fine-tuning of the hybrid TCN on the car's own drives, without a reference.

Where a car has no reference sensor, the TCN pre-trained on the simulated twin
(``sideslip train --pretrain sim``) is fine-tuned on the car's unlabelled drives by the loss of
:mod:`sideslip.training.self_supervised` (``finetune_objective="self-supervised"``; its
weights and windows: configuration ``self_supervision``, :class:`SelfSupervision`): the
rigid-body identity over short windows, β → β_kin at low excitation, and a prior tying the
correction to the pre-trained one. Every reference channel of the drives (``beta_ref_rad``,
``vx_ref_mps``, ``vy_ref_mps``) is dropped before anything is computed. The inner filter, the
input statistics and the correction gain stay the pre-trained model's: there is no reference
to refit them on; σ is the pre-trained model's too (the command that fine-tunes says so).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch

from ...errors import ConfigError
from ...signals.recording import Recording
from ...signals.schema import REFERENCE
from ...training.loop import seed_everything
from ...training.self_supervised import SelfSupervision, ssl_columns, train_self_supervised
from ...training.sequences import SequenceData

if TYPE_CHECKING:
    from .tcn import HybridTCNObserver


def fit_self_supervised(obs: HybridTCNObserver, train: Sequence[Recording],
                        validation: Sequence[Recording] | None) -> None:
    """Fine-tune ``obs``'s pre-trained network (``init``) on drives without a reference
    (:mod:`sideslip.training.self_supervised`: the rigid-body identity, β → β_kin at low
    excitation, a prior on the pre-trained correction). Nothing of ``beta_ref_rad`` is
    read; the filter, the statistics and the correction gain stay the pre-trained ones
    (no reference to refit them on)."""
    pretrained = obs._warm_start() if obs.finetune_presets else None
    if pretrained is None:
        raise ConfigError(f"{obs.name}: finetune_objective='self-supervised' fine-tunes a "
                          "pre-trained model: set init (e.g. sideslip train --pretrain sim)")
    settings = SelfSupervision(**obs.config.self_supervision)
    assert obs.model is not None and obs._y_stats is not None
    scale = float(obs._y_stats.std[0]) * obs._gain

    def sequence(rec: Recording) -> SequenceData | None:
        rec, bits = obs._monitored_view(rec.without(*REFERENCE))
        f, filt = obs._features_and_filter(rec, bits)
        z = obs._standardised(f).astype(np.float32)
        with torch.no_grad():
            mu0 = obs.model(torch.from_numpy(z)[None])[0, :, 0].numpy()  # type: ignore[misc]
        speed = obs._speed(rec)
        mask = (speed >= obs.min_speed_mps) & np.all(np.isfinite(f), axis=1)
        if not mask.any():
            return None
        cols = ssl_columns(filt.beta_rad, rec["ay_mps2"], rec["ax_mps2"] if "ax_mps2" in rec
                           else None, rec["yaw_rate_radps"], speed, rec.dt_s,
                           f[:, len(obs._channels)], mu0, settings)
        return SequenceData(np.concatenate([z, cols], axis=1), np.zeros(len(rec), np.float32),
                            mask)

    seqs = [s for s in map(sequence, obs._usable(train)) if s is not None]
    vseqs = [s for s in map(sequence, obs._usable(validation)) if s is not None]
    if not seqs:
        raise ConfigError(f"{obs.name}: no training drive has samples above "
                          f"{obs.min_speed_mps} m/s with finite inputs to fine-tune on")
    config = obs.finetune_config
    obs.model.train()
    ssl = train_self_supervised(
        obs.model, seqs, vseqs or None, config, n_inputs=len(obs.feature_names),
        scale=scale, rate_hz=1.0 / float(np.median([r.dt_s for r in train])),
        settings=settings, window_len=obs.config.window_len,
        burn_in=obs.receptive_field - 1, rng=seed_everything(config.seed),
        desc=f"{obs.name} self-supervised")
    obs.history = ssl.history
    obs._refresh_inference()
    obs._info = {"inputs_chosen": "those of the pre-trained model (configuration key init)",
                  "correction_gain": obs._gain,
                  "correction_gain_chosen": "the pre-trained model's (no reference here)",
                  "finetune_objective": "self-supervised",
                  "self_supervision": ssl.to_dict(),
                  "n_train": int(sum(int(s.mask.sum()) for s in seqs)),
                  "n_validation": int(sum(int(s.mask.sum()) for s in vseqs)),
                  "receptive_field_steps": obs.receptive_field,
                  "ekf": obs._ekf.describe(),
                  "init": {"artifact": str(obs.config.init), "statistics": "keep",
                           "finetune": config.to_dict(), "pretrained": pretrained}}
