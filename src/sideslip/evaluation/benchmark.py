"""The paper's experiment as one computation: data -> split -> fit every observer -> score.

``run_benchmark`` returns a :class:`BenchmarkResult` with every number the report shows and the
time series its figures need; :mod:`sideslip.report` only renders it (no computation there).

Tables II-IV of the paper are MAE on the whole test set, on one *normal* maneuver (max |ay|
= 0.35 g, city) and on one *dynamic* maneuver (max |ay| = 0.85 g, test track). Here the
maneuvers are the scored test segments (30 s blocks) whose max |ay| is closest to 0.35 g among
the normal ones and closest to 0.85 g among the dynamic ones; the aggregate over all normal and
all dynamic test blocks is reported beside them.
"""

from __future__ import annotations

import math
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np

from ..observers import (
    Estimate,
    Monitored,
    make_observer,
    observer_config,
    observer_label,
    observer_names,
    observer_traits,
)
from ..signals.derived import smoothed_abs_ay, usable_reference
from ..signals.recording import Recording
from ..units import G_MPS2
from ..vehicle.presets import VehicleParams
from .metrics import error_stats
from .protocol import EvaluationResult, ProtocolConfig, SegmentResult, closest_segment, score
from .split import TEST, DatasetSplit, scoring_split, split_recordings, training_split


def mu_label(mu: float) -> str:
    """Road surface class of a friction coefficient (the paper's 'varying weather')."""
    if not math.isfinite(mu):
        return "unknown"
    return "dry" if mu >= 0.85 else ("wet" if mu >= 0.5 else "snow")


@dataclass(frozen=True)
class BenchmarkConfig:
    preset: str = "paper"
    #: Observers of the paper's comparison, in the order of its tables, plus our additions.
    observers: tuple[str, ...] = field(default_factory=observer_names)
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)
    #: Input channels of the learned observers (None: their default).
    inputs: tuple[str, ...] | None = None
    normal_target_g: float = 0.35
    dynamic_target_g: float = 0.85


@dataclass(frozen=True)
class ManeuverTrace:
    """Time series of one picked maneuver for the figures."""

    name: str
    recording: str
    t0_s: float
    t1_s: float
    max_ay_g: float
    t_s: np.ndarray
    beta_ref_rad: np.ndarray
    ay_mps2: np.ndarray
    beta_hat_rad: dict[str, np.ndarray]
    scored: np.ndarray
    #: Index span of the largest β rise within 6 s (paper Fig. 6).
    rise: tuple[int, int] = (0, 0)
    #: Index of the highest |ay| (paper Fig. 8).
    peak_index: int = 0


@dataclass
class BenchmarkResult:
    config: BenchmarkConfig
    data: dict[str, Any]
    results: dict[str, EvaluationResult]
    maneuvers: dict[str, SegmentResult | None]
    traces: dict[str, ManeuverTrace]
    per_mu: dict[str, dict[str, dict[str, Any]]]
    noise_floor: dict[str, Any]
    timings: dict[str, dict[str, float]]
    observer_info: dict[str, dict[str, Any]]
    recordings: Sequence[Recording] = field(repr=False, default=())

    def to_json(self) -> dict[str, Any]:
        """The ``results.json`` document (every number the report shows)."""
        obs: dict[str, Any] = {}
        for name, res in self.results.items():
            d: dict[str, Any] = {"overall": _stats4(res.scenarios["overall"].to_dict())}
            for scen in ("normal", "dynamic"):
                seg = self.maneuvers.get(scen)
                stats = _segment_stats(res, seg)
                d[scen] = _stats4(stats)
                d[f"{scen}_all"] = _stats4(res.scenarios[scen].to_dict())
            obs[name] = d
        return {
            "observers": obs,
            "labels": {k: observer_label(k) for k in self.results},
            "maneuvers": {k: (None if s is None else {
                "recording": s.recording, "block": s.block, "t0_s": s.t0_s, "t1_s": s.t1_s,
                "max_ay_g": s.max_ay_g}) for k, s in self.maneuvers.items()},
            "bins": {k: [{"ay_lo_g": b["ay_lo_g"], "ay_hi_g": b["ay_hi_g"],
                          **_stats4(b["stats"].to_dict())} for b in r.bins]
                     for k, r in self.results.items()},
            "per_mu": self.per_mu,
            "noise_floor": self.noise_floor,
            "timings": self.timings,
            "counts": next(iter(self.results.values())).counts if self.results else {},
            "observer_info": self.observer_info,
            "data": self.data,
        }


def _stats4(d: dict[str, Any]) -> dict[str, Any]:
    return {k: d.get(k) for k in ("mae_mrad", "rmse_mrad", "max_mrad", "n")}


def _segment_stats(res: EvaluationResult, seg: SegmentResult | None) -> dict[str, Any]:
    if seg is None:
        return {"mae_mrad": None, "rmse_mrad": None, "max_mrad": None, "n": 0}
    for s in res.segments:
        if s.recording == seg.recording and s.block == seg.block:
            return s.stats.to_dict()
    return {"mae_mrad": None, "rmse_mrad": None, "max_mrad": None, "n": 0}


def reference_noise_floor(recordings: Sequence[Recording], min_speed_mps: float) -> dict[str, Any]:
    """Estimate the reference sensor's white-noise level from its sample-to-sample differences.

    For white noise of σ on a signal that is smooth at the sample rate, std(Δβ) ≈ σ·√2; the
    MAE an ideal observer would be charged against such a reference is σ·√(2/π). The signal's
    own change per sample inflates the estimate, so it is an upper bound. Median over
    recordings.
    """
    sig = []
    for r in recordings:
        if "beta_ref_rad" not in r:
            continue
        ok = usable_reference(r, min_speed_mps)
        d = np.diff(r["beta_ref_rad"])[ok[1:] & ok[:-1]]
        if d.size > 100:
            # robust std (MAD) so that manoeuvre transients do not dominate
            sig.append(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2))
    if not sig:
        return {"sigma_mrad": None, "mae_floor_mrad": None, "method": "no reference"}
    s = float(np.median(sig))
    return {"sigma_mrad": s * 1e3, "mae_floor_mrad": s * math.sqrt(2 / math.pi) * 1e3,
            "method": "robust std of sample-to-sample differences / sqrt(2) (upper bound)"}


def _per_mu(split: DatasetSplit, estimates: Sequence[Estimate],
            cfg: ProtocolConfig) -> dict[str, dict[str, Any]]:
    groups: dict[str, list[np.ndarray]] = {}
    for rs, est in zip(split.recordings, estimates, strict=True):
        rec = rs.recording
        m = (rs.part == TEST) & usable_reference(rec, cfg.min_speed_mps)
        groups.setdefault(mu_label(rec.meta.mu), []).append(est.beta_rad[m]
                                                           - rec["beta_ref_rad"][m])
    return {k: _stats4(error_stats(np.concatenate(v)).to_dict()) for k, v in sorted(groups.items())}


def _largest_rise(t: np.ndarray, beta: np.ndarray, window_s: float = 6.0) -> tuple[int, int]:
    """Index span of the largest |Δβ| within ``window_s`` (paper Fig. 6)."""
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.02
    w = max(1, int(window_s / dt))
    if beta.size <= w:
        return 0, beta.size
    rise = np.abs(beta[w:] - beta[:-w])
    i = int(np.argmax(rise))
    pad = w // 3
    return max(0, i - pad), min(beta.size, i + w + pad)


def _trace(name: str, seg: SegmentResult | None, split: DatasetSplit,
           estimates: dict[str, list[Estimate]], cfg: ProtocolConfig) -> ManeuverTrace | None:
    if seg is None:
        return None
    for ri, rs in enumerate(split.recordings):
        if rs.recording.meta.name != seg.recording:
            continue
        rec = rs.recording
        sel = rs.block == seg.block
        idx = np.flatnonzero(sel)
        sl = slice(int(idx[0]), int(idx[-1]) + 1)
        scored = ((rs.part == TEST) & usable_reference(rec, cfg.min_speed_mps))[sl]
        t, beta = rec.t_s[sl], rec["beta_ref_rad"][sl]
        return ManeuverTrace(
            name, seg.recording, seg.t0_s, seg.t1_s, seg.max_ay_g, t, beta, rec["ay_mps2"][sl],
            {k: v[ri].beta_rad[sl] for k, v in estimates.items()}, scored,
            rise=_largest_rise(t, beta), peak_index=int(np.argmax(smoothed_abs_ay(rec)[sl])))
    return None


def run_benchmark(recordings: Sequence[Recording], vehicle: VehicleParams,
                  config: BenchmarkConfig | None = None, *,
                  log: Callable[[str], None] | None = None,
                  data_info: dict[str, Any] | None = None,
                  train: Sequence[Recording] | None = None) -> BenchmarkResult:
    """Run every observer through the protocol on ``recordings`` and collect the results.

    With ``train``: every observer is fitted on all of ``train`` (its validation part carved
    from it) and scored on every sample of ``recordings``
    (:func:`~.split.training_split`, :func:`~.split.scoring_split`); nothing is fitted or
    tuned on ``recordings``."""
    cfg = config or BenchmarkConfig()
    say = log or (lambda s: None)
    pc = cfg.protocol
    if train is None:
        split = fit_split = split_recordings(recordings, pc.split)
        trained_on = ""
        counts = split.counts()
        say(f"split: {counts['train']} train, {counts['validation']} validation, "
            f"{counts['test']} test samples ({counts['guard']} in guard bands)")
    else:
        fit_split, split = training_split(train, pc.split), scoring_split(recordings, pc.split)
        c = fit_split.counts()
        counts = {**c, "test": split.counts()["test"]}
        trained_on = (f"all of {(data_info or {}).get('train_source', 'the training data')}: "
                      f"{len(train)} recordings, {c['train']} train and {c['validation']} "
                      f"validation samples ({c['guard']} in guard bands)")
        say(f"trained on {c['train']} train and {c['validation']} validation samples of the "
            f"training data ({c['guard']} in guard bands); scoring all {counts['test']} "
            "samples of the scored data")
    results: dict[str, EvaluationResult] = {}
    estimates: dict[str, list[Estimate]] = {}
    timings: dict[str, dict[str, float]] = {}
    infos: dict[str, dict[str, Any]] = {}
    n_all = sum(len(r) for r in recordings)
    for name in cfg.observers:
        say(f"[{name}] fitting on the training " + ("split" if train is None else "data"))
        obs = Monitored(make_observer(name, vehicle,
                                      **observer_config(name, cfg.preset, cfg.inputs)))
        t0 = time.perf_counter()
        obs.fit(fit_split.train, fit_split.validation)
        fit_s = time.perf_counter() - t0
        if observer_traits(name).learned:
            say(f"[{name}] inputs: {', '.join(obs.input_channels())}")
        t0 = time.perf_counter()
        ests = [obs.estimate(rs.recording) for rs in split.recordings]
        est_s = time.perf_counter() - t0
        timings[name] = {"fit_s": fit_s, "estimate_s": est_s,
                         "estimate_samples_per_s": n_all / est_s if est_s > 0 else float("inf")}
        infos[name] = obs.describe()
        res = score(name, split, ests, config=pc, part="test", data=str(data_info or ""),
                    timings=timings[name], observer_info=infos[name], trained_on=trained_on)
        results[name] = res
        estimates[name] = ests
        say(f"[{name}] fit {fit_s:.1f} s, estimate {est_s:.1f} s; test MAE "
            f"{res.scenarios['overall'].mae_mrad:.2f} mrad")
    ref = results[cfg.observers[0]]
    maneuvers = {
        "normal": closest_segment(ref, cfg.normal_target_g, "normal"),
        "dynamic": closest_segment(ref, cfg.dynamic_target_g, "dynamic"),
    }
    traces = {k: tr for k, s in maneuvers.items()
              if (tr := _trace(k, s, split, estimates, pc)) is not None}
    per_mu = {name: _per_mu(split, estimates[name], pc) for name in results}
    ay_all = np.concatenate([smoothed_abs_ay(r) for r in recordings])
    data = {
        **(data_info or {}),
        "n_recordings": len(recordings),
        "n_samples": n_all,
        "duration_h": sum(r.duration_s for r in recordings) / 3600.0,
        "rate_hz": sorted({r.meta.rate_hz for r in recordings}),
        "vehicle": vehicle.name,
        "vehicle_source": vehicle.source,
        "split": {**split.config.to_dict(), "counts": counts, "blocks": split.block_counts()},
        "min_speed_mps": pc.min_speed_mps,
        **({"trained_on": trained_on} if trained_on else {}),
        "share_ay_below_0.3g": float(np.mean(ay_all < 0.3 * G_MPS2)),
        "max_ay_g": float(ay_all.max() / G_MPS2),
        "machine": f"{platform.node()} ({platform.machine()}, {platform.processor() or 'cpu'}, "
                   f"Python {platform.python_version()})",
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
    }
    return BenchmarkResult(cfg, data, results, maneuvers, traces, per_mu,
                           reference_noise_floor(recordings, pc.min_speed_mps), timings, infos,
                           recordings)
