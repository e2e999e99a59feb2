"""Training of the learned observers: configuration, features and statistics, loops, tuning.

* :mod:`.config` — :class:`TrainConfig` and the ``"paper"`` / ``"quick"`` presets.
* :mod:`.features` — β_kin, β̇_kin, training masks, :class:`Standardizer` (training split only).
* :mod:`.loop` — the fused MLP loop, the chunked GRU loop, thread policy, seeding.
* :mod:`.tune` — :func:`grid_search` over layer sizes (sequential or optuna).
"""

from .config import GRU_PRESETS, MLP_PRESETS, TrainConfig
from .features import Standardizer, kinematic_sideslip_rate
from .loop import TrainHistory, thread_limit, train_mlp, train_sequence
from .tune import PAPER_GRID, TuneResult, grid_search, parse_grid

__all__ = ["GRU_PRESETS", "MLP_PRESETS", "PAPER_GRID", "Standardizer", "TrainConfig",
           "TrainHistory", "TuneResult", "grid_search", "kinematic_sideslip_rate",
           "parse_grid", "thread_limit", "train_mlp", "train_sequence"]
