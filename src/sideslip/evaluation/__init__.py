"""Evaluation: metrics (errors and scores of the stated σ), the split, the protocol every
observer goes through, results over training seeds, the reference's noise floor, and model
selection (grid search on the validation part)."""

from ..observers.learned_presets import PAPER_GRID
from .metrics import RELIABILITY_LEVELS, ErrorStats, error_stats, gaussian_nll, reliability
from .noise import noise_sigma, reference_noise_floor, within_noise_floor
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
from .seeds import (
    BENCHMARK_SEEDS,
    SCORE_KEYS,
    SeededEvaluation,
    observer_seeds,
    over_seeds,
    seeded_config,
)
from .selection import TuneResult, grid_search, parse_grid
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
    "BENCHMARK_SEEDS", "DYNAMIC_AY_MPS2", "GUARD", "PAPER_GRID", "RELIABILITY_LEVELS",
    "SCENARIOS", "SCORE_KEYS", "TEST", "TRAIN", "VALIDATION", "DatasetSplit", "ErrorStats",
    "EvaluationResult", "ProtocolConfig", "RecordingSplit", "SeededEvaluation",
    "SegmentResult", "SplitConfig", "TuneResult", "closest_segment", "error_stats",
    "gaussian_nll", "grid_search", "noise_sigma", "observer_seeds", "over_seeds",
    "parse_grid", "reference_noise_floor", "reliability", "run_protocol", "run_transfer",
    "score", "scoring_split", "seeded_config", "split_recordings", "training_split",
    "within_noise_floor",
]
