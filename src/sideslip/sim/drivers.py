"""Closed-loop drivers: pure-pursuit path following with preview, and speed following.

The functions here are compiled (numba) and called by the integrator at the driver rate
(100 Hz, zero-order hold in between), so that many scenarios run in one compiled loop.

Path following (Coulter, *Implementation of the Pure Pursuit Path Tracking Algorithm*, CMU-RI-
TR-92-01, 1992) from the rear axle, with a speed-dependent look-ahead and a curvature feed-
forward that knows the car's understeer (a driver who has driven this car before)::

    L_d  = clip(L_0 + t_la v, L_min, L_max)
    δ    = atan(2 L sin η / L_d) + K_drv · v² · κ_path(preview)

η being the angle between the car's heading and the line from the rear axle to the look-ahead
point. Speed following is a proportional controller on the previewed speed profile with
acceleration limits. Driver parameters are plain arrays (layout ``D_*`` below).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ..vehicle.dynamics import PSI, VX, X_M, Y_M

FloatArray = NDArray[np.float64]

#: Spacing of the path points, m (paths are resampled to it by the scenario generator).
PATH_DS_M = 0.5

# driver parameter layout
(D_L0, D_TLA, D_LMIN, D_LMAX, D_KFF, D_KV, D_AMAX, D_AMIN, D_TPREV, D_RATE, D_TAU) = range(11)
ND = 11


#: The simulated car's linear understeer gradient as its drivers and the scenarios' steer
#: tables assume it, rad/(m/s²): the plant's computed gradient
#: (:meth:`~sideslip.vehicle.dynamics.PlantParams.linear_understeer_gradient_rad_per_mps2`,
#: 0.0033244685811742274 with the A6 plant's effective axle stiffnesses; the preset's
#: ``VehicleParams.understeer_gradient_rad_per_mps2`` is 0.0032525884955752226) rounded to two
#: significant digits. Rounded on purpose: the simulated data sets (and so the results on
#: them) were made with it, and the computed value changes every steer table; a test checks
#: that this is the plant's value rounded.
SIM_UNDERSTEER_GRADIENT_RAD_PER_MPS2 = 0.0033


@dataclass(frozen=True)
class DriverParams:
    """A driver's gains and limits (SI). Values are assumptions tuned for smooth tracking."""

    #: Look-ahead L_0 (m) and look-ahead time t_la (s), clipped to [L_min, L_max] (m).
    lookahead_base_m: float = 3.0
    lookahead_time_s: float = 0.65
    lookahead_min_m: float = 4.0
    lookahead_max_m: float = 45.0
    #: Understeer feed-forward K_drv, rad/(m/s²): the driver's estimate of the car's gradient.
    understeer_feedforward_rad_per_mps2: float = SIM_UNDERSTEER_GRADIENT_RAD_PER_MPS2
    #: Speed controller gain, 1/s, and acceleration limits, m/s².
    speed_gain_per_s: float = 0.8
    accel_max_mps2: float = 2.0
    accel_min_mps2: float = -3.5
    #: How far ahead (s) the speed profile is read.
    speed_preview_s: float = 1.2
    #: Steering-wheel rate limit, rad/s, and the driver's first-order lag, s.
    steer_rate_max_radps: float = math.radians(700.0)
    steer_lag_s: float = 0.08

    def to_array(self) -> FloatArray:
        return np.array([self.lookahead_base_m, self.lookahead_time_s, self.lookahead_min_m,
                         self.lookahead_max_m, self.understeer_feedforward_rad_per_mps2,
                         self.speed_gain_per_s, self.accel_max_mps2, self.accel_min_mps2,
                         self.speed_preview_s, self.steer_rate_max_radps, self.steer_lag_s],
                        dtype=np.float64)


@njit(cache=True)
def nearest_index(px: float, py: float, path_x: FloatArray, path_y: FloatArray, start: int,
                  window: int) -> int:
    """Index of the path point nearest (px, py), searched in [start − 20, start + window]."""
    n = path_x.shape[0]
    lo = max(start - 20, 0)
    hi = min(start + window, n)
    best = lo
    best_d = 1e300
    for j in range(lo, hi):
        dxp = path_x[j] - px
        dyp = path_y[j] - py
        d = dxp * dxp + dyp * dyp
        if d < best_d:
            best_d = d
            best = j
    return best


@njit(cache=True)
def pure_pursuit(x: FloatArray, path_x: FloatArray, path_y: FloatArray, path_k: FloatArray,
                 idx: int, lf: float, lr: float, dp: FloatArray) -> tuple[float, int]:
    """Road-wheel angle (rad) that follows the path, and the updated nearest index."""
    psi = x[PSI]
    v = max(x[VX], 0.0)
    c = math.cos(psi)
    s = math.sin(psi)
    rx = x[X_M] - lr * c
    ry = x[Y_M] - lr * s
    idx = nearest_index(rx, ry, path_x, path_y, idx, 200)
    n = path_x.shape[0]
    ld = min(max(dp[D_L0] + dp[D_TLA] * v, dp[D_LMIN]), dp[D_LMAX])
    j = min(idx + int(ld / PATH_DS_M), n - 1)
    tx = path_x[j] - rx
    ty = path_y[j] - ry
    dist = math.sqrt(tx * tx + ty * ty)
    if dist < 0.5:
        return 0.0, idx
    eta = math.atan2(ty, tx) - psi
    eta = math.atan2(math.sin(eta), math.cos(eta))
    L = lf + lr
    delta = math.atan(2.0 * L * math.sin(eta) / dist)
    # curvature feed-forward for the understeer (curvature averaged over the preview)
    jm = min(idx + int(0.5 * ld / PATH_DS_M), n - 1)
    delta += dp[D_KFF] * v * v * path_k[jm]
    return delta, idx


@njit(cache=True)
def speed_force(v: float, v_target: float, a_ff: float, m: float, resist_n: float,
                dp: FloatArray) -> float:
    """Longitudinal force demand, N: m·clip(k_v (v* − v) + a_ff) plus the resistances.

    ``v_target`` NaN means "pedals released" (coasting, force 0). Near standstill with a zero
    target the brake is held firmly.
    """
    if math.isnan(v_target):
        return 0.0
    if v_target < 0.05 and v < 0.5:
        return -0.3 * m * 9.81
    a = dp[D_KV] * (v_target - v) + a_ff
    a = min(max(a, dp[D_AMIN]), dp[D_AMAX])
    return m * a + resist_n
