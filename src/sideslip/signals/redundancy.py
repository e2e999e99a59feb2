"""Analytical redundancy of the in-car sensors: the yaw rate three ways (the compiled
per-sample part of the input monitor, :mod:`sideslip.signals.monitor`).

Four wheel speeds measure the yaw rate a second way, independent of the gyro. A rigid body
whose wheels roll without longitudinal slip has, ISO 8855 (y left, r counter-clockwise)::

    rear axle (not steered):  w_rr − w_rl = r·b_r              → r_rear  = Δw_r / b_r
    front axle (angle δ):     w_fr − w_fl = r·b_f·cos δ        → r_front = Δw_f / (b_f cos δ)

(each wheel's velocity projected on its own heading; the front lateral terms (v_y + l_f r)
sin δ cancel in the difference; Ackermann and compliance angles do not, a little). Two
corrections make the wheels a reference to a fraction of the faults sought:

* a track factor κ per axle, Δw = b·(1 + κ)·r: the effective track (tyre contact), the
  gyro's scale, load transfer in turns; fitted once on the clean training drives against the
  gyro (a factor of r cannot take in a constant bias);
* the relative scale ρ of an axle's wheels (ρ_r = s_rr − s_rl, ρ_f = s_fr − s_fl): tyres of a
  few per mille different radius add ρ·v/b to the wheels' yaw rate, 0.04 rad/s at 10 m/s for
  0.6 %, as much as the faults sought. It is calibrated on every drive, causally, against a
  reference that is not the gyro, r_ref = a_y/v, on gentle straight-ish driving (v >
  :data:`V_CAL_MPS`, |a_lat| < :data:`AY_CAL_MPS2`, |δ| < :data:`DELTA_CAL_RAD`, |a_x| <
  :data:`AX_CAL_MPS2`, no wheel or a_y fault flagged)::

      x_r = (Δw_r − b_r(1 + κ_r)·a_y/v) / w̄_r,     x_f = (Δw_f − b_f(1 + κ_f) cos δ·a_y/v) / w̄_f

  each a mean weighted by (v/:data:`V_REF_MPS`)⁴ (an a_y error e adds b·e/v² to x), from the
  fitted prior (weight :attr:`MonitorThresholds.prior_samples`) over the drive's first
  :data:`CAL_WINDOW_S` seconds of such samples, then a moving mean of that length; each
  innovation clipped to ±:data:`CAL_CLIP`. A gyro bias never enters it, so it cannot absorb
  one, from the drive's first metre on; an a_y bias would (b·b_a/v² per sample), which the
  a_y/v check (``IMU_CONSISTENCY``) pauses it for.

The residuals, each a causal mean over :data:`TAU_FAST_S` (each sample's innovation clipped
to ±:data:`YAW_CLIP_RADPS`: a wheel-speed glitch moves it little, a fault fully) of the samples
where it is defined, held elsewhere::

    A = r − r_rear,     B = r − r_front,     D = r_front − r_rear     (M = (A + B)/2)

defined while v > :data:`V_MIN_MPS` and the tyres are far from slipping: within a friction
circle, hypot(peak of |a_lat|, smoothed |a_x|) < :data:`AY_MAX_MPS2` (the peak of the wheels'
v·r_rear, decaying over :data:`TAU_PEAK_S`: braking in a turn slips the rear wheels apart), the
smoothed |a_x| below :data:`AX_MAX_MPS2` on a non-driven axle and :data:`AX_CAL_MPS2` on a
driven one; B and D also |δ| < :data:`DELTA_MAX_RAD`, D within a tighter circle
(:attr:`MonitorThresholds.axles_max_mps2`, read on the median of three |a_lat|, each
axle's v·r and a_y, so that a wheel's own scale fault does not close it: the steered front
wheels' slip and Ackermann angles part the axles in turns); an axle with a wheel flagged by the gross wheel
check is left out. Their signatures (b_r ≈ b_f = b, v the speed)::

    fault                    A          B          D
    gyro bias c              c          c          0
    RL (RR) scale +s        ±s·v/b      0         ±s·v/b
    FL (FR) scale +s         0         ±s·v/b     ∓s·v/b

So :data:`YAW_RATE` is raised where |A| or |M|, M = (A + B)/2 the gyro against both axles
(their errors partly independent, so its limit is lower), passes its limit while the axles
agree (|D| within its limit): the rear axle, which is not steered, is the reference, the
front confirms the wheels are healthy and, where both are defined, lowers the noise; with a
front wheel flagged by the gross check A alone decides, with a rear one B.
:data:`WHEEL_SCALE` is raised where the axles disagree (|D|), or where a calibrated ρ has
left the range of the training drives (a scale fault present from the drive's start,
which the calibration took in); while |D| is beyond its limit the calibration pauses (for at
most :data:`FREEZE_MAX_S`). No flag of A, B, M or D is raised before the calibration has
gathered :data:`WARM_S` seconds of weight, prior included.

**The step check** sees a change of the gyro from the drive's first seconds, before the
calibration is warm (the simulated set draws every run's tyres afresh: a relative scale 0.6 %
off reads as 0.07 rad/s at 20 m/s, so A waits for the calibration). On the rear axle, with
u = w̄_r/(b_r(1 + κ_r)) and y = r − Δw_r/(b_r(1 + κ_r)), a healthy drive has::

    y = c − ρ_r·u + noise        (c the gyro's bias and what κ leaves; ρ_r the tyres' scale)

both constant over a drive. A baseline fits (c, ρ_r) by weighted least squares over the
drive's own past (exponential memory :data:`TAU_BASE_S`; each second one measurement of
variance :data:`STEP_NOISE_RADPS`²; priors c ~ N(0, :data:`STEP_SD_C_RADPS`²), ρ_r ~
N(prior, :data:`STEP_SD_RHO`²)); the statistic is the causal :data:`TAU_FAST_S` mean of the
innovation y − (ĉ − ρ̂_r·u), counted only where the baseline's standard error at this u is
below :data:`STEP_SE_MAX_RADPS` (enough data at this speed: no extrapolation from a start at
walking pace to 15 m/s). A sample beyond the limit does not enter the baseline (for at most
:data:`FREEZE_MAX_S`), so a fault is not taken in. It raises :data:`YAW_RATE` beyond its
limit while the axles agree (|D| < :data:`STEP_AGREE` × the statistic, where both axles are
seen: a rear wheel's fault moves D as much as A; a gyro step leaves D). Its limit is
fitted apart for gentle samples (:data:`CALM_S` after the last one of a turn or of braking:
|a_lat| peak ≥ :data:`AY_CAL_MPS2` or |a_x| ≥ :data:`AX_CAL_MPS2`) and for turns, whose
residual the tyres' slip and load transfer widen; so is D's. It cannot see a bias present
from the drive's start (the baseline's c takes it in): that is the calibrated A's part.

Every limit is fitted on clean training drives (:mod:`sideslip.signals.monitor_fit`) and
stored with the fitted observer (:class:`MonitorThresholds`); an unfitted monitor runs none
of these checks.

What they cannot see: a gyro bias below the yaw limits (a step below the step check's, a
bias present from the start below A's and M's); a fault while the car stands or
drives at the limit (the residuals hold their value there); a scale fault on both wheels of
an axle alike, or on all four (only a GNSS speed shows it: :mod:`sideslip.identify`); and
which wheel of a disagreeing axle it is.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError
from ..vehicle.presets import VehicleParams

#: The yaw-rate bit of the input monitor: the gyro disagrees with the wheel speeds' yaw rate.
YAW_RATE = 128
#: One axle's wheels disagree with the other's (a wheel's scale off by a few %), or a wheel
#: scale calibrated on the drive left the training drives' range.
WHEEL_SCALE = 256

#: Time constant of the residuals' causal mean, s.
TAU_FAST_S = 1.0
#: Length of the wheel scales' per-drive calibration (its running mean, then moving mean), s.
CAL_WINDOW_S = 60.0
#: Calibration time (prior included) before the wheel checks raise a flag, s.
WARM_S = 10.0
#: While the axles disagree (|D| beyond its limit) the calibration pauses, for at most this
#: long, s: a fault is not taken in, and a disagreement of the calibration's own making
#: does not lock it (a fault that lasts longer is taken in, and then left to the ρ limits).
FREEZE_MAX_S = 30.0
#: Largest innovation of one sample in the yaw residuals' means (clipped beyond), rad/s: a
#: wheel-speed glitch moves them little, a fault (a step) fully.
YAW_CLIP_RADPS = 0.1
#: Largest innovation of one calibration sample (clipped beyond), relative.
CAL_CLIP = 0.02
#: Where the residuals are defined: speed, the friction circle hypot(|a_lat|, |a_x|) (the
#: wheels' v·r; |a_x| its causal mean over :data:`TAU_AX_S`: accelerometers of series cars
#: are noisy; below :data:`AX_MAX_MPS2` on a non-driven axle, :data:`AX_CAL_MPS2` on a driven
#: one, whose wheels slip under drive as well), |δ|; D within the tighter circle
#: :data:`AY_FRONT_MAX_MPS2` (unless the training drives have too few samples there).
V_MIN_MPS = 4.0
AY_MAX_MPS2 = 4.0
AY_FRONT_MAX_MPS2 = 3.0
AX_MAX_MPS2 = 4.0
DELTA_MAX_RAD = 0.35
TAU_AX_S = 0.5
#: Decay time of the |a_lat| peak the gates read, s.
TAU_PEAK_S = 2.0
#: Where the wheel scales are calibrated against a_y/v.
V_CAL_MPS = 5.0
#: The speed at which one calibration sample weighs one sample (weights (v/V_REF)⁴), m/s.
V_REF_MPS = 10.0
AY_CAL_MPS2 = 1.5
AX_CAL_MPS2 = 1.5
DELTA_CAL_RAD = 0.15
#: The step check (module docstring): the baseline's memory, s; the noise of one second of
#: the rear residual y, rad/s (each second of samples one independent measurement); the
#: priors of the baseline, c ~ N(0, :data:`STEP_SD_C_RADPS`²) (gyro bias and track factor
#: left over) and ρ_r ~ N(prior, :data:`STEP_SD_RHO`²) (the spread of tyres' radii, 0.4 %
#: a wheel); its largest standard error at the sample's speed for the check to count, rad/s;
#: and the share of the limit beyond which a sample no longer enters the baseline.
TAU_BASE_S = 60.0
STEP_NOISE_RADPS = 0.01
STEP_SD_C_RADPS = 0.01
STEP_SD_RHO = 0.0058
STEP_SE_MAX_RADPS = 0.008
STEP_GUARD = 1.0
#: The step check flags the gyro only while |D| is below this share of its statistic.
STEP_AGREE = 0.5
#: The step check's gentle limit holds once its mean has held gentle samples only: this long
#: after the last sample of a turn or of braking, s.
CALM_S = 2.0 * TAU_FAST_S

# wheel bits of wheel_outliers (schema order fl, fr, rl, rr)
_FL, _FR, _RL, _RR = 1, 2, 4, 8

# ---- the state of the redundancy checks (a slice of the monitor's state), by field
# S_SCALE counts the samples the axles have disagreed for; S_AX is the smoothed a_x, S_PEAK
# the decaying peak of |a_lat|
# S_S1 .. S_SUY the step check's baseline sums (weight, Σu, Σu², Σy, Σu·y), S_STEP its
# statistic, S_N_STEP the samples it has been beyond its limit for, S_CALM the samples since
# the last one of a turn or of braking (the |a_lat| peak beyond AY_CAL_MPS2, |a_x| beyond
# AX_CAL_MPS2), S_PEAK_MIN the decaying peak of the median of three |a_lat| (the axles', a_y)
(S_RHO_R, S_RHO_F, S_N_CAL, S_A, S_B, S_D, S_SCALE, S_AX, S_PEAK, S_S1, S_SU, S_SUU, S_SY,
 S_SUY, S_STEP, S_N_STEP, S_CALM, S_PEAK_MIN) = range(18)
N_STATE = 18

# ---- the per-sample residual outputs (for fitting and diagnostics), by column; NaN where
# the residual is not defined at that sample
# the calibration samples x_r, x_f, x_a; where A (B) is defined, the axle's yaw rate with
# neither scale nor track factor (ρ = κ = 0) and its regressor of ρ, w̄/b (w̄/(b cos δ)) (for
# fitting the priors on clean training drives, against the gyro: online the gyro is never a
# reference)
# R_STEER: the steering check's 2 s mean of δ − L·r/v − K·a_y (the offset it sees), written
# by the monitor while moving (the substitutes of :mod:`sideslip.signals.substitute` read it)
# R_STEP: the step check's statistic where its baseline is determined at the sample's speed;
# R_CALM: 1 where the sample is gentle (no turn or braking for CALM_S: the gentle limits
# hold), 0 where not
(R_A, R_B, R_D, R_DRHO_R, R_DRHO_F, R_CONS, R_XR, R_XF, R_RAW_R, R_RAW_F, R_VB_R,
 R_VB_F, R_M, R_STEER, R_STEP, R_CALM) = range(16)
N_RESIDUALS = 16

# ---- the parameter vector of the compiled checks, by field
(P_ON, P_BR, P_BF, P_DT, P_RHO_R, P_RHO_F, P_N0, P_T_A, P_T_B, P_T_D, P_T_RHO_R,
 P_T_RHO_F, P_T_CONS, P_KAPPA_R, P_KAPPA_F, P_AX_FRONT, P_AX_REAR, P_T_M, P_T_STEP,
 P_T_STEP_TURN, P_T_D_TURN, P_AXLES_MAX) = range(22)
N_PARAMS = 22


@dataclass(frozen=True)
class MonitorThresholds:
    """The input monitor's fitted part: wheel-scale priors and residual thresholds (SI).

    Fitted on clean training drives by :func:`sideslip.signals.monitor_fit.fit_thresholds`,
    stored with a fitted observer (artifact ``info["monitor"]``, ONNX metadata ``monitor``)
    so that batch, streaming and an exported file flag the same samples."""

    #: Whether the wheel-speed checks run (fitted on drives with four wheel speeds).
    wheels: bool = False
    #: Prior relative wheel scales: s_rr − s_rl, s_fr − s_fl.
    rho_rear: float = 0.0
    rho_front: float = 0.0
    #: Weight of the priors, in calibration samples (0: learnt afresh on every drive).
    prior_samples: float = 0.0
    #: Effective track factors: Δw = b·(1 + κ)·r (tyre contact, the gyro's scale, load
    #: transfer in turns), rear and front.
    kappa_rear: float = 0.0
    kappa_front: float = 0.0
    #: Limits of the residuals A = r − r_rear, B = r − r_front, D = r_front − r_rear (rad/s);
    #: D's on gentle driving, and in turns (a steered, driven front axle slips and its wheels
    #: turn at angles apart from δ).
    yaw_rear_radps: float = math.inf
    yaw_front_radps: float = math.inf
    axle_yaw_radps: float = math.inf
    axle_yaw_turn_radps: float = math.inf
    #: D is defined within this friction circle, hypot(|a_lat| peak, |a_x|) < it, m/s²:
    #: :data:`AY_FRONT_MAX_MPS2`, or :data:`AY_MAX_MPS2` where the training drives hold too
    #: few samples within the tighter one (a car driven at its limit).
    axles_max_mps2: float = AY_FRONT_MAX_MPS2
    #: Limit of M = (A + B)/2, the gyro against both axles, rad/s.
    yaw_both_radps: float = math.inf
    #: Limits of the step check's statistic (the gyro against the rear axle, less the drive's
    #: own baseline of that residual), rad/s: on gentle driving (the |a_lat| peak below
    #: AY_CAL_MPS2) and in turns (the tyres' slip and load transfer add to the residual).
    yaw_step_radps: float = math.inf
    yaw_step_turn_radps: float = math.inf
    #: Limits of the calibrated relative scales' distance from the priors.
    rho_rear_tol: float = math.inf
    rho_front_tol: float = math.inf
    #: Limit of the 2 s mean of a_y − v·r, m/s² (the a_y/v check; 1.2 unfitted).
    consistency_mps2: float = 1.2
    #: Where the numbers come from, in words.
    note: str = "not fitted: fixed a_y/v limit, no wheel-speed checks"

    def to_dict(self) -> dict[str, Any]:
        """JSON-able (infinite limits as None)."""
        return {k: (None if isinstance(v, float) and math.isinf(v) else v)
                for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any], origin: str = "dict") -> MonitorThresholds:
        known = {f.name: f for f in fields(cls)}
        unknown = set(d) - set(known)
        if unknown:
            raise ConfigError(f"{origin}: unknown input-monitor field(s) {sorted(unknown)}; "
                              f"known: {sorted(known)}")
        kw: dict[str, Any] = {}
        if "axle_yaw_radps" in d and "axle_yaw_turn_radps" not in d:
            # fitted before D had a limit of its own in turns, and a circle of its own
            kw["axle_yaw_turn_radps"] = math.inf if d["axle_yaw_radps"] is None \
                else float(d["axle_yaw_radps"])
            kw["axles_max_mps2"] = AY_MAX_MPS2
        for k, v in d.items():
            if k in ("wheels", "note"):
                kw[k] = bool(v) if k == "wheels" else str(v)
            else:
                kw[k] = math.inf if v is None else float(v)
        return cls(**kw)

    def params(self, vehicle: VehicleParams, rate_hz: float) -> NDArray[np.float64]:
        """The parameter vector of the compiled checks (fields ``P_*``)."""
        p = np.zeros(N_PARAMS)
        p[P_ON] = 1.0 if self.wheels else 0.0
        p[P_BR], p[P_BF] = vehicle.track_rear_m, vehicle.track_front_m
        p[P_DT] = 1.0 / rate_hz
        p[P_RHO_R], p[P_RHO_F] = self.rho_rear, self.rho_front
        p[P_N0] = self.prior_samples
        p[P_T_A], p[P_T_B] = self.yaw_rear_radps, self.yaw_front_radps
        p[P_T_D] = self.axle_yaw_radps
        p[P_T_D_TURN] = self.axle_yaw_turn_radps
        p[P_AXLES_MAX] = self.axles_max_mps2
        p[P_T_M] = self.yaw_both_radps
        p[P_T_STEP] = self.yaw_step_radps
        p[P_T_STEP_TURN] = self.yaw_step_turn_radps
        p[P_T_RHO_R], p[P_T_RHO_F] = self.rho_rear_tol, self.rho_front_tol
        p[P_T_CONS] = self.consistency_mps2
        p[P_KAPPA_R], p[P_KAPPA_F] = self.kappa_rear, self.kappa_front
        # a driven axle's wheels slip under drive as well as under braking
        p[P_AX_FRONT] = AX_CAL_MPS2 if vehicle.driven_axle in ("front", "all") else AX_MAX_MPS2
        p[P_AX_REAR] = AX_CAL_MPS2 if vehicle.driven_axle in ("rear", "all") else AX_MAX_MPS2
        return p


#: The monitor of an observer that was not fitted.
UNFITTED = MonitorThresholds()


def initial_state(thresholds: MonitorThresholds) -> NDArray[np.float64]:
    """The redundancy checks' state at the start of a drive (fields ``S_*``)."""
    s = np.zeros(N_STATE)
    s[S_RHO_R], s[S_RHO_F] = thresholds.rho_rear, thresholds.rho_front
    return s


@numba.njit(cache=True)
def wheel_outliers(w_fl: float, w_fr: float, w_rl: float, w_rr: float) -> int:
    """Wheels (bits 1 fl, 2 fr, 4 rl, 8 rr) that differ from the median of the four by more
    than max(1 m/s, 15 %): frozen or dropped (the monitor's gross wheel check)."""
    # median of four without allocating: the two middle values of the sorted four are
    # max(min(w0, w1), min(w2, w3)) and min(max(w0, w1), max(w2, w3))
    med = 0.5 * (max(min(w_fl, w_fr), min(w_rl, w_rr)) + min(max(w_fl, w_fr), max(w_rl, w_rr)))
    tol = max(1.0, 0.15 * med)
    out = 0
    if abs(w_fl - med) > tol:
        out |= _FL
    if abs(w_fr - med) > tol:
        out |= _FR
    if abs(w_rl - med) > tol:
        out |= _RL
    if abs(w_rr - med) > tol:
        out |= _RR
    return out


@numba.njit(cache=True)
def rear_yaw_rate(w_rl: float, w_rr: float, rho: float, kappa: float, track_m: float) -> float:
    """Yaw rate of the rear wheel speeds, rad/s: (w_rr − w_rl − ρ·w̄) / (b_r (1 + κ)), ρ =
    s_rr − s_rl their relative scale, κ the track factor (module docstring)."""
    return (w_rr - w_rl - rho * 0.5 * (w_rl + w_rr)) / (track_m * (1.0 + kappa))


@numba.njit(cache=True)
def front_yaw_rate(w_fl: float, w_fr: float, delta: float, rho: float, kappa: float,
                   track_m: float) -> float:
    """Yaw rate of the front wheel speeds at road-wheel angle δ, rad/s:
    (w_fr − w_fl − ρ·w̄) / (b_f (1 + κ) cos δ), ρ = s_fr − s_fl."""
    return (w_fr - w_fl - rho * 0.5 * (w_fl + w_fr)) / (track_m * (1.0 + kappa) * math.cos(delta))


@numba.njit(cache=True)
def _clip(x: float, lim: float) -> float:
    return min(max(x, -lim), lim)


@numba.njit(cache=True)
def put_residual(res: NDArray[np.float64] | None, row: int, j: int, value: float) -> None:
    """``res[row, j] = value``; nothing where ``res`` is None (compiled away there: numba
    prunes the branch for a None argument, so the bits-only kernels write no residual)."""
    if res is not None:
        res[row, j] = value


@numba.njit(cache=True)
def clear_residuals(res: NDArray[np.float64] | None, row: int) -> None:
    """Row ``row`` of ``res`` NaN (nothing where ``res`` is None)."""
    if res is not None:
        for j in range(res.shape[1]):
            res[row, j] = np.nan


@numba.njit(cache=True)
def redundancy_bits(ax: float, ay: float, r: float, d: float, v: float,  # noqa: PLR0913
                    w_fl: float, w_fr: float, w_rl: float, w_rr: float, moving: bool,
                    ay_suspect: bool, s: NDArray[np.float64], p: NDArray[np.float64],
                    res: NDArray[np.float64] | None, row: int) -> int:
    """:data:`YAW_RATE` and :data:`WHEEL_SCALE` of one finite sample with four wheel speeds
    (the module docstring), advancing the state ``s`` (fields ``S_*``) with parameters ``p``
    (``P_*``); ``ay_suspect``: the a_y/v check is raised (no calibration against a_y then).
    Writes the residuals (``R_*``; NaN where undefined) into row ``row`` of ``res``
    (:func:`put_residual`; None: the bits alone). Called where the
    checks are on (``p[P_ON]``, a fitted monitor): the monitor decides that, and writes NaN
    residuals where they are off."""
    clear_residuals(res, row)
    dt = p[P_DT]
    alpha = dt / (TAU_FAST_S + dt)
    n_cal_max = CAL_WINDOW_S / dt
    bad = wheel_outliers(w_fl, w_fr, w_rl, w_rr) if moving else 0
    front_ok = (bad & (_FL | _FR)) == 0
    rear_ok = (bad & (_RL | _RR)) == 0
    m_f = 0.5 * (w_fl + w_fr)
    m_r = 0.5 * (w_rl + w_rr)
    cd = math.cos(d)
    r_rear = rear_yaw_rate(w_rl, w_rr, s[S_RHO_R], p[P_KAPPA_R], p[P_BR])
    r_front = front_yaw_rate(w_fl, w_fr, d, s[S_RHO_F], p[P_KAPPA_F], p[P_BF])
    # the gates read the lateral acceleration of the wheels, v·r_rear (v·r_front where a rear
    # wheel is flagged): as clean as the wheel speeds, where a_y may be noisy, and not the gyro
    a_lat = v * (r_rear if rear_ok else r_front)
    # the axles' comparison and the choice of the gentle limits read the median of three
    # measures of |a_lat|, each axle's v·r and a_y: one wheel's scale fault (3 % at 14 m/s
    # reads as 0.26 rad/s, 3.7 m/s²) must not close the gates of the check that is to see it,
    # nor a front axle that reads low at the tyres' limit (understeer) open them
    if rear_ok and front_ok:
        a1, a2, a3 = abs(v * r_rear), abs(v * r_front), abs(ay)
        a_min = max(min(a1, a2), min(max(a1, a2), a3))
    else:
        a_min = abs(a_lat)
    # a tyre that was near its limit a moment ago is still slipping: the gates read the peak
    # of |a_lat|, decaying over TAU_PEAK_S
    s[S_PEAK] = max(abs(a_lat), s[S_PEAK] * math.exp(-dt / TAU_PEAK_S))
    peak = s[S_PEAK]
    s[S_PEAK_MIN] = max(a_min, s[S_PEAK_MIN] * math.exp(-dt / TAU_PEAK_S))
    peak_min = s[S_PEAK_MIN]
    s[S_AX] += dt / (TAU_AX_S + dt) * (ax - s[S_AX])
    ax_s = abs(s[S_AX])
    s[S_CALM] = s[S_CALM] + 1.0 if peak_min < AY_CAL_MPS2 and ax_s < AX_CAL_MPS2 else 0.0
    calm = s[S_CALM] * dt >= CALM_S
    put_residual(res, row, R_CALM, 1.0 if calm else 0.0)
    # ---- calibration of the relative scales against a_y/v (never against the gyro)
    if (front_ok and rear_ok and v > V_CAL_MPS and peak < AY_CAL_MPS2
            and ax_s < AX_CAL_MPS2 and abs(d) < DELTA_CAL_RAD and m_f > 0.0 and m_r > 0.0
            and not ay_suspect and not 0.0 < s[S_SCALE] < FREEZE_MAX_S / dt):
        r_ref = ay / v
        xr = (w_rr - w_rl - p[P_BR] * (1.0 + p[P_KAPPA_R]) * r_ref) / m_r
        xf = (w_fr - w_fl - p[P_BF] * (1.0 + p[P_KAPPA_F]) * cd * r_ref) / m_f
        put_residual(res, row, R_XR, xr)
        put_residual(res, row, R_XF, xf)
        # weighted by (v/V_REF)⁴, the inverse variance of x where an error e of a_y (a bias,
        # a banked road, the roll's gravity) dominates: it adds b·e/v² to x; and the faster
        # samples are where an error of ρ matters most (it adds ρ·v/b to the yaw rate)
        wt = (v / V_REF_MPS) ** 4
        s[S_N_CAL] += wt
        k = min(p[P_N0] + s[S_N_CAL], n_cal_max)
        s[S_RHO_R] += wt * _clip(xr - s[S_RHO_R], CAL_CLIP) / k
        s[S_RHO_F] += wt * _clip(xf - s[S_RHO_F], CAL_CLIP) / k
    # ---- residuals: causal means over the samples where each is defined
    usable = v > V_MIN_MPS and math.hypot(peak, ax_s) < AY_MAX_MPS2
    rear = usable and rear_ok and ax_s < p[P_AX_REAR]
    front = usable and front_ok and ax_s < p[P_AX_FRONT] and abs(d) < DELTA_MAX_RAD and m_f > 0.0
    r_rear = rear_yaw_rate(w_rl, w_rr, s[S_RHO_R], p[P_KAPPA_R], p[P_BR])
    r_front = front_yaw_rate(w_fl, w_fr, d, s[S_RHO_F], p[P_KAPPA_F], p[P_BF])
    if rear:
        put_residual(res, row, R_RAW_R, rear_yaw_rate(w_rl, w_rr, 0.0, 0.0, p[P_BR]))
        put_residual(res, row, R_VB_R, m_r / p[P_BR])
    if front:
        put_residual(res, row, R_RAW_F, front_yaw_rate(w_fl, w_fr, d, 0.0, 0.0, p[P_BF]))
        put_residual(res, row, R_VB_F, m_f / (p[P_BF] * cd))
    if rear:
        s[S_A] += alpha * _clip((r - r_rear) - s[S_A], YAW_CLIP_RADPS)
    if front:
        s[S_B] += alpha * _clip((r - r_front) - s[S_B], YAW_CLIP_RADPS)
    both = rear and front
    # the axles' disagreement only within a tighter friction circle: the steered front
    # wheels' slip angles and Ackermann angles grow with |a_lat| and part them from the rear
    axles = both and math.hypot(peak_min, ax_s) < p[P_AXLES_MAX]
    if axles:
        s[S_D] += alpha * _clip((r_front - r_rear) - s[S_D], YAW_CLIP_RADPS)
    warm = p[P_N0] + s[S_N_CAL] >= WARM_S / dt
    if warm:
        if rear:
            put_residual(res, row, R_A, s[S_A])
        if front:
            put_residual(res, row, R_B, s[S_B])
        if axles:
            put_residual(res, row, R_D, s[S_D])
        if both:
            put_residual(res, row, R_M, 0.5 * (s[S_A] + s[S_B]))
        put_residual(res, row, R_DRHO_R, s[S_RHO_R] - p[P_RHO_R])
        put_residual(res, row, R_DRHO_F, s[S_RHO_F] - p[P_RHO_F])
    f = 0
    scale = False
    if warm and moving:
        if front_ok and rear_ok:
            scale = abs(s[S_D]) > (p[P_T_D] if calm else p[P_T_D_TURN])
            if (abs(s[S_A]) > p[P_T_A] or abs(0.5 * (s[S_A] + s[S_B])) > p[P_T_M]) \
                    and not scale:
                f |= YAW_RATE
        elif rear_ok:
            if abs(s[S_A]) > p[P_T_A]:
                f |= YAW_RATE
        elif front_ok and abs(s[S_B]) > p[P_T_B]:
            f |= YAW_RATE
        if (scale or abs(s[S_RHO_R] - p[P_RHO_R]) > p[P_T_RHO_R]
                or abs(s[S_RHO_F] - p[P_RHO_F]) > p[P_T_RHO_F]):
            f |= WHEEL_SCALE
    s[S_SCALE] = s[S_SCALE] + 1.0 if scale else 0.0
    step = _yaw_step(r, rear_yaw_rate(w_rl, w_rr, 0.0, p[P_KAPPA_R], p[P_BR]),
                     m_r / (p[P_BR] * (1.0 + p[P_KAPPA_R])), s, p, res, row) if rear \
        else s[S_N_STEP] > 0.0  # held where the residual is not defined, as A is
    # a gyro step moves A and B alike and leaves D; a rear wheel's fault moves D as much as
    # A: the step is the gyro's only while the axles agree (where both have been seen)
    agree = not (front_ok and rear_ok) or abs(s[S_D]) < STEP_AGREE * abs(s[S_STEP])
    if step and moving and not scale and agree:
        f |= YAW_RATE
    return f


@numba.njit(cache=True)
def _yaw_step(r: float, r_rear0: float, u: float, s: NDArray[np.float64],
              p: NDArray[np.float64], res: NDArray[np.float64] | None, row: int) -> bool:
    """The step check of one sample where the rear residual is defined (module docstring):
    y = r − r_rear0 (r_rear0 the rear axle's yaw rate with ρ = 0), u = w̄_r/(b_r(1 + κ_r)),
    y = c − ρ_r·u; advances the baseline sums and the statistic in ``s``; whether it is
    beyond its limit."""
    dt = p[P_DT]
    y = r - r_rear0
    wgt = dt  # one independent measurement a second, of variance STEP_NOISE_RADPS²
    pc = (STEP_NOISE_RADPS / STEP_SD_C_RADPS) ** 2
    pr = (STEP_NOISE_RADPS / STEP_SD_RHO) ** 2
    # the baseline, weighted least squares of (c, ρ) with the priors: H θ = g
    a11 = s[S_S1] + pc
    a12 = -s[S_SU]
    a22 = s[S_SUU] + pr
    b1 = s[S_SY]
    b2 = -s[S_SUY] + pr * p[P_RHO_R]
    det = a11 * a22 - a12 * a12
    c = (a22 * b1 - a12 * b2) / det
    rho = (a11 * b2 - a12 * b1) / det
    # its standard error at this u: σ·√(x H⁻¹ xᵀ), x = (1, −u)
    se = STEP_NOISE_RADPS * math.sqrt((a22 + 2.0 * u * a12 + u * u * a11) / det)
    s[S_STEP] += dt / (TAU_FAST_S + dt) * _clip(y - (c - rho * u) - s[S_STEP], YAW_CLIP_RADPS)
    lim = p[P_T_STEP] if s[S_CALM] * dt >= CALM_S else p[P_T_STEP_TURN]
    determined = se < STEP_SE_MAX_RADPS
    beyond = determined and abs(s[S_STEP]) > lim
    # a sample already half-way to the limit does not enter the baseline (a fault is not
    # taken in while it builds up), nor do those of a flag, for at most FREEZE_MAX_S
    if (not beyond and abs(s[S_STEP]) < STEP_GUARD * lim) or s[S_N_STEP] * dt > FREEZE_MAX_S:
        lam = math.exp(-dt / TAU_BASE_S)
        s[S_S1] = lam * s[S_S1] + wgt
        s[S_SU] = lam * s[S_SU] + wgt * u
        s[S_SUU] = lam * s[S_SUU] + wgt * u * u
        s[S_SY] = lam * s[S_SY] + wgt * y
        s[S_SUY] = lam * s[S_SUY] + wgt * u * y
    s[S_N_STEP] = s[S_N_STEP] + 1.0 if beyond else 0.0
    if determined:
        put_residual(res, row, R_STEP, s[S_STEP])
    return beyond


@numba.njit(cache=True)
def _wheel_yaw_rates(w: NDArray[np.float64], d: NDArray[np.float64], rho_r: float,
                     rho_f: float, kappa_r: float, kappa_f: float, br: float, bf: float
                     ) -> NDArray[np.float64]:
    out = np.empty((w.shape[0], 2))
    for i in range(w.shape[0]):
        out[i, 0] = rear_yaw_rate(w[i, 2], w[i, 3], rho_r, kappa_r, br)
        out[i, 1] = front_yaw_rate(w[i, 0], w[i, 1], d[i], rho_f, kappa_f, bf)
    return out


def wheel_yaw_rates(wheels: NDArray[np.float64], delta_rad: NDArray[np.float64],
                    vehicle: VehicleParams, thresholds: MonitorThresholds = UNFITTED
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(r_rear, r_front), rad/s, per sample of ``wheels`` ((n, 4) m/s, schema order fl, fr,
    rl, rr) and road-wheel angle ``delta_rad``, with the relative scales and track factors of
    ``thresholds``' priors (:func:`rear_yaw_rate`, :func:`front_yaw_rate`)."""
    out = _wheel_yaw_rates(np.ascontiguousarray(wheels, dtype=np.float64),
                           np.ascontiguousarray(delta_rad, dtype=np.float64),
                           thresholds.rho_rear, thresholds.rho_front, thresholds.kappa_rear,
                           thresholds.kappa_front, vehicle.track_rear_m, vehicle.track_front_m)
    return out[:, 0], out[:, 1]
