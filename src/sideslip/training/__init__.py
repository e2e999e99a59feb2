"""Training: a leaf that trains what satisfies a small protocol, knowing no observer.

* :mod:`.config` — :class:`TrainConfig` and the ``"paper"`` / ``"quick"`` presets.
* :mod:`.loop` — :func:`train_mlp` (a dense chain, :class:`DenseChainParams`),
  :func:`train_sequence` (a recurrent torch module, :class:`SequenceModel`), thread policy,
  seeding, the autograd reference loop.
* :mod:`.mlp_epoch` — the compiled epoch of :func:`train_mlp`: backward pass and Adam around
  the shared forward pass of :mod:`sideslip.kernels.dense`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

# Imported on first use (PEP 562): reading the presets of .config (the registry, the CLI's
# choices) must not import torch.
_EXPORTS: dict[str, str] = {
    **{n: ".config" for n in ("GRU_PRESETS", "MLP_PRESETS", "TrainConfig")},
    **{n: ".loop" for n in ("DenseChainParams", "DenseLayerParams", "MLPData", "SequenceData",
                            "SequenceModel", "TrainHistory", "seed_everything", "thread_limit",
                            "train_mlp", "train_sequence")},
}

__all__ = ["DenseChainParams", "DenseLayerParams", "GRU_PRESETS", "MLPData", "MLP_PRESETS",
    "SequenceData", "SequenceModel", "TrainConfig", "TrainHistory", "seed_everything",
    "thread_limit", "train_mlp", "train_sequence"]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)


if TYPE_CHECKING:
    from .config import GRU_PRESETS, MLP_PRESETS, TrainConfig
    from .loop import (
        DenseChainParams,
        DenseLayerParams,
        MLPData,
        SequenceData,
        SequenceModel,
        TrainHistory,
        seed_everything,
        thread_limit,
        train_mlp,
        train_sequence,
    )
