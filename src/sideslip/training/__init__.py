"""Training of the learned observers: configuration, features and statistics, loops, tuning.

* :mod:`.config` — :class:`TrainConfig` and the ``"paper"`` / ``"quick"`` presets.
* :mod:`.loop` — the fused MLP loop, the chunked GRU loop, thread policy, seeding.
* :mod:`.tune` — :func:`grid_search` over layer sizes (sequential or optuna).
"""

from .config import GRU_PRESETS, MLP_PRESETS, TrainConfig
from .loop import TrainHistory, thread_limit, train_mlp, train_sequence
from .tune import PAPER_GRID, TuneResult, grid_search, parse_grid

__all__ = ["GRU_PRESETS", "MLP_PRESETS", "PAPER_GRID", "TrainConfig",
           "TrainHistory", "TuneResult", "grid_search",
           "parse_grid", "thread_limit", "train_mlp", "train_sequence"]
