"""Sample selection and the regressions of vehicle identification (no reference sensor needed).

Per recording the in-car channels are smoothed (centred moving average of :data:`SMOOTH_S`, so
that noise neither decides which samples are steady nor biases the slopes much) and the samples
are sorted into

* **standstill**: speed below :data:`STANDSTILL_MPS`, where the yaw rate is zero, so its mean is
  the gyro's bias;
* **straight**: speed ≥ :data:`MIN_SPEED_MPS`, path curvature |r/v| below
  :data:`STRAIGHT_CURVATURE_PER_M` and |v·r| below :data:`STRAIGHT_AY_MPS2`;
* **quasi-steady**: speed ≥ :data:`MIN_SPEED_MPS`, |ṙ|, |d(v·r)/dt| and |v̇| small, so that
  v̇_y ≈ 0 and the lateral acceleration is the centripetal one, a_y = v·r.

The linear single-track model in steady state (ISO 8855 signs: δ, r, a_y positive to the
left; Gillespie, *Fundamentals of Vehicle Dynamics*, eq. 6-15)::

    δ = δ_0 + L·r/v + K·a_y,        K = m/L · (l_r/C_f − l_f/C_r)

(:mod:`sideslip.vehicle.steady_state`, the formula's home; identification takes its exact
kinematic form atan(L·r/v))

gives the steering offset δ_0 (straight driving, where the last two terms nearly vanish) and
the understeer gradient K (least squares over quasi-steady samples). a_y is taken as v·r, the
steady-state identity, rather than the accelerometer: a body-fixed accelerometer also reads
g·sin(roll) (about 7 % of a_y for a roll gradient of 4°/g) and its own bias and scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..signals.derived import speed_wheels, vehicle_speed
from ..signals.recording import Recording
from ..signals.schema import WHEEL_SPEEDS
from ..vehicle.presets import VehicleParams

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Window of the centred moving average applied before selection and regression, s.
SMOOTH_S = 0.5
#: Slowest speed used for the steering and cornering fits, m/s (below it L·r/v is noise).
MIN_SPEED_MPS = 5.0
#: Speed below which the car stands (the yaw rate is then zero), m/s.
STANDSTILL_MPS = 0.05
#: Straight driving: path curvature |r/v| below this (radius above 500 m), 1/m ...
STRAIGHT_CURVATURE_PER_M = 2.0e-3
#: ... and centripetal acceleration |v·r| below this, m/s².
STRAIGHT_AY_MPS2 = 0.3
#: Quasi-steady: |ṙ| below this, rad/s², ...
STEADY_YAW_ACC_RADPS2 = 0.03
#: ... |d(v·r)/dt| below this, m/s³, ...
STEADY_JERK_MPS3 = 0.3
#: ... and |v̇| below this, m/s² (no large drive or brake forces that load the tires).
STEADY_ACCEL_MPS2 = 1.0


@dataclass(frozen=True)
class Signals:
    """Smoothed quantities of one recording on its own time base (SI)."""

    t_s: FloatArray
    #: Speed from the in-car sensors (non-driven wheels or ``speed_mps``), m/s.
    v_mps: FloatArray
    #: Yaw rate, rad/s (gyro bias not removed).
    r_radps: FloatArray
    #: Logged road-wheel angle, rad.
    delta_rad: FloatArray
    #: v̇, m/s² (from ``ax_mps2`` where present, else the derivative of the speed).
    vdot_mps2: FloatArray
    #: ṙ, rad/s².
    rdot_radps2: FloatArray


def smooth(x: FloatArray, n: int) -> FloatArray:
    """Centred moving average over ``n`` samples (shorter at the ends), zero phase."""
    x = np.asarray(x, dtype=np.float64)
    if n <= 1 or x.size == 0:
        return x.copy()
    k = np.ones(n)
    num = np.convolve(np.nan_to_num(x), k, mode="same")
    den = np.convolve(np.isfinite(x).astype(np.float64), k, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        out = num / den
    out[~np.isfinite(x)] = np.nan
    return out


def signals(rec: Recording, vehicle: VehicleParams) -> Signals:
    """The smoothed speed, yaw rate, steering angle and their derivatives of ``rec``."""
    rec.require("yaw_rate_radps", "steer_angle_rad")
    n = max(1, int(round(SMOOTH_S * rec.meta.rate_hz)))
    t = np.asarray(rec.t_s)
    v = smooth(vehicle_speed(rec, vehicle), n)
    r = smooth(rec["yaw_rate_radps"], n)
    d = smooth(rec["steer_angle_rad"], n)
    ax = smooth(rec["ax_mps2"], n) if "ax_mps2" in rec else None
    if len(t) < 3:
        z = np.zeros_like(t)
        return Signals(t, v, r, d, z, z)
    vdot = ax if ax is not None else np.gradient(v, t)
    return Signals(t, v, r, d, vdot, np.gradient(r, t))


def standstill(s: Signals) -> BoolArray:
    return np.isfinite(s.v_mps) & (np.abs(s.v_mps) < STANDSTILL_MPS)


def straight(s: Signals, yaw_bias_radps: float) -> BoolArray:
    r = s.r_radps - yaw_bias_radps
    v = s.v_mps
    with np.errstate(invalid="ignore", divide="ignore"):
        return ((v >= MIN_SPEED_MPS) & (np.abs(r / v) < STRAIGHT_CURVATURE_PER_M)
                & (np.abs(v * r) < STRAIGHT_AY_MPS2) & np.isfinite(s.delta_rad))


def quasi_steady(s: Signals, yaw_bias_radps: float) -> BoolArray:
    r = s.r_radps - yaw_bias_radps
    a = s.v_mps * r
    jerk = np.gradient(a, s.t_s) if len(s.t_s) >= 3 else np.zeros_like(a)
    with np.errstate(invalid="ignore"):
        return ((s.v_mps >= MIN_SPEED_MPS) & (np.abs(s.rdot_radps2) < STEADY_YAW_ACC_RADPS2)
                & (np.abs(jerk) < STEADY_JERK_MPS3) & (np.abs(s.vdot_mps2) < STEADY_ACCEL_MPS2)
                & np.isfinite(s.delta_rad) & np.isfinite(a))


def correlation_factor(residuals: list[FloatArray], max_lag: int = 1000) -> float:
    """Variance inflation τ = 1 + 2 Σ ρ_k of serially correlated residuals (≥ 1).

    Neighbouring samples of a 50 Hz log are not independent; the standard error of a mean or a
    slope over n samples is σ·√(τ/n), not σ/√n. ρ_k is the autocorrelation at lag k, pooled over
    the contiguous runs in ``residuals``, summed until it first drops below 0.05.
    """
    runs = [np.asarray(x, dtype=np.float64) for x in residuals if len(x) > 1]
    if not runs:
        return 1.0
    var = sum(float(np.sum((x - x.mean()) ** 2)) for x in runs)
    if var <= 0:
        return 1.0
    tau = 1.0
    for k in range(1, max_lag):
        num = sum(float(np.sum((x[:-k] - x.mean()) * (x[k:] - x.mean()))) for x in runs
                  if len(x) > k)
        rho = num / var
        if rho < 0.05:
            break
        tau += 2.0 * rho
    return tau


def contiguous(mask: BoolArray) -> list[slice]:
    """The runs of True in ``mask`` as slices."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [slice(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


@dataclass(frozen=True)
class LinearFit:
    """y = X·θ by least squares with its covariance (inflated for serial correlation)."""

    theta: FloatArray
    cov: FloatArray
    n: int
    rms: float

    @property
    def sigma(self) -> FloatArray:
        # a rank-deficient X (a parameter the data do not fix) can leave round-off below 0
        return np.sqrt(np.maximum(np.diag(self.cov), 0.0))


def least_squares(x_runs: list[FloatArray], y_runs: list[FloatArray]) -> LinearFit:
    """Ordinary least squares over runs of samples (rows of X) with cov = τ·σ²(XᵀX)⁻¹."""
    x = np.concatenate(x_runs)
    y = np.concatenate(y_runs)
    theta, *_ = np.linalg.lstsq(x, y, rcond=None)
    res = y - x @ theta
    dof = max(1, len(y) - x.shape[1])
    s2 = float(res @ res) / dof
    tau = correlation_factor([yr - xr @ theta for xr, yr in zip(x_runs, y_runs, strict=True)])
    cov = tau * s2 * np.linalg.pinv(x.T @ x)
    return LinearFit(np.asarray(theta, dtype=np.float64), cov, len(y), float(np.sqrt(s2)))


def wheel_speed_channels(rec: Recording, vehicle: VehicleParams) -> tuple[str, ...]:
    """The wheels whose mean is the speed (:func:`sideslip.signals.derived.speed_wheels`),
    or () where the log has no wheel speeds."""
    return speed_wheels(vehicle) if rec.has(*WHEEL_SPEEDS) else ()
