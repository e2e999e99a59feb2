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

Discretisation (in :mod:`.kernels`): one predict/update per sample, 0.02 s at 50 Hz; the
prediction integrates ``ẋ = f(x, ū)`` with n explicit-Euler sub-steps of ``h = Δt/n``::

    x ← x + h·f(x, ū),      F ← (I + h·∂f/∂x)·F      (n times; ū the interval's input)
"""

from __future__ import annotations

import math

from numba import njit

_jit = njit(cache=True)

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
