"""Magic Formula tire: closed-form properties, and the compiled kernels against the numpy ones."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sideslip.vehicle import tires
from sideslip.vehicle.tire_params import COMMONROAD_PAC2002, TIRE_FIELDS

TP = COMMONROAD_PAC2002.to_array()
FZ0 = COMMONROAD_PAC2002.fz_nominal_n


def test_parameters_are_the_commonroad_set():
    """The pure-slip coefficients are those of commonroad's parameters_tire.yaml (|p_ky1|)."""
    import vehiclemodels.parameters_vehicle2 as pv2

    cr = pv2.parameters_vehicle2().tire
    assert COMMONROAD_PAC2002.p_dy1 == pytest.approx(cr.p_dy1)
    assert COMMONROAD_PAC2002.p_cy1 == pytest.approx(cr.p_cy1)
    assert COMMONROAD_PAC2002.p_ky1 == pytest.approx(-cr.p_ky1)
    assert COMMONROAD_PAC2002.p_kx1 == pytest.approx(cr.p_kx1)
    assert COMMONROAD_PAC2002.r_by1 == pytest.approx(cr.r_by1)
    assert len(TIRE_FIELDS) == TP.size


@pytest.mark.parametrize("fz", [2000.0, 4000.0, 6500.0])
def test_small_slip_slope_is_bcd(fz):
    """∂F_y/∂α at α = 0 equals B·C·D = K_y (the cornering stiffness)."""
    h = 1e-6
    slope = (tires.lateral_force_pure(h, fz, 1.0, TP) - tires.lateral_force_pure(-h, fz, 1.0, TP)
             ) / (2 * h)
    assert slope == pytest.approx(float(tires.cornering_stiffness(fz, TP)), rel=1e-6)
    if fz == FZ0:  # at the nominal load K_y = |p_ky1| Fz0 as in the source set
        assert slope == pytest.approx(COMMONROAD_PAC2002.p_ky1 * FZ0, rel=1e-9)


def test_cornering_stiffness_is_degressive_in_load():
    fz = np.array([2000.0, 4000.0, 6000.0, 8000.0])
    per_load = tires.cornering_stiffness(fz, TP) / fz
    assert np.all(np.diff(per_load) < 0)


@pytest.mark.parametrize("mu", [1.0, 0.7, 0.3])
def test_peak_force_is_mu_d_and_symmetric(mu):
    """The pure-slip peak is D = µ p_dy1 (1 + p_dy2 dfz) Fz; F_y(−α) = −F_y(α)."""
    fz = 5000.0
    a = np.linspace(-0.6, 0.6, 4001)
    fy = tires.lateral_force_pure(a, fz, mu, TP)
    d = mu * COMMONROAD_PAC2002.p_dy1 * (1 + COMMONROAD_PAC2002.p_dy2 * (fz - FZ0) / FZ0) * fz
    assert np.max(fy) == pytest.approx(d, rel=1e-4)
    np.testing.assert_allclose(fy, -fy[::-1], atol=1e-9)
    fx = tires.longitudinal_force_pure(np.linspace(-1, 1, 4001), fz, mu, TP)
    dx = mu * COMMONROAD_PAC2002.p_dx1 * (1 + COMMONROAD_PAC2002.p_dx2 * (fz - FZ0) / FZ0) * fz
    assert np.max(fx) == pytest.approx(dx, rel=1e-4)


def test_combined_slip_reduces_both_forces():
    """G_xα and G_yκ are 1 at zero slip of the other direction and fall with it."""
    kappa = np.array([0.0, 0.02, 0.05, 0.1, 0.2])
    gx0, gy0 = tires.combined_weights(0.0, 0.0, TP)
    assert gx0 == pytest.approx(1.0) and gy0 == pytest.approx(1.0)
    _, gy = tires.combined_weights(kappa, 0.05, TP)
    assert gy[0] == pytest.approx(1.0)
    assert np.all(np.diff(gy) < 0) and np.all(gy >= 0)
    alpha = np.array([0.0, 0.02, 0.05, 0.1])
    gx, _ = tires.combined_weights(0.05, alpha, TP)
    assert np.all(np.diff(gx) < 0)
    # the resultant stays near the larger pure-slip peak (the PAC2002 weighting functions of
    # this coefficient set allow ≈ 7 % beyond the friction circle at κ ≈ α ≈ 0.1, not more)
    k, a = np.meshgrid(np.linspace(-0.3, 0.3, 61), np.linspace(-0.3, 0.3, 61))
    fx, fy = tires.tire_forces(k, a, 4000.0, 1.0, TP)
    assert np.max(np.hypot(fx, fy)) <= 1.10 * COMMONROAD_PAC2002.p_dx1 * 4000.0


@pytest.mark.parametrize("fx_demand", [-3000.0, -800.0, 200.0, 1500.0, 3000.0])
def test_slip_for_force_round_trip(fx_demand):
    """The quasi-static slip gives about the demanded force through the full Magic Formula."""
    fz, alpha = 4500.0, 0.02
    kappa = tires.slip_for_force(fx_demand, alpha, fz, 1.0, TP)
    fx, _ = tires.tire_forces(kappa, alpha, fz, 1.0, TP)
    # the closed-form inverse neglects E_x: a few per cent below ~70 % of the capacity
    assert fx == pytest.approx(fx_demand, rel=0.08)
    assert np.sign(kappa) == np.sign(fx_demand)


def test_slip_for_force_limits_to_capacity():
    kappa = tires.slip_for_force(1e6, 0.0, 4000.0, 0.3, TP)
    fx, _ = tires.tire_forces(kappa, 0.0, 4000.0, 0.3, TP)
    d = 0.3 * COMMONROAD_PAC2002.p_dx1 * 4000.0
    assert 0.85 * d < fx <= d


def test_compiled_kernels_match_numpy():
    rng = np.random.default_rng(3)
    for _ in range(50):
        k = rng.uniform(-0.2, 0.2)
        a = rng.uniform(-0.4, 0.4)
        fz = rng.uniform(500.0, 8000.0)
        mu = rng.choice([1.0, 0.7, 0.3])
        fx, fy = tires.tire_forces(k, a, fz, mu, TP)
        ta = math.tan(a)  # the kernels take PAC2002's α* = tan α
        assert tires.lateral_force_combined_jit(k, ta, fz, mu, TP) == pytest.approx(fy, rel=1e-6,
                                                                                     abs=1e-6)
        assert tires.longitudinal_force_combined_jit(k, ta, fz, mu, TP) == pytest.approx(
            fx, rel=1e-6, abs=1e-6)
        f = rng.uniform(-2000, 2000)
        assert tires.slip_for_force_jit(f, ta, fz, mu, TP, 0.95) == pytest.approx(
            float(tires.slip_for_force(f, a, fz, mu, TP)), rel=1e-9, abs=1e-12)
        assert tires.cornering_stiffness_jit(fz, TP) == pytest.approx(
            float(tires.cornering_stiffness(fz, TP)), rel=1e-12)


def test_zero_load_gives_finite_zero_force():
    assert tires.lateral_force_combined_jit(0.01, 0.1, 0.0, 1.0, TP) == pytest.approx(0.0, abs=2)
    assert math.isfinite(tires.slip_for_force_jit(100.0, 0.0, 0.0, 1.0, TP, 0.95))
