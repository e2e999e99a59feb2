"""The DBM process / measurement models of ekf-dbm: analytic Jacobians against numerical ones,
the tire models against their defining properties, the generic EKF steps against the
textbook matrix formulas, and the packing of the filter's description."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sideslip import get_vehicle, make_observer
from sideslip.observers.filters import kernels
from sideslip.observers.filters.kalman import predict_covariance, update
from sideslip.observers.filters.models import (
    TIRE_LINEAR,
    TIRE_PACEJKA,
    DBMParams,
    dbm_derivative,
    dbm_jacobian,
    dbm_measure,
    dbm_measurement,
    dbm_measurement_and_jacobian,
    dbm_measurement_jacobian,
    dbm_rates_and_jacobian,
    dbm_transition,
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


# ------------------------------------------------------------------ the model on the scaled state
def _dbm(tire: str = "pacejka", substeps: int = 3) -> DBMParams:
    return make_observer("ekf-dbm", VEH, tire=tire, substeps=substeps).setup().model


@pytest.mark.parametrize("tire", ["linear", "pacejka"])
def test_transition_jacobian_matches_central_differences(tire: str) -> None:
    """F of the sub-stepped Euler transition is the derivative of the propagated state."""
    p = _dbm(tire)

    def propagate(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        y = np.array(x, dtype=np.float64)
        dbm_transition(y, np.empty((4, 4)), u[0], u[1], 0.02, p)
        return y

    for x, u in _states(4, 20):
        xs = np.array([x[0], x[1], x[2] / p.stiffness_front_nom_npr,
                       x[3] / p.stiffness_rear_nom_npr])
        F = np.empty((4, 4))
        y = xs.copy()
        dbm_transition(y, F, u[0], u[1], 0.02, p)
        np.testing.assert_array_equal(y, propagate(xs, u))
        num = _numerical_jacobian(lambda s, u=u: propagate(s, u), xs)
        np.testing.assert_allclose(F, num, rtol=1e-5, atol=1e-8 * np.abs(num).max())
        np.testing.assert_array_equal(F[2:], np.eye(4)[2:])


@pytest.mark.parametrize("tire", ["linear", "pacejka"])
def test_measurement_model_on_the_scaled_state(tire: str) -> None:
    p = _dbm(tire)
    for x, u in _states(5, 20):
        xs = np.array([x[0], x[1], x[2] / p.stiffness_front_nom_npr,
                       x[3] / p.stiffness_rear_nom_npr])
        H = np.empty((2, 4))
        z = np.array(dbm_measure(xs, H, u[0], u[1], p))
        expected = dbm_measurement(*x, *u, p.mass_kg, p.lf_m, p.lr_m, p.peak_front_n,
                                   p.peak_rear_n, p.pacejka_shape, p.tire)
        np.testing.assert_allclose(z, expected, rtol=1e-12)

        def h_scaled(s: np.ndarray, u: np.ndarray = u) -> np.ndarray:
            return np.array(dbm_measure(s, np.empty((2, 4)), u[0], u[1], p))

        num = _numerical_jacobian(h_scaled, xs)
        np.testing.assert_allclose(H, num, rtol=1e-5, atol=1e-8 * np.abs(num).max())


# ------------------------------------------------------------------ the generic EKF steps
def _spd(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.standard_normal((n, n))
    return a @ a.T + n * np.eye(n)


@pytest.mark.parametrize("n", [2, 4, 6])
def test_predict_and_update_equal_the_textbook_formulas(n: int) -> None:
    """P ← F·P·Fᵀ + Q; S = H·P·Hᵀ + R, K = P·Hᵀ·S⁻¹, x ← x + K·ν, Joseph-form P, NIS and
    ln det S, written here with dense NumPy matrices."""
    rng = np.random.default_rng(n)
    for _ in range(10):
        P, Q = _spd(rng, n), 0.1 * _spd(rng, n)
        F = np.eye(n) + 0.1 * rng.standard_normal((n, n))
        got = P.copy()
        predict_covariance(got, F, Q, np.empty((n, n)))
        np.testing.assert_allclose(got, F @ P @ F.T + Q, rtol=1e-12)

        x = rng.standard_normal(n)
        H = rng.standard_normal((2, n))
        r = rng.uniform(0.1, 1.0, 2)
        nu = rng.standard_normal(2)
        R = np.diag(r)
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        A = np.eye(n) - K @ H
        x_new, P_new = x.copy(), P.copy()
        nis, logdet = update(x_new, P_new, H, r[0], r[1], nu[0], nu[1], np.empty((n, 2)),
                             np.empty((n, n)), np.empty((n, n)))
        np.testing.assert_allclose(x_new, x + K @ nu, rtol=1e-10)
        np.testing.assert_allclose(P_new, A @ P @ A.T + K @ R @ K.T, rtol=1e-10, atol=1e-12)
        np.testing.assert_array_equal(P_new, P_new.T)
        assert nis == pytest.approx(nu @ np.linalg.solve(S, nu), rel=1e-10)
        assert logdet == pytest.approx(math.log(np.linalg.det(S)), rel=1e-10)


def test_the_packed_description_unpacks_to_the_same_named_fields() -> None:
    for config in ({}, {"tire": "pacejka", "stiffness": "scale", "input_hold": "zoh"}):
        setup = make_observer("ekf-dbm", VEH, **config).setup()
        vec = kernels.pack(setup)
        assert vec.shape == (kernels.N_PRM,)
        assert kernels.unpack(vec) == tuple(setup)
