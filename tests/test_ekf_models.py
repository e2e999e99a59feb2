"""The DBM process / measurement models of ekf-dbm: analytic Jacobians against numerical ones,
and the tire models against their defining properties."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sideslip import get_vehicle
from sideslip.observers.filters.models import (
    TIRE_LINEAR,
    TIRE_PACEJKA,
    dbm_derivative,
    dbm_jacobian,
    dbm_measurement,
    dbm_measurement_and_jacobian,
    dbm_measurement_jacobian,
    dbm_rates_and_jacobian,
    static_axle_loads,
    tire_force,
)
from sideslip.units import G_MPS2

VEH = get_vehicle("revs-250lm")
FZF, FZR = static_axle_loads(VEH.mass_kg, VEH.lf_m, VEH.lr_m, G_MPS2)
SHAPE_C = 1.3


def _model_args(tire: int) -> tuple:
    return (VEH.mass_kg, VEH.yaw_inertia_kgm2, VEH.lf_m, VEH.lr_m, FZF, FZR, SHAPE_C, tire)


def _f(x: np.ndarray, u: np.ndarray, tire: int) -> np.ndarray:
    return np.array(dbm_derivative(*x, *u, *_model_args(tire)))


def _h(x: np.ndarray, u: np.ndarray, tire: int) -> np.ndarray:
    m, _, lf, lr, pf, pr, c, t = _model_args(tire)
    return np.array(dbm_measurement(*x, *u, m, lf, lr, pf, pr, c, t))


def _numerical_jacobian(fun, x: np.ndarray) -> np.ndarray:
    """Central differences with a step relative to each state's scale."""
    cols = []
    for i in range(x.size):
        step = 1e-5 * max(abs(x[i]), 1e-2)
        e = np.zeros_like(x)
        e[i] = step
        cols.append((fun(x + e) - fun(x - e)) / (2.0 * step))
    return np.column_stack(cols)


def _states(seed: int, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Random states and inputs, including slip angles beyond the Pacejka peak."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x = np.array([rng.uniform(-0.15, 0.15), rng.uniform(-1.0, 1.0),
                      VEH.cornering_stiffness_front_npr * rng.uniform(0.3, 2.0),
                      VEH.cornering_stiffness_rear_npr * rng.uniform(0.3, 2.0)])
        u = np.array([rng.uniform(-0.3, 0.3), rng.uniform(3.0, 60.0)])
        out.append((x, u))
    return out


@pytest.mark.parametrize("tire", [TIRE_LINEAR, TIRE_PACEJKA], ids=["linear", "pacejka"])
def test_process_jacobian_matches_central_differences(tire: int) -> None:
    for x, u in _states(1, 50):
        rows = np.array(dbm_jacobian(*x, *u, *_model_args(tire))).reshape(2, 4)
        num = _numerical_jacobian(lambda s, u=u: _f(s, u, tire), x)
        np.testing.assert_allclose(rows, num, rtol=1e-5, atol=1e-7 * np.abs(num).max())


@pytest.mark.parametrize("tire", [TIRE_LINEAR, TIRE_PACEJKA], ids=["linear", "pacejka"])
def test_measurement_jacobian_matches_central_differences(tire: int) -> None:
    m, _, lf, lr, pf, pr, c, t = _model_args(tire)
    for x, u in _states(2, 50):
        row = np.array(dbm_measurement_jacobian(*x, *u, m, lf, lr, pf, pr, c, t))
        num = _numerical_jacobian(lambda s, u=u: _h(s, u, tire), x)
        np.testing.assert_allclose(row, num[0], rtol=1e-5, atol=1e-7 * np.abs(num[0]).max())
        # the yaw-rate row is exactly [0, 1, 0, 0]
        np.testing.assert_allclose(num[1], [0.0, 1.0, 0.0, 0.0], atol=1e-9)


@pytest.mark.parametrize("tire", [TIRE_LINEAR, TIRE_PACEJKA], ids=["linear", "pacejka"])
def test_fused_kernel_forms_equal_the_separate_functions(tire: int) -> None:
    m, iz, lf, lr, pf, pr, c, t = _model_args(tire)
    for x, u in _states(3, 20):
        fused = dbm_rates_and_jacobian(*x, *u, *_model_args(tire))
        assert fused == (*dbm_derivative(*x, *u, *_model_args(tire)),
                         *dbm_jacobian(*x, *u, *_model_args(tire)))
        fused_h = dbm_measurement_and_jacobian(*x, *u, m, lf, lr, pf, pr, c, t)
        assert fused_h == (dbm_measurement(*x, *u, m, lf, lr, pf, pr, c, t)[0],
                           *dbm_measurement_jacobian(*x, *u, m, lf, lr, pf, pr, c, t))


def test_pacejka_tire_has_the_stiffness_as_slope_and_saturates_at_mu_fz() -> None:
    c_alpha, peak = 7.0e4, 4000.0
    fy, dfda, dfdc = tire_force(0.0, c_alpha, peak, SHAPE_C, TIRE_PACEJKA)
    assert fy == 0.0 and dfda == pytest.approx(c_alpha, rel=1e-12) and dfdc == 0.0
    # small slip: sin(C·atan(Bα)) = C·Bα·(1 − (1/3 + C²/6)·(Bα)² + …): linear to 2nd order
    a = 1e-4
    ba = c_alpha / (SHAPE_C * peak) * a
    rel = (1.0 / 3.0 + SHAPE_C**2 / 6.0) * ba**2
    assert tire_force(a, c_alpha, peak, SHAPE_C, TIRE_PACEJKA)[0] == pytest.approx(
        c_alpha * a * (1.0 - rel), rel=1e-10)
    # the peak D = µ·Fz is reached at C·atan(B·α) = π/2 and never exceeded
    alphas = np.linspace(-1.0, 1.0, 20001)
    forces = np.array([tire_force(a, c_alpha, peak, SHAPE_C, TIRE_PACEJKA)[0] for a in alphas])
    assert np.abs(forces).max() == pytest.approx(peak, rel=1e-6)
    b = c_alpha / (SHAPE_C * peak)
    alpha_peak = math.tan(math.pi / (2 * SHAPE_C)) / b
    assert tire_force(alpha_peak, c_alpha, peak, SHAPE_C, TIRE_PACEJKA)[0] == pytest.approx(peak)
    # linear tire: exactly Cα·α
    assert tire_force(0.1, c_alpha, peak, SHAPE_C, TIRE_LINEAR) == (c_alpha * 0.1, c_alpha, 0.1)


def test_steady_state_cornering_matches_the_linear_bicycle_formula() -> None:
    """At the fixed point of f (linear tire), r and β equal the textbook steady-state values.

    Steady-state yaw gain r/δ = v/(L + K·v²) with the understeer gradient K (Gillespie eq.
    6-15), and β = lr·r/v − m·v·lf·r/(Cr·L)  (Rajamani eq. 3.39 rearranged).
    """
    v, delta = 20.0, 0.02
    cf, cr = VEH.cornering_stiffness_front_npr, VEH.cornering_stiffness_rear_npr
    L, m = VEH.wheelbase_m, VEH.mass_kg
    K = VEH.understeer_gradient_rad_per_mps2
    r_ss = v * delta / (L + K * v * v)
    beta_ss = VEH.lr_m * r_ss / v - m * v * VEH.lf_m * r_ss / (cr * L)
    deriv = _f(np.array([beta_ss, r_ss, cf, cr]), np.array([delta, v]), TIRE_LINEAR)
    jac = np.array(dbm_jacobian(beta_ss, r_ss, cf, cr, delta, v,
                                *_model_args(TIRE_LINEAR))).reshape(2, 4)[:, :2]
    # f is linear in (β, r): one Newton step from the textbook point reaches the model's fixed
    # point, which differs from the small-angle textbook only by cos δ = 0.9998
    fixed = np.array([beta_ss, r_ss]) - np.linalg.solve(jac, deriv)
    np.testing.assert_allclose(fixed, [beta_ss, r_ss], rtol=1e-3)
    ay_ss = _h(np.array([*fixed, cf, cr]), np.array([delta, v]), TIRE_LINEAR)[0]
    assert ay_ss == pytest.approx(v * fixed[1], rel=1e-9)  # steady state: ay = v·r
