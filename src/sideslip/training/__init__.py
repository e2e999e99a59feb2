"""Training: a leaf that trains what satisfies a small protocol, knowing no observer.

* :mod:`.config` — :class:`TrainConfig` and the ``"paper"`` / ``"quick"`` presets.
* :mod:`.loop` — :func:`train_mlp` (a dense chain, :class:`DenseChainParams`),
  :func:`train_sequence` (a recurrent torch module, :class:`SequenceModel`), thread policy,
  seeding, the autograd reference loop.
* :mod:`.mlp_epoch` — the compiled epoch of :func:`train_mlp`: backward pass and Adam around
  the shared forward pass of :mod:`sideslip.kernels.dense`.
"""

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

__all__ = ["GRU_PRESETS", "MLP_PRESETS", "DenseChainParams", "DenseLayerParams", "MLPData",
           "SequenceData", "SequenceModel", "TrainConfig", "TrainHistory", "seed_everything",
           "thread_limit", "train_mlp", "train_sequence"]
