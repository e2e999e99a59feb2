"""The evaluation protocol: split, fit on the training part, estimate, score the test part.

Every observer goes through exactly this code, so that their numbers are comparable.

* Observers run over each *whole* recording (as a deployed observer runs continuously; filters
  and recurrent networks keep their state across block boundaries) and only samples of the
  scored part are counted. Inputs are in-car measurements only, so running over training blocks
  leaks nothing.
* Samples whose reference speed is below ``min_speed_mps`` (default 3 m/s) are not scored
  (β = atan2(vy, vx) is undefined at standstill); how many is reported.
* Scenarios (paper Section VI): *overall* = every scored sample; *normal* = samples of scored
  blocks whose smoothed |ay| stays below 0.5 g; *dynamic* = blocks whose |ay| exceeds 0.5 g.
  A log without ay but with the yaw rate and a speed is classified by |v·r| instead
  (:func:`~sideslip.signals.derived.lateral_acceleration`); the result says which
  (:attr:`EvaluationResult.scenario_basis`, ``scenario_basis`` in the JSON).
* Error per 0.1 g bin of the sample's smoothed |ay| (|v·r|).
* Where the observer states σ, every score carries its coverage and NLL
  (:func:`~.metrics.error_stats`), and the result its reliability curve
  (:func:`~.metrics.reliability`).
* The result carries the reference's noise floor on the scored recordings
  (:func:`~.noise.reference_noise_floor`).
* Scoring is per recording (:func:`score_recording`: small arrays over the scored samples),
  then pooled (:func:`pool_scores`); :func:`score` is the two composed, so a data set scored
  recording by recording elsewhere (a fleet) gives the same numbers.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Hashable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..errors import SideslipError
from ..observers import Estimate, Monitored, Observer
from ..signals.derived import (
    AY_BASIS,
    MIN_SPEED_MPS,
    VR_BASIS,
    lateral_basis,
    smoothed_abs_ay,
    usable_reference,
)
from ..signals.recording import Recording
from ..units import G_MPS2
from .metrics import ErrorStats, ErrorSums, error_stats, pooled_error_stats, pooled_reliability
from .noise import reference_noise_floor, within_noise_floor
from .provenance import nothing_fitted_error
from .split import (
    DYNAMIC_AY_MPS2,
    GUARD,
    TEST,
    DatasetSplit,
    RecordingSplit,
    SplitConfig,
    scoring_split,
    split_recordings,
    training_split,
)

SCENARIOS = ("overall", "normal", "dynamic")
#: The sample counts of a result (:attr:`EvaluationResult.counts`).
_COUNT_KEYS = ("n_part", "n_scored", "n_low_speed_excluded", "n_guard", "n_flagged_invalid")
#: What an observer scored on every sample was fitted on.
PRESET_PARAMETERS = ("nothing (every sample is scored, so nothing is fitted: the observer "
                     "runs with its preset parameters)")


@dataclass(frozen=True)
class ProtocolConfig:
    split: SplitConfig = field(default_factory=SplitConfig)
    min_speed_mps: float = MIN_SPEED_MPS
    dynamic_ay_mps2: float = DYNAMIC_AY_MPS2
    bin_width_g: float = 0.1


@dataclass(frozen=True)
class SegmentResult:
    recording: str
    block: int
    t0_s: float
    t1_s: float
    max_ay_g: float
    scenario: str
    stats: ErrorStats


@dataclass(frozen=True)
class EvaluationResult:
    observer: str
    data: str
    part: str
    scenarios: dict[str, ErrorStats]
    bins: list[dict[str, Any]]
    segments: list[SegmentResult]
    counts: dict[str, int]
    timings: dict[str, float]
    observer_info: dict[str, Any] = field(default_factory=dict)
    #: What the observer was fitted on, in words ("" when the caller did not say).
    trained_on: str = ""
    #: Nominal vs observed coverage of the stated σ over every scored sample
    #: (:func:`~.metrics.reliability`); None where the observer states no σ.
    reliability: dict[str, Any] | None = None
    #: The reference's noise floor on the scored recordings
    #: (:func:`~.noise.reference_noise_floor`); empty where the caller did not estimate it.
    noise_floor: dict[str, Any] = field(default_factory=dict)
    #: What classified the scenarios and bins: ``|ay|``, or ``|v·r|`` for logs without ay.
    scenario_basis: str = AY_BASIS

    def to_dict(self) -> dict[str, Any]:
        return {
            "observer": self.observer,
            "data": self.data,
            "part": self.part,
            "scenarios": {k: v.to_dict() for k, v in self.scenarios.items()},
            "bins": [{**{k: v for k, v in b.items() if k != "stats"}, **b["stats"].to_dict()}
                     for b in self.bins],
            "segments": [
                {"recording": s.recording, "block": s.block, "t0_s": s.t0_s, "t1_s": s.t1_s,
                 "max_ay_g": s.max_ay_g, "scenario": s.scenario, **s.stats.to_dict()}
                for s in self.segments
            ],
            "counts": self.counts,
            "timings": self.timings,
            "observer_info": self.observer_info,
            "trained_on": self.trained_on,
            "reliability": self.reliability,
            "noise_floor": self.noise_floor,
            "within_noise_floor": within_noise_floor(self.scenarios["overall"].mae_mrad,
                                                     self.noise_floor),
            "scenario_basis": self.scenario_basis,
        }


@dataclass(frozen=True, eq=False)
class ScoredRecording:
    """What one recording contributes to a score (:func:`score_recording`): arrays over its
    scored samples only, in time order, and its segments and counts. Small beside the
    recording; :func:`pool_scores` pools them over a data set."""

    recording: str
    #: β̂ − β_ref, rad.
    error_rad: np.ndarray
    #: The stated σ of β̂, rad (NaN where the observer states none).
    sigma_rad: np.ndarray
    #: Smoothed |ay| (:func:`~sideslip.signals.derived.smoothed_abs_ay`), m/s².
    abs_ay_mps2: np.ndarray
    #: Block labels unique over the data set (the recording's index in the upper 32 bits).
    block_label: np.ndarray
    #: Whether the sample's block is dynamic (max |ay| above ``dynamic_ay_mps2``).
    dynamic: np.ndarray
    segments: tuple[SegmentResult, ...]
    #: n_part, n_scored, n_low_speed_excluded, n_guard, n_flagged_invalid.
    counts: dict[str, int]
    #: What ``abs_ay_mps2`` is: |ay|, or |v·r| where the recording has no ay.
    scenario_basis: str = AY_BASIS

    def stats(self) -> ErrorStats:
        """The error statistics of this recording's scored samples."""
        return error_stats(self.error_rad, self.sigma_rad, self.block_label)


def score_recording(observer_name: str, rs: RecordingSplit, est: Estimate, index: int, *,
                    config: ProtocolConfig | None = None, part: str = "test"
                    ) -> ScoredRecording:
    """Score the estimate of one recording on ``part`` (test|guarded|all) of its split;
    ``index`` is the recording's place in the data set (it makes its block labels unique)."""
    cfg = config or ProtocolConfig()
    rec = rs.recording
    if len(est) != len(rec):
        raise SideslipError(f"{observer_name}: estimate of {rec.meta.name} has {len(est)} "
                            f"samples, the recording {len(rec)}")
    in_part = (rs.part == TEST) if part == "test" else (rs.part != GUARD if part == "guarded"
                                                        else np.ones(len(rec), dtype=bool))
    usable = usable_reference(rec, cfg.min_speed_mps)
    m = in_part & usable
    beta = est.beta_rad
    bad = m & ~np.isfinite(beta)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise SideslipError(f"{observer_name} returned a non-finite β̂ on {rec.meta.name} at "
                            f"t={rec.t_s[i]:.3f} s ({int(bad.sum())} samples): an observer "
                            "must always give a finite estimate (flag it invalid instead)")
    assert est.valid is not None
    e = beta - rec["beta_ref_rad"]
    sig = np.full(len(rec), np.nan) if est.sigma_rad is None else est.sigma_rad
    dynamic_block = rs.block_max_ay_mps2 > cfg.dynamic_ay_mps2
    segments: list[SegmentResult] = []
    for bid in np.unique(rs.block[m]):
        sel = m & (rs.block == bid)
        max_ay = float(rs.block_max_ay_mps2[bid])
        idx = np.flatnonzero(rs.block == bid)
        segments.append(SegmentResult(rec.meta.name, int(bid), float(rec.t_s[idx[0]]),
                                      float(rec.t_s[idx[-1]]), max_ay / G_MPS2,
                                      "dynamic" if dynamic_block[bid] else "normal",
                                      error_stats(e[sel], sig[sel])))
    counts = {"n_part": int(in_part.sum()), "n_scored": int(m.sum()),
              "n_low_speed_excluded": int(np.sum(in_part & ~usable)),
              "n_guard": int(np.sum((rs.part == GUARD) & ~in_part)),
              "n_flagged_invalid": int(np.sum(m & ~est.valid))}
    return ScoredRecording(rec.meta.name, e[m], sig[m], smoothed_abs_ay(rec)[m],
                           _block_labels(index, rs.block[m]), dynamic_block[rs.block[m]],
                           tuple(segments), counts, lateral_basis(rec) or AY_BASIS)


def pool_scores(observer_name: str, scored: Iterable[ScoredRecording], *,
                config: ProtocolConfig | None = None, part: str = "test", data: str = "",
                timings: dict[str, float] | None = None,
                observer_info: dict[str, Any] | None = None,
                trained_on: str = "") -> EvaluationResult:
    """The result over the recordings of ``scored`` (:func:`score_recording`, in the data
    set's order): scenarios, |ay| bins, segments, counts and reliability of the pooled
    samples. ``scored`` is read a few times, one recording at a time
    (:func:`~.metrics.pooled_error_stats`), so it may be a collection that reads them back
    from disk: the samples are never held together."""
    cfg = config or ProtocolConfig()
    w = cfg.bin_width_g * G_MPS2
    counts = dict.fromkeys(_COUNT_KEYS, 0)
    segments: list[SegmentResult] = []
    bases: set[str] = set()
    for s in scored:
        counts = {k: counts[k] + s.counts[k] for k in _COUNT_KEYS}
        segments += s.segments
        bases.add(s.scenario_basis)
    basis = bases.pop() if len(bases) == 1 else f"{AY_BASIS} ({VR_BASIS} where a log has no ay)"

    def chunks() -> Iterator[dict[Hashable, tuple[Any, Any, Any]]]:
        for s in scored:
            cols = (s.error_rad, s.sigma_rad, s.block_label)
            groups: dict[Hashable, tuple[Any, Any, Any]] = {
                "overall": cols, "normal": tuple(c[~s.dynamic] for c in cols),
                "dynamic": tuple(c[s.dynamic] for c in cols)}
            k = np.floor(s.abs_ay_mps2 / w).astype(int)
            for b in np.unique(k).tolist():
                sel = k == b
                groups[("bin", b)] = (s.error_rad[sel], s.sigma_rad[sel], None)
            yield groups

    stats = pooled_error_stats(chunks)
    empty = ErrorSums().stats(float("nan"))
    scen_stats = {name: stats.get(name, empty) for name in SCENARIOS}
    bins = [{"ay_lo_g": round(b * cfg.bin_width_g, 6),
             "ay_hi_g": round((b + 1) * cfg.bin_width_g, 6), "stats": stats[("bin", b)]}
            for b in sorted(k[1] for k in stats if isinstance(k, tuple))]
    return EvaluationResult(observer_name, data, part, scen_stats, bins, segments, counts,
                            dict(timings or {}), dict(observer_info or {}), trained_on,
                            pooled_reliability((s.error_rad, s.sigma_rad) for s in scored),
                            scenario_basis=basis)


def score(observer_name: str, split: DatasetSplit, estimates: Sequence[Estimate], *,
          config: ProtocolConfig | None = None, part: str = "test", data: str = "",
          timings: dict[str, float] | None = None,
          observer_info: dict[str, Any] | None = None,
          trained_on: str = "") -> EvaluationResult:
    """Score estimates (one per recording of ``split``, same order) on ``part`` (test|all):
    :func:`score_recording` of each recording, :func:`pool_scores` over them."""
    if len(estimates) != len(split.recordings):
        raise SideslipError(f"{len(estimates)} estimates for {len(split.recordings)} recordings")
    scored = [score_recording(observer_name, rs, est, ri, config=config, part=part)
              for ri, (rs, est) in enumerate(zip(split.recordings, estimates, strict=True))]
    return pool_scores(observer_name, scored, config=config, part=part, data=data,
                       timings=timings, observer_info=observer_info, trained_on=trained_on)


def _block_labels(recording_index: int, block: np.ndarray) -> np.ndarray:
    """Block ids made unique over the recordings of a split (recording index in the upper
    32 bits)."""
    return (np.int64(recording_index) << np.int64(32)) + block.astype(np.int64)


def run_protocol(observer: Observer | Monitored, recordings: Sequence[Recording], *,
                 config: ProtocolConfig | None = None, part: str = "test", fit: bool = True,
                 data: str = "", split: DatasetSplit | None = None,
                 log: Callable[[str], None] | None = None) -> EvaluationResult:
    """Split ``recordings``, fit ``observer`` on the training part, score its monitored
    estimates (:class:`~sideslip.observers.Monitored`) on ``part``.

    ``part="all"`` scores every sample, so nothing is fitted: an observer that works without
    fitting runs with its preset parameters (``trained_on`` says so), one that must be fitted
    first is refused (:class:`~sideslip.errors.ConfigError`).
    """
    cfg = config or ProtocolConfig()
    sp = split or split_recordings(recordings, cfg.split)
    monitored = Monitored.wrap(observer)
    trained_on = ""
    if part == "all" and fit:
        if not monitored.is_fitted:
            raise nothing_fitted_error(monitored.name)
        fit = False
        trained_on = PRESET_PARAMETERS
    return _fit_and_score(monitored, sp if fit else None, sp, cfg, part, data, log, trained_on)


def run_transfer(observer: Observer | Monitored, train: Sequence[Recording],
                 scored: Sequence[Recording], *, config: ProtocolConfig | None = None,
                 data: str = "", train_data: str = "",
                 log: Callable[[str], None] | None = None) -> EvaluationResult:
    """Fit ``observer`` on all of ``train`` (its validation part carved from ``train``:
    :func:`~.split.training_split`) and score every sample of ``scored``
    (:func:`~.split.scoring_split`): training on some drives, scoring others. Nothing is
    fitted, tuned or selected on ``scored``."""
    cfg = config or ProtocolConfig()
    fit_split = training_split(train, cfg.split)
    c = fit_split.counts()
    trained_on = (f"all of {train_data or 'the training data'}: {c['train']} train and "
                  f"{c['validation']} validation samples ({c['guard']} in guard bands)")
    return _fit_and_score(Monitored.wrap(observer), fit_split, scoring_split(scored, cfg.split),
                          cfg, "all", data, log, trained_on)


def _fit_and_score(monitored: Monitored, fit_split: DatasetSplit | None,
                   score_split: DatasetSplit, cfg: ProtocolConfig, part: str, data: str,
                   log: Callable[[str], None] | None, trained_on: str) -> EvaluationResult:
    """Fit on ``fit_split``'s train/validation parts (None: no fit), estimate over every
    recording of ``score_split`` and score ``part`` of it."""
    timings: dict[str, float] = {}
    if fit_split is not None:
        t0 = time.perf_counter()
        monitored.fit(fit_split.train, fit_split.validation)
        timings["fit_s"] = time.perf_counter() - t0
        if log:
            log(f"fitted {monitored.name} in {timings['fit_s']:.1f} s")
    t0 = time.perf_counter()
    estimates = [monitored.estimate(rs.recording) for rs in score_split.recordings]
    dt = time.perf_counter() - t0
    n = sum(len(rs.recording) for rs in score_split.recordings)
    timings["estimate_s"] = dt
    timings["estimate_samples_per_s"] = n / dt if dt > 0 else float("inf")
    res = score(monitored.name, score_split, estimates, config=cfg, part=part, data=data,
                timings=timings, observer_info=monitored.describe(), trained_on=trained_on)
    return replace(res, noise_floor=reference_noise_floor(
        [rs.recording for rs in score_split.recordings], cfg.min_speed_mps))


def closest_segment(result: EvaluationResult, target_ay_g: float,
                    scenario: str | None = None) -> SegmentResult | None:
    """The scored segment whose max |ay| is closest to ``target_ay_g`` (paper's maneuvers)."""
    cands = [s for s in result.segments if scenario is None or s.scenario == scenario]
    cands = [s for s in cands if s.stats.n > 0]
    if not cands:
        return None
    return min(cands, key=lambda s: abs(s.max_ay_g - target_ay_g))
