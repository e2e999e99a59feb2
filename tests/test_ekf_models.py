"""The DBM process / measurement models of ekf-dbm: the generated module against its symbolic
description, derived Jacobians against numerical ones, the tire models against their defining
properties, the generic EKF steps against the textbook matrix formulas, and the packing of the
filter's description."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sideslip import get_vehicle, make_observer
from sideslip.observers.filters import dbm_generated, kernels
from sideslip.observers.filters.kalman import predict_covariance, update
from sideslip.observers.filters.layout import N_X, N_Z, X_BETA, X_YAW_RATE
from sideslip.observers.filters.models import (
    DYNAMIC_ROWS,
    N_DYN,
    DBMParams,
    dbm_measure,
    dbm_measurement,
    dbm_rates,
    dbm_transition,
    dbm_unpack,
)

VEH = get_vehicle("revs-250lm")


def _dbm(tire: str = "pacejka", substeps: int = 3) -> DBMParams:
    return make_observer("ekf-dbm", VEH, tire=tire, substeps=substeps).setup().model


def _f(x: np.ndarray, u: np.ndarray, p: DBMParams) -> np.ndarray:
    """The full rate vector ẋ (zeros for the random walks)."""
    out = np.zeros(N_X)
    out[list(DYNAMIC_ROWS)] = dbm_rates(x, (u[0], u[1]), p)[:N_DYN]
    return out


def _h(x: np.ndarray, u: np.ndarray, p: DBMParams) -> np.ndarray:
    return np.array(dbm_measurement(x, (u[0], u[1]), p)[:N_Z])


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
    """Random scaled states and inputs, including slip angles beyond the Pacejka peak."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x = np.array([rng.uniform(-0.15, 0.15), rng.uniform(-1.0, 1.0), rng.uniform(0.3, 2.0),
                      rng.uniform(0.3, 2.0)])
        u = np.array([rng.uniform(-0.3, 0.3), rng.uniform(3.0, 60.0)])
        out.append((x, u))
    return out


def test_the_generated_model_is_what_the_symbolic_description_generates() -> None:
    """dbm_generated.py (committed) is the output of its generator: edit dbm_symbolic.py and
    run ``python -m sideslip.observers.filters.dbm_symbolic``, never the generated file."""
    pytest.importorskip("sympy", reason="the generator needs SymPy (the 'dev' extra)")
    from sideslip.observers.filters import dbm_symbolic

    assert Path(dbm_generated.__file__).read_text(encoding="utf-8") == dbm_symbolic.source()


@pytest.mark.parametrize("tire", ["linear", "pacejka"])
def test_process_jacobian_matches_central_differences(tire: str) -> None:
    p = _dbm(tire)
    for x, u in _states(1, 50):
        g = dbm_rates(x, (u[0], u[1]), p)
        rows = np.array(g[N_DYN:]).reshape(N_DYN, N_X)
        num = _numerical_jacobian(lambda s, u=u: _f(s, u, p), x)
        np.testing.assert_allclose(rows, num[list(DYNAMIC_ROWS)], rtol=1e-5,
                                   atol=1e-7 * np.abs(num).max())
        # the other rows (random walks) are zero
        np.testing.assert_array_equal(np.delete(num, list(DYNAMIC_ROWS), axis=0), 0.0)


@pytest.mark.parametrize("tire", ["linear", "pacejka"])
def test_measurement_jacobian_matches_central_differences(tire: str) -> None:
    p = _dbm(tire)
    for x, u in _states(2, 50):
        H = np.array(dbm_measurement(x, (u[0], u[1]), p)[N_Z:]).reshape(N_Z, N_X)
        num = _numerical_jacobian(lambda s, u=u: _h(s, u, p), x)
        np.testing.assert_allclose(H, num, rtol=1e-5, atol=1e-7 * np.abs(num).max())
        # the yaw-rate row is exactly a unit row
        np.testing.assert_array_equal(H[1], np.eye(N_X)[X_YAW_RATE])


def test_pacejka_tire_has_the_stiffness_as_slope_and_saturates_at_mu_fz() -> None:
    """With β = r = 0 the rear slip is zero and m·ay/cos δ is the front axle's force at αf = δ:
    slope Cf at zero slip, the peak D = µ·Fzf never exceeded, the linear tire exactly Cf·δ."""
    p, lin = _dbm("pacejka"), _dbm("linear")
    x = np.array([0.0, 0.0, 1.0, 1.0])

    def fy(delta: float, q: DBMParams = p) -> float:
        return _h(x, np.array([delta, 20.0]), q)[0] * q.mass_kg / math.cos(delta)

    a = 1e-6
    assert fy(a) / a == pytest.approx(p.stiffness_front_nom_npr, rel=1e-9)
    deltas = np.linspace(-1.0, 1.0, 4001)
    forces = np.array([fy(d) for d in deltas])
    assert np.abs(forces).max() == pytest.approx(p.peak_front_n, rel=1e-5)
    assert np.abs(forces).max() <= p.peak_front_n * (1 + 1e-12)
    assert fy(0.1, lin) == pytest.approx(lin.stiffness_front_nom_npr * 0.1, rel=1e-12)


def test_steady_state_cornering_matches_the_linear_bicycle_formula() -> None:
    """At the fixed point of f (linear tire), r and β equal the textbook steady-state values.

    Steady-state yaw gain r/δ = v/(L + K·v²) with the understeer gradient K (Gillespie eq.
    6-15), and β = lr·r/v − m·v·lf·r/(Cr·L)  (Rajamani eq. 3.39 rearranged).
    """
    p = _dbm("linear")
    v, delta = 20.0, 0.02
    cr = VEH.cornering_stiffness_rear_npr
    L, m = VEH.wheelbase_m, VEH.mass_kg
    K = VEH.understeer_gradient_rad_per_mps2
    r_ss = v * delta / (L + K * v * v)
    beta_ss = VEH.lr_m * r_ss / v - m * v * VEH.lf_m * r_ss / (cr * L)
    x = np.array([beta_ss, r_ss, 1.0, 1.0])
    u = np.array([delta, v])
    deriv = _f(x, u, p)[[X_BETA, X_YAW_RATE]]
    g = dbm_rates(x, (delta, v), p)
    jac = np.array(g[N_DYN:]).reshape(N_DYN, N_X)[:, [X_BETA, X_YAW_RATE]]
    # f is linear in (β, r): one Newton step from the textbook point reaches the model's fixed
    # point, which differs from the small-angle textbook only by cos δ = 0.9998
    fixed = np.array([beta_ss, r_ss]) - np.linalg.solve(jac, deriv)
    np.testing.assert_allclose(fixed, [beta_ss, r_ss], rtol=1e-3)
    ay_ss = _h(np.array([*fixed, 1.0, 1.0]), u, p)[0]
    assert ay_ss == pytest.approx(v * fixed[1], rel=1e-9)  # steady state: ay = v·r


# ------------------------------------------------------------------ the model on the scaled state
@pytest.mark.parametrize("tire", ["linear", "pacejka"])
def test_transition_jacobian_matches_central_differences(tire: str) -> None:
    """F of the sub-stepped Euler transition is the derivative of the propagated state."""
    p = _dbm(tire)

    def propagate(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        y = np.array(x, dtype=np.float64)
        dbm_transition(y, np.empty((N_X, N_X)), np.empty((N_X, N_X)), u[0], u[1], 0.02, p)
        return y

    for xs, u in _states(4, 20):
        F = np.empty((N_X, N_X))
        y = xs.copy()
        dbm_transition(y, F, np.empty((N_X, N_X)), u[0], u[1], 0.02, p)
        np.testing.assert_array_equal(y, propagate(xs, u))
        num = _numerical_jacobian(lambda s, u=u: propagate(s, u), xs)
        np.testing.assert_allclose(F, num, rtol=1e-5, atol=1e-8 * np.abs(num).max())
        walks = [i for i in range(N_X) if i not in DYNAMIC_ROWS]
        np.testing.assert_array_equal(F[walks], np.eye(N_X)[walks])


@pytest.mark.parametrize("tire", ["linear", "pacejka"])
def test_measurement_model_on_the_scaled_state(tire: str) -> None:
    p = _dbm(tire)
    for xs, u in _states(5, 20):
        H = np.empty((N_Z, N_X))
        z = np.array(dbm_measure(xs, H, u[0], u[1], p))
        g = dbm_measurement(xs, (u[0], u[1]), p)
        np.testing.assert_array_equal(z, g[:N_Z])
        np.testing.assert_array_equal(H.reshape(-1), g[N_Z:])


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
        assert vec.shape == (kernels.PRM_MODEL + len(setup.model) + len(setup.prior),)
        assert kernels.unpack_loop(vec) == setup.loop
        assert dbm_unpack(vec, kernels.PRM_MODEL) == (setup.model, setup.prior)
