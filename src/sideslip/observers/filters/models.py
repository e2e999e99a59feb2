"""The EKF's model on the dynamic bicycle model (DBM): the compiled rates, measurement and
Jacobians, the transition, noise, bounds and restarts, and the named parameters.

After G. Reina, A. Messina, "Vehicle dynamics estimation via augmented extended Kalman
filtering", Measurement 133 (2019) 383-395: a single-track (bicycle) model whose state is
augmented with the axle cornering stiffnesses, so that the filter estimates the motion states
and the tire parameters together from lateral acceleration and yaw rate.

The equations (f, h; linear and Pacejka tire) are written once, symbolically, in
:mod:`.dbm_symbolic`; their Jacobians are derived there, and the code numba compiles here is
generated from it (:mod:`.dbm_generated`; the ONNX exporter builds its graph from the
polynomial form generated beside it, :mod:`sideslip.export.ekf_graph`). The layouts of x, u
and z are named once in :mod:`.layout`.

Discretisation (:func:`dbm_transition`): one predict/update per sample interval; the
prediction integrates ``ẋ = f(x, ū)`` with n explicit-Euler sub-steps of ``h = Δt/n``::

    x ← x + h·f(x, ū),      F ← (I + h·∂f/∂x)·F      (n times; ū the interval's input)

The filter runs on the *scaled* state ``[β, r, Cf/Cf_nom, Cr/Cr_nom]``
(:class:`~.layout.DBMState`; the nominal stiffnesses are the vehicle preset's), so that P is
well conditioned: its entries would otherwise span 1e-6 rad² to 1e8 N²/rad². The model
description the filter works with is :class:`DBMParams` (f, h, Q, R and the state bounds)
with :class:`DBMPrior` (the initial state and covariance); the ``dbm_*`` functions taking
``p: DBMParams`` are that model on the scaled state, in the form the generic algebra of
:mod:`.kalman` consumes.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.np.unsafe.ndarray import to_fixed_tuple

from ..kinematic import kinematic_sideslip_scalar
from . import dbm_generated as gen
from .kernels import FilterModel, make_loop
from .layout import (
    N_X,
    N_Z,
    X_BETA,
    X_STIFF_FRONT,
    X_STIFF_REAR,
    X_STIFFNESS,
    X_YAW_RATE,
    Z_AY,
    Z_YAW_RATE,
)

_jit = njit(cache=True, error_model="numpy")
#: The functions on arrays are inlined into the loop that calls them (constant sizes there).
_inline = njit(cache=True, inline="always", error_model="numpy")

#: Tire model codes used by the kernel (a string cannot cross into numba cheaply), in the
#: order of the generated model's tires.
TIRE_CODES = {name: code for code, name in enumerate(gen.TIRES)}
TIRE_LINEAR = TIRE_CODES["linear"]
TIRE_PACEJKA = TIRE_CODES["pacejka"]

#: The states with a non-zero rate (:data:`~.dbm_generated.DYNAMIC_ROWS`); the others are
#: random walks, unit rows of F.
DYNAMIC_ROWS = gen.DYNAMIC_ROWS
N_DYN = len(DYNAMIC_ROWS)
_IS_DYNAMIC = tuple(i in DYNAMIC_ROWS for i in range(N_X))

# inlined into the loop (numba's IR inliner): the tuples they return then never leave
# registers, and the loop over their entries has constant indices
_rates_linear = _inline(gen.rates_linear)
_rates_pacejka = _inline(gen.rates_pacejka)
_measurement_linear = _inline(gen.measurement_linear)
_measurement_pacejka = _inline(gen.measurement_pacejka)


@_inline
def dbm_rates(x: np.ndarray, u: tuple[float, float], p: DBMParams) -> tuple[float, ...]:
    """The generated rates and their Jacobian on the scaled state (``x``:
    :class:`~.layout.DBMState`, ``u``: :class:`~.layout.DBMInput`) for the tire of ``p``:
    ``ẋ[i]`` for i in :data:`DYNAMIC_ROWS`, then ``∂ẋ[i]/∂x[j]`` row-major."""
    if p.tire == TIRE_LINEAR:
        return _rates_linear(x, u, p)
    return _rates_pacejka(x, u, p)


@_inline
def dbm_measurement(x: np.ndarray, u: tuple[float, float], p: DBMParams
                    ) -> tuple[float, ...]:
    """The generated measurement ``h(x, u)`` (:class:`~.layout.DBMMeasurement`), then its
    Jacobian ``∂h[i]/∂x[j]`` row-major, on the scaled state for the tire of ``p``."""
    if p.tire == TIRE_LINEAR:
        return _measurement_linear(x, u, p)
    return _measurement_pacejka(x, u, p)


@_jit
def static_axle_loads(mass_kg: float, lf_m: float, lr_m: float, g_mps2: float
                      ) -> tuple[float, float]:
    """Static axle normal loads ``(Fzf, Fzr) = m·g·(lr, lf)/(lf + lr)``, N."""
    wb = lf_m + lr_m
    return mass_kg * g_mps2 * lr_m / wb, mass_kg * g_mps2 * lf_m / wb


# ---------------------------------------------------------------- the model on the scaled state
class DBMParams(NamedTuple):
    """The DBM as the filter sees it: parameters of f, h, Q, R and the stiffness bounds (SI).

    ``Q = Δt·diag(q_beta, q_yaw_rate, q_stiffness, q_stiffness)`` on the scaled state, with
    the stiffness block ``q_stiffness·11ᵀ`` when ``stiffness_tied`` (one scale factor on both
    axles); ``R = diag(var_ay, var_yaw_rate)``.
    """

    #: Vehicle mass, kg.
    mass_kg: float
    #: Yaw moment of inertia, kg·m².
    yaw_inertia_kgm2: float
    #: CoG to front / rear axle, m.
    lf_m: float
    lr_m: float
    #: Nominal axle cornering stiffnesses (the scale of the stiffness states), N/rad.
    stiffness_front_nom_npr: float
    stiffness_rear_nom_npr: float
    #: Pacejka peak axle forces D = µ·Fz, N.
    peak_front_n: float
    peak_rear_n: float
    #: Pacejka shape factor C (dimensionless).
    pacejka_shape: float
    #: Tire model code (:data:`TIRE_CODES`).
    tire: int
    #: Explicit-Euler sub-steps per prediction.
    substeps: int
    #: Random-walk intensities: β (rad²/s), r (rad²/s³), relative stiffness (1/s).
    q_beta_rad2ps: float
    q_yaw_rate_rad2ps3: float
    q_stiffness_rel_ps: float
    #: One stiffness scale factor (rank-one stiffness block of Q and P0) instead of two.
    stiffness_tied: bool
    #: Measurement noise variances: ay ((m/s²)²), yaw rate ((rad/s)²).
    var_ay_m2ps4: float
    var_yaw_rate_rad2ps2: float
    #: Bounds of the relative stiffness states (dimensionless).
    stiffness_min_rel: float
    stiffness_max_rel: float


class DBMPrior(NamedTuple):
    """The start of the filter: x0 = [β_kin, r_measured, c0_front, c0_rear] and
    P0 = diag(var_beta, var_yaw_rate, var_stiffness·I) (var_stiffness·11ᵀ when tied)."""

    #: Initial relative stiffnesses, Cf0/Cf_nom and Cr0/Cr_nom (dimensionless).
    stiffness_front_rel: float
    stiffness_rear_rel: float
    #: Initial variances: β (rad²), r ((rad/s)²), relative stiffness (dimensionless).
    var_beta_rad2: float
    var_yaw_rate_rad2ps2: float
    var_stiffness_rel: float


@_inline
def dbm_transition(x: np.ndarray, F: np.ndarray, W: np.ndarray, delta_rad: float,
                   v_mps: float, dt_s: float, p: DBMParams) -> None:
    """Propagate ``x`` over ``dt_s`` in place with the interval's input ``(δ, v)`` and write
    the transition Jacobian ``F = Π(I + h·J_i)`` (``N_X × N_X``): n explicit-Euler sub-steps
    ``x ← x + h·f(x, u)``, ``F ← (I + h·J)·F`` of ``h = Δt/n``. The rows of the random walks
    (not in :data:`DYNAMIC_ROWS`) stay unit rows; ``W`` (``N_X × N_X``) is scratch."""
    hs = dt_s / p.substeps
    u = (delta_rad, v_mps)  # DBMInput order
    for i in range(N_X):
        for j in range(N_X):
            F[i, j] = 1.0 if i == j else 0.0
    for _ in range(int(p.substeps)):  # a float in the packed vector
        g = dbm_rates(x, u, p)
        # the dynamic rows of (I + h·J)·F, sums in index order; the other rows of F are unit
        # rows (random walks), so their terms are h·J's entries themselves
        for a in range(N_DYN):
            for j in range(N_X):
                s = 0.0
                for b in range(N_DYN):
                    m = DYNAMIC_ROWS[b]
                    e = hs * g[N_DYN + a * N_X + m]
                    if m == DYNAMIC_ROWS[a]:
                        e = 1.0 + e
                    s += e * F[m, j]
                if not _IS_DYNAMIC[j]:
                    s += hs * g[N_DYN + a * N_X + j]
                W[a, j] = s
        for a in range(N_DYN):
            x[DYNAMIC_ROWS[a]] += hs * g[a]
            for j in range(N_X):
                F[DYNAMIC_ROWS[a], j] = W[a, j]


@_inline
def dbm_process_noise(Q: np.ndarray, dt_s: float, p: DBMParams) -> None:
    """``Q = Δt·diag(qβ, qr, qc, qc)``, the stiffness block ``Δt·qc·11ᵀ`` when tied."""
    for i in range(N_X):
        for j in range(N_X):
            Q[i, j] = 0.0
    Q[X_BETA, X_BETA] = dt_s * p.q_beta_rad2ps
    Q[X_YAW_RATE, X_YAW_RATE] = dt_s * p.q_yaw_rate_rad2ps3
    qc = dt_s * p.q_stiffness_rel_ps
    Q[X_STIFF_FRONT, X_STIFF_FRONT] = qc
    Q[X_STIFF_REAR, X_STIFF_REAR] = qc
    if p.stiffness_tied:
        Q[X_STIFF_FRONT, X_STIFF_REAR] = qc
        Q[X_STIFF_REAR, X_STIFF_FRONT] = qc


@_inline
def dbm_measurement_noise(p: DBMParams) -> tuple[float, float]:
    """The diagonal of ``R``: ``(σ_ay², σ_r²)``."""
    return p.var_ay_m2ps4, p.var_yaw_rate_rad2ps2


@_inline
def dbm_measure(x: np.ndarray, H: np.ndarray, delta_rad: float, v_mps: float,
                p: DBMParams) -> tuple[float, float]:
    """Predicted measurement ``h(x, u) = (ay, r)``, returned, and its Jacobian written to
    ``H`` (``N_Z × N_X``, on the scaled state)."""
    g = dbm_measurement(x, (delta_rad, v_mps), p)
    for i in range(N_Z):
        for j in range(N_X):
            H[i, j] = g[N_Z + i * N_X + j]
    return g[Z_AY], g[Z_YAW_RATE]


@_inline
def dbm_constrain(x: np.ndarray, p: DBMParams) -> None:
    """Clip the relative stiffness states to ``[stiffness_min_rel, stiffness_max_rel]``."""
    for i in range(X_STIFFNESS[0], X_STIFFNESS[-1] + 1):  # a contiguous run (layout)
        if x[i] < p.stiffness_min_rel:
            x[i] = p.stiffness_min_rel
        elif x[i] > p.stiffness_max_rel:
            x[i] = p.stiffness_max_rel


@_inline
def dbm_healthy(x: np.ndarray, P: np.ndarray) -> bool:
    """A finite state with positive motion variances and non-negative stiffness variances
    (zero: frozen stiffness)."""
    ok = (P[X_BETA, X_BETA] > 0.0 and P[X_YAW_RATE, X_YAW_RATE] > 0.0
          and P[X_STIFF_FRONT, X_STIFF_FRONT] >= 0.0 and P[X_STIFF_REAR, X_STIFF_REAR] >= 0.0)
    for i in range(N_X):
        ok = ok and math.isfinite(x[i])
    return ok


@_inline
def _is_motion(i: int) -> bool:
    return i == X_BETA or i == X_YAW_RATE


@_inline
def dbm_start(x: np.ndarray, P: np.ndarray, beta_kin_rad: float, r_meas_radps: float,
              p: DBMParams, prior: DBMPrior, keep_stiffness: bool) -> None:
    """(Re)start from the kinematic state: β = β_kin, r measured, their covariance from the
    prior and decoupled from the stiffnesses; the stiffnesses (state and covariance block)
    from the prior unless ``keep_stiffness`` (a restart after a time gap keeps what was
    learned: they are properties of the car, not of the manoeuvre)."""
    if not keep_stiffness:
        x[X_STIFF_FRONT] = prior.stiffness_front_rel
        x[X_STIFF_REAR] = prior.stiffness_rear_rel
    for i in range(N_X):
        for j in range(N_X):
            if _is_motion(i) or _is_motion(j) or not keep_stiffness:
                P[i, j] = 0.0
    P[X_BETA, X_BETA] = prior.var_beta_rad2
    P[X_YAW_RATE, X_YAW_RATE] = prior.var_yaw_rate_rad2ps2
    if not keep_stiffness:
        P[X_STIFF_FRONT, X_STIFF_FRONT] = prior.var_stiffness_rel
        P[X_STIFF_REAR, X_STIFF_REAR] = prior.var_stiffness_rel
        if p.stiffness_tied:
            P[X_STIFF_FRONT, X_STIFF_REAR] = prior.var_stiffness_rel
            P[X_STIFF_REAR, X_STIFF_FRONT] = prior.var_stiffness_rel
    x[X_BETA] = beta_kin_rad
    x[X_YAW_RATE] = r_meas_radps


@_inline
def dbm_hold_kinematic(x: np.ndarray, P: np.ndarray, beta_kin_rad: float,
                       r_meas_radps: float, var_beta_rad2: float, p: DBMParams) -> None:
    """The kinematic substitute of a predict/update: β = β_kin, r = the measured yaw rate,
    their covariance ``diag(var_beta, σ_r²)`` decoupled from the stiffnesses, which are held."""
    x[X_BETA] = beta_kin_rad
    x[X_YAW_RATE] = r_meas_radps
    for j in range(N_X):
        P[X_BETA, j] = 0.0
        P[j, X_BETA] = 0.0
        P[X_YAW_RATE, j] = 0.0
        P[j, X_YAW_RATE] = 0.0
    P[X_BETA, X_BETA] = var_beta_rad2
    P[X_YAW_RATE, X_YAW_RATE] = p.var_yaw_rate_rad2ps2


@_inline
def dbm_model_variance(beta_rad: float, r_meas_radps: float, ay_meas_mps2: float, v_mps: float,
                       p: DBMParams, prior: DBMPrior) -> float:
    """The variance of β̂ that the filter's √P[0, 0] does not hold: the model's own doubt.

    The rear axle carries ay in a steady turn with the slip angle α_r = m·lf·ay / (L·C_r0)
    (C_r0 the filter's prior rear stiffness), and its kinematics give β_ss = lr·r/v − α_r
    (small angles, ISO 8855). Returned: (β̂ − β_ss)² + var_stiffness_rel·α_r² — where the
    filter's dynamic estimate and the instantaneous steady-state balance disagree the model
    is unsure; and a stiffness known to a relative σ moves α_r by that share."""
    c_r0 = prior.stiffness_rear_rel * p.stiffness_rear_nom_npr
    alpha_r = p.mass_kg * p.lf_m * ay_meas_mps2 / ((p.lf_m + p.lr_m) * c_r0)
    d = beta_rad - (p.lr_m * r_meas_radps / v_mps - alpha_r)
    return d * d + prior.var_stiffness_rel * alpha_r * alpha_r


# ---------------------------------------------------------------- the model as the loop takes it
_N_PARAMS = len(DBMParams._fields)
_N_PRIOR = len(DBMPrior._fields)


@_inline
def dbm_unpack(v: np.ndarray, offset: int) -> tuple[DBMParams, DBMPrior]:
    """:class:`DBMParams` then :class:`DBMPrior` from the packed vector ``v`` from
    ``offset`` (fields in declaration order, as :func:`~.kernels.pack` writes them; in
    compiled code the integer and flag fields are floats)."""
    o = offset + _N_PARAMS
    # numba's intrinsic (array, length known when compiling): mypy sees its typing stub
    return (DBMParams(*to_fixed_tuple(v[offset:o], _N_PARAMS)),  # type: ignore[call-arg]
            DBMPrior(*to_fixed_tuple(v[o:o + _N_PRIOR], _N_PRIOR)))  # type: ignore[call-arg]


@_inline
def dbm_stiffness_npr(x: np.ndarray, p: DBMParams) -> tuple[float, float]:
    """The axle cornering stiffnesses of the scaled state, N/rad."""
    return x[X_STIFF_FRONT] * p.stiffness_front_nom_npr, x[X_STIFF_REAR] * p.stiffness_rear_nom_npr


@_inline
def dbm_beta_kinematic(delta_rad: float, p: DBMParams) -> float:
    """β_kin(δ) with the model's geometry (paper eq. 1, the one implementation)."""
    return kinematic_sideslip_scalar(delta_rad, p.lf_m, p.lr_m)


#: The DBM as the compiled loop of :mod:`.kernels` takes it.
DBM_FILTER = FilterModel(
    unpack=dbm_unpack, start=dbm_start, hold_kinematic=dbm_hold_kinematic,
    transition=dbm_transition, process_noise=dbm_process_noise,
    measurement_noise=dbm_measurement_noise, measure=dbm_measure, constrain=dbm_constrain,
    healthy=dbm_healthy, model_variance=dbm_model_variance, stiffness_npr=dbm_stiffness_npr,
    beta_kinematic=dbm_beta_kinematic)
#: The loop compiled for the DBM (``ekf-dbm``'s batch and streaming kernels).
DBM_LOOP = make_loop(DBM_FILTER, "dbm")
