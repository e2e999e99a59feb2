"""Process and measurement models of the EKF on the dynamic bicycle model (DBM), with Jacobians.

After G. Reina, A. Messina, "Vehicle dynamics estimation via augmented extended Kalman
filtering", Measurement 133 (2019) 383-395: a single-track (bicycle) model whose state is
augmented with the axle cornering stiffnesses, so that the filter estimates the motion states
and the tire parameters together from lateral acceleration and yaw rate.

Every function here is a plain scalar function (``math`` only, no NumPy) compiled with
``numba.njit``, so that the same code is used three ways: inside the numba kernel
(:mod:`.kernels`), by the tests (analytic against numerical Jacobians), and by the filterpy
reference in ``benchmarks/bench_ekf.py`` (compiled functions are callable from Python; the
uncompiled original is ``f.py_func``).

State, input and measurement layout (ISO 8855: x forward, y left, z up)::

    x = [β, r, Cf, Cr]   side-slip angle at the CoG (rad), yaw rate (rad/s),
                         front / rear axle cornering stiffness (N/rad, both tires of the axle)
    u = [δ, v]           front road-wheel angle (rad), speed (m/s, > 0 in these equations)
    z = [ay, r]          lateral acceleration at the CoG (m/s²), yaw rate (rad/s)

Continuous-time model (linear single-track model, e.g. Rajamani, *Vehicle Dynamics and
Control*, 2nd ed., Sec. 2.3; small-angle slip angles)::

    αf = δ − β − lf·r/v                 αr = −β + lr·r/v
    Fyf = Ff(αf; Cf)                    Fyr = Fr(αr; Cr)
    β̇  = (Fyf·cos δ + Fyr)/(m·v) − r     (from v̇y = ay − r·vx with vy = v·β, v̇ ≈ 0)
    ṙ  = (lf·Fyf·cos δ − lr·Fyr)/Iz
    Ċf = Ċr = 0                          (random walks: driven only by process noise)
    ay = (Fyf·cos δ + Fyr)/m             (measurement; longitudinal forces neglected)

Tire models ``Fy(α; Cα)``:

* ``linear``: ``Fy = Cα·α``.
* ``pacejka`` (simplified Magic Formula, Pacejka, *Tire and Vehicle Dynamics*, 3rd ed., eq.
  4.6 with E = 0): ``Fy = D·sin(C·atan(B·α))`` with peak ``D = µ·Fz`` (static axle load) and
  ``B = Cα/(C·D)``, so that the slope at α = 0 is the cornering stiffness state ``Cα``; the
  stiffness states mean the same thing in both configurations.

Discretisation (:func:`dbm_transition`): one predict/update per sample interval; the
prediction integrates ``ẋ = f(x, ū)`` with n explicit-Euler sub-steps of ``h = Δt/n``::

    x ← x + h·f(x, ū),      F ← (I + h·∂f/∂x)·F      (n times; ū the interval's input)

The filter runs on the *scaled* state ``[β, r, Cf/Cf_nom, Cr/Cr_nom]`` (:class:`DBMState`;
the nominal stiffnesses are the vehicle preset's), so that P is well conditioned: its entries
would otherwise span 1e-6 rad² to 1e8 N²/rad². The model description the filter works with
is :class:`DBMParams` (f, h, Q, R and the state bounds) with :class:`DBMPrior` (the
initial state and covariance); the ``dbm_*`` functions taking ``p: DBMParams`` are that model
on the scaled state, in the form the generic algebra of :mod:`.kalman` consumes.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

_jit = njit(cache=True, error_model="numpy")
#: The functions on arrays are inlined into the loop that calls them (constant sizes there).
_inline = njit(cache=True, inline="always", error_model="numpy")

#: Tire model codes used by the kernel (a string cannot cross into numba cheaply).
TIRE_LINEAR = 0
TIRE_PACEJKA = 1
TIRE_CODES = {"linear": TIRE_LINEAR, "pacejka": TIRE_PACEJKA}


@_jit
def tire_force(alpha_rad: float, c_alpha_npr: float, peak_n: float, shape_c: float,
               tire: int) -> tuple[float, float, float]:
    """Axle lateral force and its partial derivatives.

    Returns ``(Fy, ∂Fy/∂α, ∂Fy/∂Cα)`` in N, N/rad and rad (= N per N/rad).

    * linear: ``Fy = Cα·α``; ``∂Fy/∂α = Cα``; ``∂Fy/∂Cα = α``.
    * pacejka: with ``B = Cα/(C·D)``, ``φ = C·atan(B·α)``: ``Fy = D·sin φ``;
      ``∂Fy/∂α = D·cos φ · C·B/(1 + (B·α)²)``; ``∂Fy/∂Cα = cos φ · α/(1 + (B·α)²)``
      (because ``∂B/∂Cα = 1/(C·D)``).

    ``peak_n`` (D = µ·Fz, N) and ``shape_c`` (C, dimensionless) are used only by the Pacejka
    tire.
    """
    if tire == TIRE_LINEAR:
        return c_alpha_npr * alpha_rad, c_alpha_npr, alpha_rad
    b = c_alpha_npr / (shape_c * peak_n)
    ba = b * alpha_rad
    phi = shape_c * math.atan(ba)
    cphi = math.cos(phi)
    den = 1.0 + ba * ba
    return peak_n * math.sin(phi), peak_n * cphi * shape_c * b / den, cphi * alpha_rad / den


@_jit
def axle_forces(beta_rad: float, r_radps: float, cf_npr: float, cr_npr: float,
                delta_rad: float, v_mps: float, lf_m: float, lr_m: float,
                peak_f_n: float, peak_r_n: float, shape_c: float, tire: int
                ) -> tuple[float, float, float, float, float, float, float, float]:
    """Slip angles and axle forces with derivatives.

    Returns ``(αf, αr, Fyf, ∂Fyf/∂αf, ∂Fyf/∂Cf, Fyr, ∂Fyr/∂αr, ∂Fyr/∂Cr)`` for
    ``αf = δ − β − lf·r/v`` and ``αr = −β + lr·r/v`` (rad; N; N/rad; rad).
    """
    af = delta_rad - beta_rad - lf_m * r_radps / v_mps
    ar = -beta_rad + lr_m * r_radps / v_mps
    fyf, dfyf_da, dfyf_dc = tire_force(af, cf_npr, peak_f_n, shape_c, tire)
    fyr, dfyr_da, dfyr_dc = tire_force(ar, cr_npr, peak_r_n, shape_c, tire)
    return af, ar, fyf, dfyf_da, dfyf_dc, fyr, dfyr_da, dfyr_dc


@_jit
def dbm_derivative(beta_rad: float, r_radps: float, cf_npr: float, cr_npr: float,
                   delta_rad: float, v_mps: float, mass_kg: float, iz_kgm2: float,
                   lf_m: float, lr_m: float, peak_f_n: float, peak_r_n: float,
                   shape_c: float, tire: int) -> tuple[float, float]:
    """``(β̇, ṙ)`` of the dynamic bicycle model, rad/s and rad/s² (``Ċf = Ċr = 0``)."""
    _, _, fyf, _, _, fyr, _, _ = axle_forces(beta_rad, r_radps, cf_npr, cr_npr, delta_rad, v_mps,
                                             lf_m, lr_m, peak_f_n, peak_r_n, shape_c, tire)
    cd = math.cos(delta_rad)
    y = fyf * cd + fyr
    return y / (mass_kg * v_mps) - r_radps, (lf_m * fyf * cd - lr_m * fyr) / iz_kgm2


@_jit
def _jacobian_rows(af: float, gf: float, ar: float, gr: float, cd: float, v_mps: float,
                   mass_kg: float, iz_kgm2: float, lf_m: float, lr_m: float
                   ) -> tuple[float, float, float, float, float, float, float, float]:
    """The equations of :func:`dbm_jacobian` from the axle slopes (one home for both forms)."""
    afc = af * cd
    mv = mass_kg * v_mps
    dy_db = -afc - ar
    dy_dr = (-lf_m * afc + lr_m * ar) / v_mps
    dm_db = -lf_m * afc + lr_m * ar
    dm_dr = -(lf_m * lf_m * afc + lr_m * lr_m * ar) / v_mps
    return (dy_db / mv, dy_dr / mv - 1.0, gf * cd / mv, gr / mv,
            dm_db / iz_kgm2, dm_dr / iz_kgm2, lf_m * gf * cd / iz_kgm2, -lr_m * gr / iz_kgm2)


@_jit
def dbm_jacobian(beta_rad: float, r_radps: float, cf_npr: float, cr_npr: float,
                 delta_rad: float, v_mps: float, mass_kg: float, iz_kgm2: float,
                 lf_m: float, lr_m: float, peak_f_n: float, peak_r_n: float,
                 shape_c: float, tire: int
                 ) -> tuple[float, float, float, float, float, float, float, float]:
    """Non-zero rows of ``∂f/∂x`` of :func:`dbm_derivative`: ``(∂β̇/∂x[0..3], ∂ṙ/∂x[0..3])``.

    With ``Y = Fyf·cos δ + Fyr``, ``M = lf·Fyf·cos δ − lr·Fyr``, ``a = ∂Fy/∂α``,
    ``g = ∂Fy/∂Cα``, ``∂αf/∂β = ∂αr/∂β = −1``, ``∂αf/∂r = −lf/v``, ``∂αr/∂r = lr/v``::

        ∂Y/∂β  = −af·cos δ − ar          ∂M/∂β  = −lf·af·cos δ + lr·ar
        ∂Y/∂r  = (−lf·af·cos δ + lr·ar)/v ∂M/∂r  = −(lf²·af·cos δ + lr²·ar)/v
        ∂Y/∂Cf = gf·cos δ                ∂M/∂Cf = lf·gf·cos δ
        ∂Y/∂Cr = gr                      ∂M/∂Cr = −lr·gr
        ∂β̇/∂x = ∂Y/∂x / (m·v) − [0, 1, 0, 0]     ∂ṙ/∂x = ∂M/∂x / Iz

    Units: 1/s, rad/s per rad/s… (each entry is ∂(rate)/∂(state)).
    """
    _, _, _, af, gf, _, ar, gr = axle_forces(beta_rad, r_radps, cf_npr, cr_npr, delta_rad, v_mps,
                                             lf_m, lr_m, peak_f_n, peak_r_n, shape_c, tire)
    return _jacobian_rows(af, gf, ar, gr, math.cos(delta_rad), v_mps, mass_kg, iz_kgm2, lf_m,
                          lr_m)


@_jit
def dbm_measurement(beta_rad: float, r_radps: float, cf_npr: float, cr_npr: float,
                    delta_rad: float, v_mps: float, mass_kg: float, lf_m: float, lr_m: float,
                    peak_f_n: float, peak_r_n: float, shape_c: float, tire: int
                    ) -> tuple[float, float]:
    """Predicted measurement ``(ay, r)``: ``ay = (Fyf·cos δ + Fyr)/m`` (m/s²), yaw rate (rad/s)."""
    _, _, fyf, _, _, fyr, _, _ = axle_forces(beta_rad, r_radps, cf_npr, cr_npr, delta_rad, v_mps,
                                             lf_m, lr_m, peak_f_n, peak_r_n, shape_c, tire)
    return (fyf * math.cos(delta_rad) + fyr) / mass_kg, r_radps


@_jit
def dbm_measurement_jacobian(beta_rad: float, r_radps: float, cf_npr: float, cr_npr: float,
                             delta_rad: float, v_mps: float, mass_kg: float, lf_m: float,
                             lr_m: float, peak_f_n: float, peak_r_n: float, shape_c: float,
                             tire: int) -> tuple[float, float, float, float]:
    """First row of ``∂h/∂x`` (``∂ay/∂x[0..3]``); the second row is ``[0, 1, 0, 0]``.

    ``∂ay/∂x = ∂Y/∂x / m`` with ``∂Y/∂x`` as in :func:`dbm_jacobian`.
    """
    _, _, _, af, gf, _, ar, gr = axle_forces(beta_rad, r_radps, cf_npr, cr_npr, delta_rad, v_mps,
                                             lf_m, lr_m, peak_f_n, peak_r_n, shape_c, tire)
    cd = math.cos(delta_rad)
    afc = af * cd
    return ((-afc - ar) / mass_kg, (-lf_m * afc + lr_m * ar) / (v_mps * mass_kg),
            gf * cd / mass_kg, gr / mass_kg)


@_jit
def dbm_rates_and_jacobian(beta_rad: float, r_radps: float, cf_npr: float, cr_npr: float,
                           delta_rad: float, v_mps: float, mass_kg: float, iz_kgm2: float,
                           lf_m: float, lr_m: float, peak_f_n: float, peak_r_n: float,
                           shape_c: float, tire: int
                           ) -> tuple[float, float, float, float, float, float, float, float,
                                      float, float]:
    """:func:`dbm_derivative` and :func:`dbm_jacobian` from one tire evaluation.

    Returns ``(β̇, ṙ, ∂β̇/∂x[0..3], ∂ṙ/∂x[0..3])``: the kernel's fused form (the Pacejka tire's
    trigonometry is evaluated once instead of twice). Same equations, tested to agree.
    """
    _, _, fyf, af, gf, fyr, ar, gr = axle_forces(beta_rad, r_radps, cf_npr, cr_npr, delta_rad,
                                                 v_mps, lf_m, lr_m, peak_f_n, peak_r_n, shape_c,
                                                 tire)
    cd = math.cos(delta_rad)
    j = _jacobian_rows(af, gf, ar, gr, cd, v_mps, mass_kg, iz_kgm2, lf_m, lr_m)
    return ((fyf * cd + fyr) / (mass_kg * v_mps) - r_radps,
            (lf_m * fyf * cd - lr_m * fyr) / iz_kgm2,
            j[0], j[1], j[2], j[3], j[4], j[5], j[6], j[7])


@_jit
def dbm_measurement_and_jacobian(beta_rad: float, r_radps: float, cf_npr: float,
                                 cr_npr: float, delta_rad: float, v_mps: float, mass_kg: float,
                                 lf_m: float, lr_m: float, peak_f_n: float, peak_r_n: float,
                                 shape_c: float, tire: int
                                 ) -> tuple[float, float, float, float, float]:
    """``(ay, ∂ay/∂x[0..3])``: :func:`dbm_measurement` and its Jacobian from one tire call."""
    _, _, fyf, af, gf, fyr, ar, gr = axle_forces(beta_rad, r_radps, cf_npr, cr_npr, delta_rad,
                                                 v_mps, lf_m, lr_m, peak_f_n, peak_r_n, shape_c,
                                                 tire)
    cd = math.cos(delta_rad)
    afc = af * cd
    return ((fyf * cd + fyr) / mass_kg, (-afc - ar) / mass_kg,
            (-lf_m * afc + lr_m * ar) / (v_mps * mass_kg), gf * cd / mass_kg, gr / mass_kg)


@_jit
def static_axle_loads(mass_kg: float, lf_m: float, lr_m: float, g_mps2: float
                      ) -> tuple[float, float]:
    """Static axle normal loads ``(Fzf, Fzr) = m·g·(lr, lf)/(lf + lr)``, N."""
    wb = lf_m + lr_m
    return mass_kg * g_mps2 * lr_m / wb, mass_kg * g_mps2 * lf_m / wb


# ---------------------------------------------------------------- the model on the scaled state
class DBMState(NamedTuple):
    """The state vector ``x`` of the augmented DBM, in this order (the vector layout)."""

    #: Side-slip angle at the CoG, rad.
    beta_rad: float
    #: Yaw rate, rad/s.
    yaw_rate_radps: float
    #: Front axle cornering stiffness over its nominal value, Cf/Cf_nom (dimensionless).
    stiffness_front_rel: float
    #: Rear axle cornering stiffness over its nominal value, Cr/Cr_nom (dimensionless).
    stiffness_rear_rel: float


#: Dimension of the state ``x`` (:class:`DBMState`) and of the measurement ``z = [ay, r]``.
N_X = len(DBMState._fields)
N_Z = 2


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
def dbm_transition(x: np.ndarray, F: np.ndarray, delta_rad: float, v_mps: float, dt_s: float,
                   p: DBMParams) -> None:
    """Propagate ``x`` over ``dt_s`` in place with the interval's input ``(δ, v)`` and write
    the transition Jacobian ``F = Π(I + h·J_i)`` (``N_X × N_X``; rows 2, 3 stay unit rows:
    the stiffnesses are random walks). J is scaled to the state ``c = C/C_nom``."""
    cfn = p.stiffness_front_nom_npr
    crn = p.stiffness_rear_nom_npr
    hs = dt_s / p.substeps
    cf = x[2] * cfn
    cr = x[3] * crn
    for i in range(N_X):
        for j in range(N_X):
            F[i, j] = 1.0 if i == j else 0.0
    for _ in range(p.substeps):
        (db, dr, j00, j01, j02, j03, j10, j11, j12, j13) = dbm_rates_and_jacobian(
            x[0], x[1], cf, cr, delta_rad, v_mps, p.mass_kg, p.yaw_inertia_kgm2, p.lf_m,
            p.lr_m, p.peak_front_n, p.peak_rear_n, p.pacejka_shape, p.tire)
        x[0] += hs * db
        x[1] += hs * dr
        # (I + h·J)·F for the two non-trivial rows
        a00 = 1.0 + hs * j00
        a01 = hs * j01
        a02 = hs * j02 * cfn
        a03 = hs * j03 * crn
        a10 = hs * j10
        a11 = 1.0 + hs * j11
        a12 = hs * j12 * cfn
        a13 = hs * j13 * crn
        for j in range(N_X):
            f0 = F[0, j]
            f1 = F[1, j]
            F[0, j] = a00 * f0 + a01 * f1
            F[1, j] = a10 * f0 + a11 * f1
        F[0, 2] += a02
        F[0, 3] += a03
        F[1, 2] += a12
        F[1, 3] += a13


@_inline
def dbm_process_noise(Q: np.ndarray, dt_s: float, p: DBMParams) -> None:
    """``Q = Δt·diag(qβ, qr, qc, qc)``, the stiffness block ``Δt·qc·11ᵀ`` when tied."""
    for i in range(N_X):
        for j in range(N_X):
            Q[i, j] = 0.0
    Q[0, 0] = dt_s * p.q_beta_rad2ps
    Q[1, 1] = dt_s * p.q_yaw_rate_rad2ps3
    qc = dt_s * p.q_stiffness_rel_ps
    Q[2, 2] = qc
    Q[3, 3] = qc
    if p.stiffness_tied:
        Q[2, 3] = qc
        Q[3, 2] = qc


@_inline
def dbm_measure(x: np.ndarray, H: np.ndarray, delta_rad: float, v_mps: float,
                p: DBMParams) -> tuple[float, float]:
    """Predicted measurement ``h(x, u) = (ay, r)``, returned, and its Jacobian written to
    ``H`` (``N_Z × N_X``, scaled to the state ``c = C/C_nom``; the yaw-rate row is
    [0, 1, 0, 0])."""
    cfn = p.stiffness_front_nom_npr
    crn = p.stiffness_rear_nom_npr
    ay_hat, h0, h1, h2, h3 = dbm_measurement_and_jacobian(
        x[0], x[1], x[2] * cfn, x[3] * crn, delta_rad, v_mps, p.mass_kg, p.lf_m, p.lr_m,
        p.peak_front_n, p.peak_rear_n, p.pacejka_shape, p.tire)
    H[0, 0] = h0
    H[0, 1] = h1
    H[0, 2] = h2 * cfn
    H[0, 3] = h3 * crn
    for j in range(N_X):
        H[1, j] = 1.0 if j == 1 else 0.0
    return ay_hat, x[1]


@_inline
def dbm_measurement_noise(p: DBMParams) -> tuple[float, float]:
    """The diagonal of ``R``: ``(σ_ay², σ_r²)``."""
    return p.var_ay_m2ps4, p.var_yaw_rate_rad2ps2


@_inline
def dbm_constrain(x: np.ndarray, p: DBMParams) -> None:
    """Clip the relative stiffness states to ``[stiffness_min_rel, stiffness_max_rel]``."""
    for i in range(2, N_X):
        if x[i] < p.stiffness_min_rel:
            x[i] = p.stiffness_min_rel
        elif x[i] > p.stiffness_max_rel:
            x[i] = p.stiffness_max_rel


@_inline
def dbm_healthy(x: np.ndarray, P: np.ndarray) -> bool:
    """A finite state with positive motion variances and non-negative stiffness variances
    (zero: frozen stiffness)."""
    ok = P[0, 0] > 0.0 and P[1, 1] > 0.0 and P[2, 2] >= 0.0 and P[3, 3] >= 0.0
    for i in range(N_X):
        ok = ok and math.isfinite(x[i])
    return ok


@_inline
def dbm_start(x: np.ndarray, P: np.ndarray, beta_kin_rad: float, r_meas_radps: float,
              p: DBMParams, prior: DBMPrior, keep_stiffness: bool) -> None:
    """(Re)start from the kinematic state: β = β_kin, r measured, their covariance from the
    prior and decoupled from the stiffnesses; the stiffnesses (state and covariance block)
    from the prior unless ``keep_stiffness`` (a restart after a time gap keeps what was
    learned: they are properties of the car, not of the manoeuvre)."""
    if not keep_stiffness:
        x[2] = prior.stiffness_front_rel
        x[3] = prior.stiffness_rear_rel
    for i in range(N_X):
        for j in range(N_X):
            if i < 2 or j < 2 or not keep_stiffness:
                P[i, j] = 0.0
    P[0, 0] = prior.var_beta_rad2
    P[1, 1] = prior.var_yaw_rate_rad2ps2
    if not keep_stiffness:
        P[2, 2] = prior.var_stiffness_rel
        P[3, 3] = prior.var_stiffness_rel
        if p.stiffness_tied:
            P[2, 3] = prior.var_stiffness_rel
            P[3, 2] = prior.var_stiffness_rel
    x[0] = beta_kin_rad
    x[1] = r_meas_radps


@_inline
def dbm_hold_kinematic(x: np.ndarray, P: np.ndarray, beta_kin_rad: float,
                       r_meas_radps: float, var_beta_rad2: float, p: DBMParams) -> None:
    """The kinematic substitute of a predict/update: β = β_kin, r = the measured yaw rate,
    their covariance ``diag(var_beta, σ_r²)`` decoupled from the stiffnesses, which are held."""
    x[0] = beta_kin_rad
    x[1] = r_meas_radps
    for j in range(N_X):
        P[0, j] = 0.0
        P[j, 0] = 0.0
        P[1, j] = 0.0
        P[j, 1] = 0.0
    P[0, 0] = var_beta_rad2
    P[1, 1] = p.var_yaw_rate_rad2ps2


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
