"""Training: a leaf that trains what satisfies a small protocol, knowing no observer.

* :mod:`.config` — :class:`TrainConfig` and :func:`~.config.resolve` (a preset of a table
  of them, with overrides; the tables belong to the observers).
* :mod:`.loop` — :func:`train_mlp` (a dense chain, :class:`DenseChainParams`, rows from a
  :class:`RowSource`), thread policy, seeding, history, the autograd reference loop.
* :mod:`.sequences` — :func:`train_sequence` (a recurrent torch module,
  :class:`SequenceModel`, on sequences in memory or from a :class:`SequenceSource`).
* :mod:`.windows` — a windowed loss (a burn-in that only warms the history) on
  :func:`train_sequence`.
* :mod:`.stream` — training samples on disk: Parquet rows and sequences, first-pass
  moments, shuffle buffers (:class:`RowFiles`, :class:`SequenceFiles`).
* :mod:`.mlp_epoch` — the compiled epoch of :func:`train_mlp`: backward pass and Adam around
  the shared forward pass of :mod:`sideslip.kernels.dense`.
* :mod:`.gru_step` — the compiled optimiser step of a GRU network (:class:`~.gru_step.CompiledGRU`),
  which :func:`train_sequence` runs in place of autograd for the hybrid GRU.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

# Imported on first use (PEP 562): reading .config (the registry's presets, the CLI's
# choices) must not import torch.
_EXPORTS: dict[str, str] = {
    **{n: ".config" for n in ("TrainConfig",)},
    **{n: ".loop" for n in ("DenseChainParams", "DenseLayerParams", "MLPData", "RowSource",
                            "TrainHistory", "seed_everything", "thread_limit", "train_mlp")},
    **{n: ".sequences" for n in ("SequenceData", "SequenceModel", "SequenceSource",
                                 "train_sequence")},
    **{n: ".stream" for n in ("RowFiles", "RunningMoments", "SequenceFiles", "write_rows",
                              "write_sequences")},
}

__all__ = ["DenseChainParams", "DenseLayerParams", "MLPData",
    "RowFiles", "RowSource", "RunningMoments", "SequenceData", "SequenceFiles", "SequenceModel",
    "SequenceSource", "TrainConfig", "TrainHistory", "seed_everything", "thread_limit",
    "train_mlp", "train_sequence", "write_rows", "write_sequences"]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)


if TYPE_CHECKING:
    from .config import TrainConfig
    from .loop import (
        DenseChainParams,
        DenseLayerParams,
        MLPData,
        RowSource,
        TrainHistory,
        seed_everything,
        thread_limit,
        train_mlp,
    )
    from .sequences import SequenceData, SequenceModel, SequenceSource, train_sequence
    from .stream import RowFiles, RunningMoments, SequenceFiles, write_rows, write_sequences
