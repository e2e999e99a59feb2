"""The steady-state steer angle's one home (sideslip.vehicle.steady_state) against the linear
single-track model's steady state, and the simulator's understeer constant against the plant."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from sideslip.sim.drivers import SIM_UNDERSTEER_GRADIENT_RAD_PER_MPS2, DriverParams
from sideslip.vehicle import get_vehicle
from sideslip.vehicle.dynamics import PlantParams
from sideslip.vehicle.steady_state import (
    kinematic_steer_rad,
    steady_state_steer_rad,
    steer_residual_rad,
)


def _linear_steady_turn(name: str, delta_rad: float, v_mps: float) -> tuple[float, float]:
    """(β, r) of the linear single-track model in a steady turn: m·v·r = F_f + F_r,
    0 = l_f·F_f − l_r·F_r, F_f = C_f·(δ − β − l_f·r/v), F_r = C_r·(−β + l_r·r/v)."""
    p = get_vehicle(name)
    cf, cr, lf, lr, m = (p.cornering_stiffness_front_npr, p.cornering_stiffness_rear_npr,
                         p.lf_m, p.lr_m, p.mass_kg)
    a = np.array([[cf + cr, m * v_mps + (cf * lf - cr * lr) / v_mps],
                  [cf * lf - cr * lr, (cf * lf * lf + cr * lr * lr) / v_mps]])
    beta, r = np.linalg.solve(a, np.array([cf * delta_rad, cf * lf * delta_rad]))
    return float(beta), float(r)


@pytest.mark.parametrize("name", ["stadtpilot-a6", "me227-2021", "revs-250lm"])
@pytest.mark.parametrize("v_mps", [5.0, 15.0, 35.0])
def test_small_angle_form_is_the_linear_models_steady_state(name: str, v_mps: float) -> None:
    p = get_vehicle(name)
    delta = 0.02
    _, r = _linear_steady_turn(name, delta, v_mps)
    got = steady_state_steer_rad(r, v_mps, v_mps * r, p.wheelbase_m,
                                 p.understeer_gradient_rad_per_mps2, True)
    assert got == pytest.approx(delta, rel=1e-10)
    assert steer_residual_rad(delta, r, v_mps, v_mps * r, p.wheelbase_m,
                              p.understeer_gradient_rad_per_mps2, True) == pytest.approx(
                                  0.0, abs=1e-12)


def test_the_exact_kinematic_form_is_the_arctangent_and_smaller() -> None:
    r = np.array([0.05, 0.3, 1.0])
    v = np.array([20.0, 10.0, 5.0])
    exact = kinematic_steer_rad(r, v, 2.7, False)
    small = kinematic_steer_rad(r, v, 2.7, True)
    np.testing.assert_array_equal(exact, np.arctan(2.7 * r / v))
    np.testing.assert_array_equal(small, 2.7 * r / v)
    assert np.all(exact < small)
    # at L/R = 0.17 the small-angle angle is about 1 % too large
    assert kinematic_steer_rad(0.17, 1.0, 1.0, True) / kinematic_steer_rad(0.17, 1.0, 1.0, False) \
        == pytest.approx(1.0096, abs=1e-4)


def test_compiled_callers_get_the_same_numbers() -> None:
    @njit
    def residual(d: float, r: float, v: float, ay: float) -> float:
        return steer_residual_rad(d, r, v, ay, 2.7, 0.003, True)

    d, r, v, ay = 0.031, 0.2, 12.0, 2.4
    assert residual(d, r, v, ay) == d - 2.7 * r / v - 0.003 * ay
    assert math.isinf(kinematic_steer_rad(0.2, 0.0, 2.7, True))  # IEEE 754, no exception


def test_the_simulators_understeer_constant_is_the_plants_gradient_rounded() -> None:
    """0.0033 is the A6 plant's computed gradient (0.0033244685811742274) to two significant
    digits, kept so that the simulated data sets stay as they were made."""
    k = PlantParams().linear_understeer_gradient_rad_per_mps2()
    assert float(f"{k:.2g}") == SIM_UNDERSTEER_GRADIENT_RAD_PER_MPS2
    assert DriverParams().understeer_feedforward_rad_per_mps2 == SIM_UNDERSTEER_GRADIENT_RAD_PER_MPS2
