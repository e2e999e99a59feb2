"""The learned observers' training presets and tuning grids: plain data, without torch.

The registry (:mod:`.registry`) names them in each observer's
:class:`~.registry.ObserverTraits` (``presets_target``, ``finetune_presets_target``,
``grid_target``), so the command line lists the presets and the grid search finds its grid
without importing torch; the observers read the same tables. A preset is a
:class:`~sideslip.training.config.TrainConfig` (how a network trains, not what it is); every
field can be overridden by a keyword argument of the observer's constructor.

* ``"paper"`` — the published training where there is one (the hybrid MLP, Section V-B of
  the paper: Adam, 30 epochs, batch 64, L2 rate 1e-5, learning rate 1e-3, Adam's default:
  the paper gives none; no early stopping), else ours (the GRU baseline's paper does not
  say how it trained it; the TCN is ours).
* ``"quick"`` — a few epochs, for tests and quick benchmarks.
"""

from __future__ import annotations

from typing import Any

from ..training.config import TrainConfig

#: The hybrid MLPs (:mod:`sideslip.observers.learned.mlp`): samples per optimiser step.
MLP_PRESETS: dict[str, TrainConfig] = {
    "paper": TrainConfig(epochs=30, batch_size=64, lr=1e-3, weight_decay=1e-5),
    "quick": TrainConfig(epochs=4, batch_size=64, lr=2e-3, weight_decay=1e-5),
}

#: The hybrid GRU (:mod:`sideslip.observers.learned.gru`): chunks per optimiser step; the
#: sample budget keeps the paper-sized benchmark within its time limit while leaving the
#: small real logs at their full epoch count.
GRU_PRESETS: dict[str, TrainConfig] = {
    "paper": TrainConfig(epochs=40, batch_size=16, lr=2e-3, weight_decay=1e-5, grad_clip=1.0,
                         max_samples_seen=6_000_000),
    "quick": TrainConfig(epochs=3, batch_size=16, lr=3e-3, weight_decay=1e-5, grad_clip=1.0),
}

#: The hybrid TCN (:mod:`sideslip.observers.learned.tcn`): windows per optimiser step.
TCN_PRESETS: dict[str, TrainConfig] = {
    "paper": TrainConfig(epochs=60, batch_size=32, lr=2e-3, weight_decay=1e-5, grad_clip=1.0,
                         max_samples_seen=12_000_000),
    "quick": TrainConfig(epochs=3, batch_size=32, lr=3e-3, weight_decay=1e-5, grad_clip=1.0),
}

#: The hybrid TCN fine-tuned from a pre-trained model (its ``init``) on the car's labelled
#: training split: fewer passes, a quarter of the step size, so that the car's few labels
#: correct the pre-trained network rather than replace it.
TCN_FINETUNE_PRESETS: dict[str, TrainConfig] = {
    "paper": TrainConfig(epochs=20, batch_size=32, lr=5e-4, weight_decay=1e-5, grad_clip=1.0,
                         max_samples_seen=3_000_000),
    "quick": TrainConfig(epochs=2, batch_size=32, lr=1e-3, weight_decay=1e-5, grad_clip=1.0),
}

#: Layer-size grid around the paper's choice (stage 1 16-32-64-128, stage 2 32-16): the paper
#: does not publish its grid; this one spans its chosen sizes with smaller, larger and
#: shallower alternatives.
PAPER_GRID: dict[str, list[tuple[int, ...]]] = {
    "stage1": [(16, 32, 64, 128), (32, 64, 128), (16, 32, 64), (32, 64, 128, 256),
               (64, 64, 64, 64)],
    "stage2": [(32, 16), (64, 32), (16,), (32, 16, 8)],
}

#: The GRU's grid: its recurrent size.
GRU_GRID: dict[str, list[Any]] = {"hidden": [32, 64, 128]}

#: The TCN's grid: its width and its receptive field.
TCN_GRID: dict[str, list[Any]] = {
    "channels": [16, 32, 48],
    "dilations": [(1, 2, 4, 8, 16), (1, 2, 4, 8, 16, 32), (1, 2, 4, 8, 16, 32, 64)],
}
