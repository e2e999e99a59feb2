"""Fitting the input monitor's redundancy checks on clean training drives.

:func:`fit_thresholds` runs the monitor (:class:`~sideslip.signals.monitor.InputMonitor`) over
the training recordings twice, with every limit open:

1. for each axle (:mod:`sideslip.signals.redundancy`), against the gyro of these clean
   drives: the track factor κ (from the variation within each drive) and each drive's
   relative scale ρ_i; the prior ρ is their median, and its weight the variance of one
   online calibration sample (against a_y/v) over the variance of ρ between the drives
   (empirical Bayes: where every drive has the same tyres the prior is worth many samples and
   the checks run from a drive's first metre; where the drives differ, as the simulated
   set's do, each drive learns its own, and the checks wait
   :data:`~sideslip.signals.redundancy.WARM_S`). The gyro is a reference here only: online,
   nothing is calibrated against it;
2. with those priors, the residuals A, B, D, M, the step check's statistic, the calibrated
   scales' distance from the priors and the a_y/v residual: each limit is :data:`MARGIN` ×
   the :data:`QUANTILE` quantile of the residual's magnitude over the training samples where
   it is defined (D's and the step check's apart for gentle samples and for turns), and
   at least its floor (:data:`FLOORS`: sensor drift and effects the training drives may
   lack, such as a banked road); the a_y/v limit at most the unfitted 1.2 m/s². D's friction
   circle is the tighter one unless the drives hold under :data:`MIN_RESIDUAL_S` of D
   within it (a car driven at its limit).

The wheel checks stay off where the training drives have no wheel speeds, too few samples
where the residuals are defined, or a wheel yaw rate that does not follow the gyro
(correlation below :data:`MIN_CORRELATION`: left and right or front and rear swapped, a wrong
track), and the thresholds' ``note`` says why.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..vehicle.presets import VehicleParams
from .derived import vehicle_speed
from .memo import RecordingMemo
from .monitor import InputMonitor, monitored_channels
from .recording import Recording
from .redundancy import (
    AY_MAX_MPS2,
    CAL_WINDOW_S,
    R_A,
    R_B,
    R_CALM,
    R_CONS,
    R_D,
    R_DRHO_F,
    R_DRHO_R,
    R_M,
    R_RAW_F,
    R_RAW_R,
    R_STEP,
    R_VB_F,
    R_VB_R,
    R_XF,
    R_XR,
    UNFITTED,
    V_CAL_MPS,
    MonitorThresholds,
    wheel_yaw_rates,
)
from .schema import WHEEL_SPEEDS

#: Each limit is MARGIN × this quantile of the residual's magnitude on the training drives.
QUANTILE = 0.9995
MARGIN = 1.25
#: Smallest limits: yaw residuals rad/s (0.02 ≈ 1.1°/s: an automotive gyro's bias over
#: temperature and time, beside the wheels' own errors), relative scales, a_y/v m/s². Tyres of one
#: size and wear differ in rolling radius by well under 1 %; a relative scale 2 % off (1 %
#: between the axles' means) is a wrong or deflated tyre, or a sensor's scale fault. The step
#: check's 0.01 rad/s: it sees a change within a drive, which a gyro's drift over temperature
#: does not make in seconds.
FLOORS = {"yaw_rear_radps": 0.02, "yaw_front_radps": 0.02, "axle_yaw_radps": 0.02,
          "axle_yaw_turn_radps": 0.02,
          "yaw_both_radps": 0.02, "yaw_step_radps": 0.01, "yaw_step_turn_radps": 0.01,
          "rho_rear_tol": 0.02, "rho_front_tol": 0.02, "consistency_mps2": 0.3}
#: Fewest calibration samples for a drive's mean to enter the priors, s.
MIN_DRIVE_CAL_S = 2.0
#: Fewest training samples where a residual is defined for its limit, s.
MIN_RESIDUAL_S = 60.0
#: The wheels' yaw rate must follow the gyro this closely on the training drives.
MIN_CORRELATION = 0.9

#: Each fitted limit: its residual's column, and where it holds (True: on gentle samples,
#: R_CALM = 1; False: in turns or braking; None: on every sample); where the drives hold too
#: few samples of that part, the limit of every sample (D: as it was before the parts), or
#: none (the step check in turns: its gentle samples say nothing of the tyres' slip)
_LIMITS: dict[str, tuple[int, bool | None]] = {
    "yaw_rear_radps": (R_A, None), "yaw_front_radps": (R_B, None),
    "axle_yaw_radps": (R_D, True), "axle_yaw_turn_radps": (R_D, False),
    "yaw_both_radps": (R_M, None), "yaw_step_radps": (R_STEP, True),
    "yaw_step_turn_radps": (R_STEP, False),
    "rho_rear_tol": (R_DRHO_R, None), "rho_front_tol": (R_DRHO_F, None)}
_NO_FALLBACK = ("yaw_step_turn_radps",)


def _residuals(recs: Sequence[Recording], vehicle: VehicleParams,
               thresholds: MonitorThresholds) -> list[NDArray[np.float64]]:
    return [InputMonitor(vehicle, r.meta.rate_hz, thresholds).run(r)[1] for r in recs]


def _limit(values: NDArray[np.float64], floor: float) -> float:
    return max(floor, MARGIN * float(np.quantile(np.abs(values), QUANTILE)))


def _drive_means(res: Sequence[NDArray[np.float64]], col: int, rate_hz: float
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Per drive with at least :data:`MIN_DRIVE_CAL_S` of them: the mean, variance and count
    of the calibration samples in column ``col``."""
    out = []
    for x in res:
        c = x[:, col]
        c = c[np.isfinite(c)]
        if len(c) >= MIN_DRIVE_CAL_S * rate_hz:
            out.append((float(c.mean()), float(c.var()), float(len(c))))
    a = np.array(out).reshape(-1, 3)
    return a[:, 0], a[:, 1], a[:, 2]


def _axle(res: Sequence[NDArray[np.float64]], gyro: Sequence[NDArray[np.float64]],
          raw: int, vb: int, rate_hz: float
          ) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """One axle against the gyro on the clean training drives, where its residual is defined:
    raw = (1 + κ)·r + ρ_i·vb (raw: its yaw rate with ρ = κ = 0, vb its regressor of ρ; ρ_i per
    drive; no intercept: where the speed varies little an intercept and ρ are one, and the
    checks online have none). κ from the variation within each drive (vb projected out, so a
    drive that turns one way at one speed does not mistake its ρ_i for κ), the samples beyond
    4 robust σ left out (wheel-speed glitches). Returns κ, and the ρ_i of the drives with at
    least :data:`MIN_DRIVE_CAL_S` of samples with their sampling variances."""
    parts = []
    for x, g in zip(res, gyro, strict=True):
        ok = np.isfinite(x[:, raw]) & np.isfinite(g)
        if ok.sum() >= MIN_DRIVE_CAL_S * rate_hz:
            parts.append((x[ok, raw] - g[ok], g[ok], x[ok, vb]))
    if sum(p[0].size for p in parts) < MIN_RESIDUAL_S * rate_hz:
        return 0.0, np.zeros(0), np.zeros(0)
    keep = [np.ones(p[0].size, dtype=bool) for p in parts]
    kappa = 0.0
    for _ in range(2):
        sxy = sxx = 0.0
        for (y, g, v), k in zip(parts, keep, strict=True):
            vv = float(v[k] @ v[k])
            y_p = y[k] - v[k] * float(v[k] @ y[k]) / vv
            g_p = g[k] - v[k] * float(v[k] @ g[k]) / vv
            sxy += float(g_p @ y_p)
            sxx += float(g_p @ g_p)
        kappa = sxy / sxx if sxx > 0.0 else 0.0
        e = [y - kappa * g - v * float(v @ (y - kappa * g)) / float(v @ v) for y, g, v in parts]
        all_e = np.concatenate(e)
        lim = 4.0 * 1.4826 * float(np.median(np.abs(all_e - np.median(all_e))))
        keep = [np.abs(ei) <= lim for ei in e]
    rho, var = [], []
    for (y, g, v), k in zip(parts, keep, strict=True):
        if k.sum() < MIN_DRIVE_CAL_S * rate_hz:
            continue
        z, vk = y[k] - kappa * g[k], v[k]
        sxx_i = float(vk @ vk)
        r_i = float(vk @ z) / sxx_i
        rho.append(r_i)
        var.append(float(np.var(z - r_i * vk)) / sxx_i)
    return kappa, np.array(rho), np.array(var)


def _online_variance(res: Sequence[NDArray[np.float64]], col: int) -> float:
    """The variance of one online calibration sample (column ``col``) within a drive."""
    parts = [x[np.isfinite(x[:, col]), col] for x in res]
    parts = [p for p in parts if p.size >= 2]
    if not parts:
        return math.nan
    return float(np.average([p.var() for p in parts], weights=[p.size for p in parts]))


def _weight(rho: NDArray[np.float64], var: NDArray[np.float64], online_var: float) -> float | None:
    """The prior's weight in online samples: one online sample's variance over the variance
    of the scale between drives (that of their estimates less their sampling variance)."""
    if rho.size < 2 or not math.isfinite(online_var):
        return None
    between = float(np.var(rho, ddof=1) - np.mean(var))
    return online_var / max(between, 1e-12)


def _priors(res: Sequence[NDArray[np.float64]], gyro: Sequence[NDArray[np.float64]],
            rate_hz: float) -> dict[str, Any]:
    """The wheel-scale priors, track factors and the priors' weight (step 1 of the module
    docstring; the left-right scales and the track factors against the gyro, on the clean
    training drives; the front-rear scale from its online samples)."""
    out: dict[str, Any] = {}  # float fields of MonitorThresholds
    weights = []
    for side, raw, vb, col in (("rear", R_RAW_R, R_VB_R, R_XR), ("front", R_RAW_F, R_VB_F, R_XF)):
        kappa, rho, var = _axle(res, gyro, raw, vb, rate_hz)
        out[f"kappa_{side}"] = kappa
        out[f"rho_{side}"] = float(np.median(rho)) if rho.size else 0.0
        w = _weight(rho, var, _online_variance(res, col))
        if w is not None:
            weights.append(w)
    out["prior_samples"] = float(min(min(weights), CAL_WINDOW_S * rate_hz)) if weights else 0.0
    return out


def _correlation(recs: Sequence[Recording], vehicle: VehicleParams) -> float:
    """Correlation of the gyro with the rear wheels' yaw rate while moving (v > V_CAL)."""
    g, w = [], []
    for r in recs:
        moving = vehicle_speed(r, vehicle) > V_CAL_MPS
        rr, _ = wheel_yaw_rates(np.column_stack([r[k] for k in WHEEL_SPEEDS]),
                                np.asarray(r["steer_angle_rad"]), vehicle)
        ok = moving & np.isfinite(rr) & np.isfinite(r["yaw_rate_radps"])
        g.append(np.asarray(r["yaw_rate_radps"])[ok])
        w.append(rr[ok])
    a, b = np.concatenate(g), np.concatenate(w)
    if a.size < 3 or np.std(a) == 0 or np.std(b) == 0:
        return math.nan
    return float(np.corrcoef(a, b)[0, 1])


def fit_thresholds(recordings: Sequence[Recording], vehicle: VehicleParams) -> MonitorThresholds:
    """The input monitor's fitted part from clean training ``recordings`` of ``vehicle``
    (module docstring); :data:`~sideslip.signals.redundancy.UNFITTED` where none carries the
    monitored channels. Computed once per set of recordings and vehicle in a process
    (:data:`THRESHOLDS_MEMO`)."""
    return THRESHOLDS_MEMO.get(recordings, repr(vehicle),
                               lambda: _fit_thresholds(recordings, vehicle))


#: :func:`fit_thresholds` per set of training drives (:mod:`.memo`): every observer fitted
#: on the same split fits the same limits (small values, but the entries hold their drives).
THRESHOLDS_MEMO: RecordingMemo[MonitorThresholds] = RecordingMemo("monitor limits", 3 << 28,
                                                                  max_entries=2)


def _fit_thresholds(recordings: Sequence[Recording], vehicle: VehicleParams
                    ) -> MonitorThresholds:
    recs = [r for r in recordings if len(r) >= 2 and monitored_channels(r.names)]
    if not recs:
        return UNFITTED
    rate = recs[0].meta.rate_hz
    hours = sum(len(r) for r in recs) / rate / 3600.0
    wheeled = [r for r in recs if r.has_wheel_speeds]
    open_ = MonitorThresholds(wheels=bool(wheeled), consistency_mps2=math.inf)
    cons_only = _residuals([r for r in recs if not r.has_wheel_speeds], vehicle, open_)
    why = ""
    if not wheeled:
        why = "the training drives have no wheel speeds"
    else:
        corr = _correlation(wheeled, vehicle)
        if not corr >= MIN_CORRELATION:
            why = (f"the rear wheels' yaw rate follows the gyro with correlation {corr:.2f} on "
                   f"the training drives (< {MIN_CORRELATION}): wheels swapped or track wrong?")
    if why:
        return MonitorThresholds(
            consistency_mps2=_consistency_limit(cons_only + _residuals(wheeled, vehicle, open_)),
            note=(f"fitted on {len(recs)} recordings ({hours:.2f} h): a_y/v limit only; "
                  f"wheel-speed checks off: {why}"))
    primed = dataclasses.replace(open_, **_priors(
        _residuals(wheeled, vehicle, open_), [np.asarray(r["yaw_rate_radps"]) for r in wheeled],
        rate))
    res = _residuals(wheeled, vehicle, primed)
    if sum(int(np.isfinite(x[:, R_D]).sum()) for x in res) < MIN_RESIDUAL_S * rate:
        # too few samples of the axles' disagreement within the tighter friction circle
        primed = dataclasses.replace(primed, axles_max_mps2=AY_MAX_MPS2)
        res = _residuals(wheeled, vehicle, primed)
    limits: dict[str, Any] = {}  # float fields of MonitorThresholds
    short = []
    for name, (col, calm) in _LIMITS.items():
        v = np.concatenate([x[:, col] for x in res])
        if calm is not None:
            # the limits of gentle samples and of turns apart, where the drives hold enough
            # of each; else the one of every sample for both
            part = np.concatenate([(x[:, R_CALM] == 1.0) == calm for x in res])
            if (np.isfinite(v[part]).sum() >= MIN_RESIDUAL_S * rate
                    or name in _NO_FALLBACK):
                v = v[part]
        v = v[np.isfinite(v)]
        if v.size < MIN_RESIDUAL_S * rate:
            short.append(name)
            limits[name] = math.inf
        else:
            limits[name] = _limit(v, FLOORS[name])
    limits["consistency_mps2"] = _consistency_limit([*res, *cons_only])
    note = (f"fitted on {len(recs)} recordings ({hours:.2f} h): limits {MARGIN:g} × the "
            f"{QUANTILE:g} quantile of the clean residuals; wheel-scale priors worth "
            f"{primed.prior_samples:.0f} samples")
    if short:
        note += f"; too few samples for {', '.join(short)} (those checks off)"
    return dataclasses.replace(primed, note=note, **limits)


def _consistency_limit(res: Sequence[NDArray[np.float64]]) -> float:
    """The a_y/v check's limit from the residuals ``res`` of the training drives."""
    cons = np.concatenate([x[:, R_CONS] for x in res]) if res else np.zeros(0)
    cons = cons[np.isfinite(cons)]
    if cons.size == 0:
        return UNFITTED.consistency_mps2
    # never looser than the fixed limit, set on clean data of every shared log and the
    # simulated set: a_y/v is the only check of a_y's bias
    return min(_limit(cons, FLOORS["consistency_mps2"]), UNFITTED.consistency_mps2)
