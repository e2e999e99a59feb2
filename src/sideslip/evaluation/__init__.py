"""Evaluation: metrics, the split, and the protocol every observer goes through."""

from .metrics import ErrorStats, error_stats
from .protocol import (
    SCENARIOS,
    EvaluationResult,
    ProtocolConfig,
    SegmentResult,
    closest_segment,
    run_protocol,
    score,
)
from .split import (
    DYNAMIC_AY_MPS2,
    GUARD,
    TEST,
    TRAIN,
    VALIDATION,
    DatasetSplit,
    RecordingSplit,
    SplitConfig,
    split_recordings,
)

__all__ = [
    "DYNAMIC_AY_MPS2", "GUARD", "SCENARIOS", "TEST", "TRAIN", "VALIDATION", "DatasetSplit",
    "ErrorStats", "EvaluationResult", "ProtocolConfig", "RecordingSplit", "SegmentResult",
    "SplitConfig", "closest_segment", "error_stats", "run_protocol", "score", "split_recordings",
]
