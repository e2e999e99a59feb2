"""Evaluation: metrics, the split, the protocol every observer goes through, and model
selection (grid search on the validation part)."""

from .metrics import ErrorStats, error_stats
from .protocol import (
    SCENARIOS,
    EvaluationResult,
    ProtocolConfig,
    SegmentResult,
    closest_segment,
    run_protocol,
    run_transfer,
    score,
)
from .selection import PAPER_GRID, TuneResult, grid_search, parse_grid
from .split import (
    DYNAMIC_AY_MPS2,
    GUARD,
    TEST,
    TRAIN,
    VALIDATION,
    DatasetSplit,
    RecordingSplit,
    SplitConfig,
    scoring_split,
    split_recordings,
    training_split,
)

__all__ = [
    "DYNAMIC_AY_MPS2", "GUARD", "PAPER_GRID", "SCENARIOS", "TEST", "TRAIN", "VALIDATION",
    "DatasetSplit", "ErrorStats", "EvaluationResult", "ProtocolConfig", "RecordingSplit",
    "SegmentResult", "SplitConfig", "TuneResult", "closest_segment", "error_stats",
    "grid_search", "parse_grid", "run_protocol", "run_transfer", "score", "scoring_split",
    "split_recordings", "training_split",
]
