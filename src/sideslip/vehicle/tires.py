"""Pacejka Magic Formula tire forces: pure and combined slip, load dependence, relaxation.

All functions take scalars or numpy arrays (they are also compiled with numba for the plant's
integrator; the ``*_jit`` names are those compiled versions, scalar only) and the coefficient
vector ``tp`` of :meth:`sideslip.vehicle.tire_params.TireParams.to_array`.

Sign convention (ISO 8855 wheel frame, x along the wheel heading, y to its left):

* slip angle ``α = δ_wheel − atan2(v_sy, v_sx)`` positive when the wheel points to the left of
  its velocity; the lateral force ``F_y`` has the sign of ``α`` (this is the SAE/ADAMS formula
  with ``p_ky1 → |p_ky1|``);
* longitudinal slip ``κ = (ωR − v_sx) / |v_sx|`` positive when driving; ``F_x`` has the sign of
  ``κ``.

Equations (Pacejka, *Tire and Vehicle Dynamics*, 3rd ed. 2012, §4.3.2, PAC2002 with camber and
turn slip zero, all λ = 1 except ``lambda_ky`` and the road friction ``µ``)::

    dfz   = (Fz − Fz0) / Fz0
    K_y   = λ_Ky |p_ky1| Fz0 sin(2 atan(Fz/(p_ky2 Fz0))) / sin(2 atan(1/p_ky2))
    D_y   = µ p_dy1 (1 + p_dy2 dfz) Fz,   C_y = p_cy1,   B_y = K_y / (C_y D_y)
    F_y0  = D_y sin(C_y atan(B_y α* − E_y (B_y α* − atan(B_y α*)))),   α* = tan α
    K_x   = p_kx1 Fz,   D_x = µ p_dx1 (1 + p_dx2 dfz) Fz,   B_x = K_x / (C_x D_x)
    F_x0  = D_x sin(C_x atan(B_x κ − E_x (B_x κ − atan(B_x κ))))
    G_xα  = cos(r_cx1 atan(B_xα α − r_ex1 (B_xα α − atan(B_xα α)))),  B_xα = r_bx1 cos(atan(r_bx2 κ))
    G_yκ  = cos(r_cy1 atan(B_yκ κ − r_ey1 (B_yκ κ − atan(B_yκ κ)))),
            B_yκ = r_by1 cos(atan(r_by2 (|α| − r_by3)))
    F_x   = G_xα F_x0,   F_y = G_yκ F_y0

The slip-stiffness normalisation keeps ``K_y(Fz0) = |p_ky1| Fz0`` as in the source set and makes
``K_y`` degressive in load (PAC2002 form), so lateral load transfer lowers an axle's cornering
stiffness. ``|α|`` in ``B_yκ`` keeps the tire left/right symmetric. As in PAC2002 the slip
angle enters the formulas as α* = tan α (in G_xα and G_yκ too), which is exactly the relaxation
state below, so the compiled kernels need no arctangent.

Relaxation (first-order, Pacejka §7.2.1): the state is the deflection slip ``s_y = tan α'``::

    σ_y ds_y/dt + |v_sx| s_y = −v_sy_wheel        (steady state: s_y = tan α)

which is well defined at standstill (the tire acts as a lateral spring K_y/σ_y).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .tire_params import TIRE_FIELDS

# indices into the coefficient vector (compile-time constants for numba)
P_CX1, P_DX1, P_EX1, P_KX1 = 0, 1, 2, 3
P_CY1, P_DY1, P_EY1, P_KY1 = 4, 5, 6, 7
R_BX1, R_BX2, R_CX1, R_EX1 = 8, 9, 10, 11
R_BY1, R_BY2, R_BY3, R_CY1, R_EY1 = 12, 13, 14, 15, 16
FZ0, P_KY2, P_DX2, P_DY2, SIGMA_Y, LAMBDA_KY = 17, 18, 19, 20, 21, 22
assert len(TIRE_FIELDS) == 23 and TIRE_FIELDS[FZ0] == "fz_nominal_n"

#: Loads below this are treated as this (wheel lift), N: keeps B = K/(C·D) finite.
FZ_MIN_N = 1.0


def _mf(b, c, d, e, x):  # noqa: ANN001, ANN202 - scalar or array
    """The Magic Formula y = D sin(C atan(Bx − E(Bx − atan Bx)))."""
    bx = b * x
    return d * np.sin(c * np.arctan(bx - e * (bx - np.arctan(bx))))


def _weight(b, c, e, x):  # noqa: ANN001, ANN202
    """Combined-slip weighting cos(C atan(Bx − E(Bx − atan Bx))), clipped at 0."""
    bx = b * x
    return np.maximum(np.cos(c * np.arctan(bx - e * (bx - np.arctan(bx)))), 0.0)


def cornering_stiffness(fz_n, tp):  # noqa: ANN001, ANN201
    """Lateral slip stiffness K_y = ∂F_y/∂α at α = 0 (= B·C·D), N/rad, for load ``fz_n`` (N)."""
    fz = np.maximum(fz_n, FZ_MIN_N)
    fz0 = tp[FZ0]
    k2 = tp[P_KY2]
    norm = np.sin(2.0 * np.arctan(1.0 / k2))
    return tp[LAMBDA_KY] * tp[P_KY1] * fz0 * np.sin(2.0 * np.arctan(fz / (k2 * fz0))) / norm


def lateral_force_pure(alpha_rad, fz_n, mu, tp):  # noqa: ANN001, ANN201
    """Pure-slip lateral force F_y0(α, Fz, µ), N (see the module docstring)."""
    fz = np.maximum(fz_n, FZ_MIN_N)
    dfz = (fz - tp[FZ0]) / tp[FZ0]
    d = mu * tp[P_DY1] * (1.0 + tp[P_DY2] * dfz) * fz
    c = tp[P_CY1]
    b = cornering_stiffness(fz, tp) / (c * d)
    return _mf(b, c, d, tp[P_EY1], np.tan(alpha_rad))


def longitudinal_force_pure(kappa, fz_n, mu, tp):  # noqa: ANN001, ANN201
    """Pure-slip longitudinal force F_x0(κ, Fz, µ), N."""
    fz = np.maximum(fz_n, FZ_MIN_N)
    dfz = (fz - tp[FZ0]) / tp[FZ0]
    d = mu * tp[P_DX1] * (1.0 + tp[P_DX2] * dfz) * fz
    c = tp[P_CX1]
    b = tp[P_KX1] * fz / (c * d)
    return _mf(b, c, d, tp[P_EX1], kappa)


def combined_weights(kappa, alpha_rad, tp):  # noqa: ANN001, ANN201
    """(G_xα, G_yκ): the PAC2002 combined-slip weighting functions, each in [0, 1]."""
    alpha_rad = np.tan(alpha_rad)  # PAC2002 uses α* = tan α
    b_xa = tp[R_BX1] * np.cos(np.arctan(tp[R_BX2] * kappa))
    g_xa = _weight(b_xa, tp[R_CX1], tp[R_EX1], alpha_rad)
    b_yk = tp[R_BY1] * np.cos(np.arctan(tp[R_BY2] * (np.abs(alpha_rad) - tp[R_BY3])))
    g_yk = _weight(b_yk, tp[R_CY1], tp[R_EY1], kappa)
    return g_xa, g_yk


def tire_forces(kappa, alpha_rad, fz_n, mu, tp):  # noqa: ANN001, ANN201
    """Combined-slip forces (F_x, F_y) = (G_xα F_x0, G_yκ F_y0), N."""
    g_xa, g_yk = combined_weights(kappa, alpha_rad, tp)
    return (g_xa * longitudinal_force_pure(kappa, fz_n, mu, tp),
            g_yk * lateral_force_pure(alpha_rad, fz_n, mu, tp))


def slip_for_force(fx_n, alpha_rad, fz_n, mu, tp, margin=0.95):  # noqa: ANN001, ANN201
    """Longitudinal slip κ that produces (about) the force ``fx_n`` at slip angle ``α``.

    Quasi-static wheel (its rotational inertia neglected: the wheel's spin mode is at
    ≈ 30 Hz, far above the 50 Hz sensors' band of interest). The demand is limited to
    ``margin`` × the combined-slip capacity G_xα·D_x (ABS/TCS-like), then the pure-slip curve
    with E_x = 0 is inverted in closed form, κ = tan(asin(F/(G D))/C)/B. The force actually
    applied is then the full Magic Formula at that κ (:func:`tire_forces`), so the truth stays
    exactly Magic Formula; the inversion only decides how much slip the driver's pedal makes.
    """
    fz = np.maximum(fz_n, FZ_MIN_N)
    dfz = (fz - tp[FZ0]) / tp[FZ0]
    d = mu * tp[P_DX1] * (1.0 + tp[P_DX2] * dfz) * fz
    c = tp[P_CX1]
    b = tp[P_KX1] * fz / (c * d)
    # capacity with the weighting at the slip of the first guess (two passes)
    kappa = 0.0 * fx_n
    ta = np.tan(alpha_rad)
    for _ in range(2):
        b_xa = tp[R_BX1] * np.cos(np.arctan(tp[R_BX2] * kappa))
        g = np.maximum(_weight(b_xa, tp[R_CX1], tp[R_EX1], ta), 1e-3)
        ratio = np.clip(fx_n / (g * d), -margin, margin)
        kappa = np.tan(np.arcsin(ratio) / c) / b
    return kappa


# compiled scalar versions for the integrator (numba specialises the array-generic code)
_mf_jit = njit(cache=True)(_mf)
_weight_jit = njit(cache=True)(_weight)


@njit(cache=True)
def cornering_stiffness_jit(fz_n: float, tp: np.ndarray) -> float:
    """Scalar :func:`cornering_stiffness`, with sin(2 atan z) = 2z/(1+z²) (no trigonometry)."""
    fz = max(fz_n, FZ_MIN_N)
    fz0 = tp[FZ0]
    z1 = 1.0 / tp[P_KY2]
    z = fz / (tp[P_KY2] * fz0)
    return (tp[LAMBDA_KY] * tp[P_KY1] * fz0 * (2.0 * z / (1.0 + z * z))
            / (2.0 * z1 / (1.0 + z1 * z1)))


@njit(cache=True)
def _weight_small_jit(b: float, c: float, e: float, x: float) -> float:
    """:func:`_weight` with its Taylor form 1 − (C·B·x)²/2 where |B·x| < 0.02 (error < 1e-7)."""
    bx = b * x
    if abs(bx) < 0.02:
        cbx = c * bx
        return 1.0 - 0.5 * cbx * cbx
    return max(np.cos(c * np.arctan(bx - e * (bx - np.arctan(bx)))), 0.0)


@njit(cache=True)
def lateral_force_combined_jit(kappa: float, alpha: float, fz_n: float, mu: float,
                               tp: np.ndarray) -> float:
    """G_yκ(κ, α) F_y0(α, Fz, µ), N (scalar). ``alpha`` here is PAC2002's α* = tan α."""
    fz = max(fz_n, FZ_MIN_N)
    dfz = (fz - tp[FZ0]) / tp[FZ0]
    d = mu * tp[P_DY1] * (1.0 + tp[P_DY2] * dfz) * fz
    c = tp[P_CY1]
    b = cornering_stiffness_jit(fz, tp) / (c * d)
    fy0 = _mf_jit(b, c, d, tp[P_EY1], alpha)
    if kappa == 0.0:
        return fy0
    z = tp[R_BY2] * (abs(alpha) - tp[R_BY3])
    b_yk = tp[R_BY1] / np.sqrt(1.0 + z * z)  # r_by1 cos(atan z)
    return _weight_small_jit(b_yk, tp[R_CY1], tp[R_EY1], kappa) * fy0


@njit(cache=True)
def longitudinal_force_combined_jit(kappa: float, alpha: float, fz_n: float, mu: float,
                                    tp: np.ndarray) -> float:
    """G_xα(κ, α) F_x0(κ, Fz, µ), N (scalar); ``alpha`` = α* = tan α."""
    fz = max(fz_n, FZ_MIN_N)
    dfz = (fz - tp[FZ0]) / tp[FZ0]
    d = mu * tp[P_DX1] * (1.0 + tp[P_DX2] * dfz) * fz
    c = tp[P_CX1]
    b = tp[P_KX1] * fz / (c * d)
    if kappa == 0.0:
        return 0.0
    fx0 = _mf_jit(b, c, d, tp[P_EX1], kappa)
    z = tp[R_BX2] * kappa
    b_xa = tp[R_BX1] / np.sqrt(1.0 + z * z)  # r_bx1 cos(atan z)
    return _weight_small_jit(b_xa, tp[R_CX1], tp[R_EX1], alpha) * fx0


@njit(cache=True)
def slip_for_force_jit(fx_n: float, alpha: float, fz_n: float, mu: float, tp: np.ndarray,
                       margin: float) -> float:
    """Scalar :func:`slip_for_force`; ``alpha`` = α* = tan α."""
    if fx_n == 0.0:
        return 0.0
    fz = max(fz_n, FZ_MIN_N)
    dfz = (fz - tp[FZ0]) / tp[FZ0]
    d = mu * tp[P_DX1] * (1.0 + tp[P_DX2] * dfz) * fz
    c = tp[P_CX1]
    b = tp[P_KX1] * fz / (c * d)
    kappa = 0.0
    for _ in range(2):
        z = tp[R_BX2] * kappa
        b_xa = tp[R_BX1] / np.sqrt(1.0 + z * z)
        g = max(_weight_jit(b_xa, tp[R_CX1], tp[R_EX1], alpha), 1e-3)
        ratio = min(max(fx_n / (g * d), -margin), margin)
        kappa = np.tan(np.arcsin(ratio) / c) / b
    return kappa
