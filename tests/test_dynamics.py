"""The two-track plant against closed-form answers and against commonroad-vehicle-models
(its single-track model ``vehicle_dynamics_st`` and its multi-body model ``vehicle_dynamics_mb``).

Tolerances are stated at each assertion. The commonroad single-track model (Althoff &
Würsching, "CommonRoad: Vehicle Models", 2020) has linear tires, no load transfer, no
relaxation and no compliance; for the comparison our plant is configured the same way as far
as it can be (load-proportional slip stiffness, no compliance, no Ackermann, short relaxation
length) and both get the same mass, geometry, inertia and cornering stiffness per unit load.
What is left (Magic Formula curvature, drive force to hold speed, drag) is small at ≤ 0.3 g.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from tests.conftest import commonroad_mb_rk4

from sideslip.errors import SimulationError
from sideslip.sim import Scenario, simulate
from sideslip.sim.drivers import DriverParams
from sideslip.units import G_MPS2
from sideslip.vehicle.dynamics import (
    PlantParams,
    evaluate,
    initial_state,
    linear_single_track_steady_state,
)
from sideslip.vehicle.tire_params import COMMONROAD_PAC2002

RATE = 100.0


def _cr_equivalent() -> tuple[PlantParams, object]:
    from vehiclemodels.parameters_vehicle2 import parameters_vehicle2

    tire = COMMONROAD_PAC2002.replace(p_ky2=1e6, p_dy2=0.0, p_dx2=0.0,
                                      relaxation_length_y_m=0.05)
    plant = PlantParams(tire_front=tire, tire_rear=tire, steering_compliance_rad_per_n=0.0,
                        ackermann_fraction=0.0)
    v = plant.vehicle
    p = parameters_vehicle2()
    p.m, p.a, p.b, p.I_z, p.h_s = v.mass_kg, v.lf_m, v.lr_m, v.yaw_inertia_kgm2, v.cog_height_m
    p.tire.p_ky1, p.tire.p_dy1 = -tire.p_ky1, tire.p_dy1
    p.steering.v_max, p.steering.v_min, p.steering.max, p.steering.min = 10.0, -10.0, 1.0, -1.0
    return plant, p


def _steer_run(plant: PlantParams, speed: float, delta_road: np.ndarray, mu: float = 1.0,
               name: str = "t") -> tuple[np.ndarray, np.ndarray, object]:
    n = delta_road.size
    sc = Scenario(name, "test", mu, n / RATE, initial_state(speed),
                  steer_table=delta_road * plant.vehicle.steering_ratio,
                  speed_table=np.full(n, speed), driver=DriverParams(speed_gain_per_s=3.0))
    r = simulate([sc], plant)[0]
    assert r.ok, r.error
    return r.column("yaw_rate_radps"), np.arctan2(r.column("vy_mps"), r.column("vx_mps")), r


def _commonroad_st(p: object, speed: float, delta_road: np.ndarray) -> tuple[np.ndarray, ...]:
    """commonroad's single-track model, RK4 at 1 kHz, steering-rate input from the table."""
    from vehiclemodels.vehicle_dynamics_st import vehicle_dynamics_st

    x = np.array([0, 0, delta_road[0], speed, 0, 0, 0.0])
    rate = np.gradient(delta_road, 1.0 / RATE)
    h = 1e-3
    r, b = [], []
    for k in range(delta_road.size):
        r.append(x[5])
        b.append(x[6])
        u = [rate[k], 0.0]

        def f(xx: np.ndarray, u: list[float] = u) -> np.ndarray:
            return np.array(vehicle_dynamics_st(xx, u, p))

        for _ in range(int(1.0 / (RATE * h))):
            k1 = f(x)
            k2 = f(x + h / 2 * k1)
            k3 = f(x + h / 2 * k2)
            k4 = f(x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(r), np.array(b)


@pytest.mark.parametrize("speed,delta", [(15.0, 0.03), (25.0, 0.012)])
def test_steady_cornering_agrees_with_commonroad_single_track(speed, delta):
    plant, p = _cr_equivalent()
    n = int(4.0 * RATE)
    d = np.clip((np.arange(n) / RATE - 0.3) / 0.3, 0, 1) * delta
    r_ours, b_ours, _ = _steer_run(plant, speed, d)
    r_cr, b_cr = _commonroad_st(p, speed, d)
    # steady state (last second): yaw rate within 1 %, β within 0.05° (the Magic Formula's
    # curvature at 0.3 g makes the rear slip a little larger than the linear tire's)
    assert np.mean(r_ours[-100:]) == pytest.approx(np.mean(r_cr[-100:]), rel=0.01)
    assert abs(np.mean(b_ours[-100:]) - np.mean(b_cr[-100:])) < math.radians(0.05)
    # and both agree with the closed-form linear single-track steady state (0.5 %)
    v = plant.vehicle
    m, L = v.mass_kg, v.wheelbase_m
    k_load = plant.tire_front.p_ky1  # N/rad per N of load, both axles
    veh = v.replace(cornering_stiffness_front_npr=k_load * m * 9.81 * v.lr_m / L,
                    cornering_stiffness_rear_npr=k_load * m * 9.81 * v.lf_m / L)
    r_lin, b_lin, _ = linear_single_track_steady_state(speed, delta, veh)
    assert np.mean(r_cr[-100:]) == pytest.approx(r_lin, rel=0.005)
    assert np.mean(b_cr[-100:]) == pytest.approx(b_lin, abs=math.radians(0.01))


def test_step_steer_transient_agrees_with_commonroad_single_track():
    """ISO 7401-like step (0.25 g at 20 m/s): yaw-rate histories within 3 % of the steady value."""
    plant, p = _cr_equivalent()
    n = int(3.0 * RATE)
    d = np.clip((np.arange(n) / RATE - 0.5) / 0.15, 0, 1) * 0.02
    r_ours, b_ours, _ = _steer_run(plant, 20.0, d)
    r_cr, b_cr = _commonroad_st(p, 20.0, d)
    r_ss = float(np.mean(r_cr[-50:]))
    assert np.max(np.abs(r_ours - r_cr)) < 0.03 * r_ss
    assert np.max(np.abs(b_ours - b_cr)) < math.radians(0.06)


def test_linear_understeer_gradient_matches_effective_cornering_stiffness():
    """δ − L/R = K·ay at low |ay|, with K = m/L (lr/Cf − lf/Cr) from the plant's B·C·D."""
    plant = PlantParams()
    v = plant.vehicle
    k_expected = plant.linear_understeer_gradient_rad_per_mps2()
    scen = []
    speeds = (12.0, 18.0, 24.0)
    for speed in speeds:
        delta = (v.wheelbase_m + k_expected * speed**2) * 0.08 * G_MPS2 / speed**2
        n = int(5.0 * RATE)
        d = np.clip((np.arange(n) / RATE - 0.3) / 0.5, 0, 1) * delta
        scen.append(Scenario(f"u{speed}", "test", 1.0, n / RATE, initial_state(speed),
                             steer_table=d * v.steering_ratio, speed_table=np.full(n, speed),
                             driver=DriverParams(speed_gain_per_s=3.0)))
    ks = []
    for sc, res in zip(scen, simulate(scen, plant), strict=True):
        assert res.ok
        r = np.mean(res.column("yaw_rate_radps")[-100:])
        u = np.hypot(np.mean(res.column("vx_mps")[-100:]), np.mean(res.column("vy_mps")[-100:]))
        ay = np.mean(res.column("ay_mps2")[-100:])
        delta = sc.steer_table[-1] / v.steering_ratio
        ks.append((delta - v.wheelbase_m * r / u) / ay)
    # within 3 % (measured: 0.6 %; the drive force that holds the speed and the lateral load
    # transfer are the plant's extras the linear formula does not know)
    assert np.mean(ks) == pytest.approx(k_expected, rel=0.03)
    assert k_expected > 0  # the A6 understeers


@pytest.mark.parametrize("mu", [1.0, 0.3])
def test_lateral_acceleration_saturates_near_mu_g(mu):
    """ISO 4138-like circle (R 40 m) with speed rising past the limit: max |ay| ≈ µ g."""
    from sideslip.sim.scenarios import iso4138_circle

    sc = iso4138_circle(np.random.default_rng(0), 90.0, mu, f"limit-{mu}")
    sc = Scenario(sc.name, sc.label, mu, sc.duration_s, sc.x0, sc.path,
                  speed_table=sc.speed_table, driver=sc.driver)
    res = simulate([sc])[0]
    assert res.ok
    ay = np.abs(res.column("ay_mps2"))
    ay_s = np.convolve(ay, np.ones(50) / 50, mode="valid")  # 0.5 s mean: quasi-steady values
    # tire peak µ·p_dy1·(1 + p_dy2 dfz) ≈ 1.05 µ at the static loads, less with load transfer
    assert 0.85 * mu * G_MPS2 < ay_s.max() < 1.12 * mu * G_MPS2


def test_iso8855_signs_of_a_left_turn():
    """Left steer: r > 0, ay > 0, outer (right) wheels faster; β > 0 below the tangent speed
    √(l_r L C_r / (m l_f)) ≈ 19 m/s and β < 0 above it (the rear axle's slip angle)."""
    plant = PlantParams()
    n = int(3.0 * RATE)
    _, beta_slow, slow = _steer_run(plant, 10.0, np.full(n, 0.04))
    _, beta_fast, fast = _steer_run(plant, 26.0, np.full(n, 0.015))
    for res in (slow, fast):
        assert res.column("yaw_rate_radps")[-1] > 0
        assert res.column("ay_mps2")[-1] > 0
        assert res.column("wheel_speed_rr_mps")[-1] > res.column("wheel_speed_rl_mps")[-1]
    assert beta_slow[-1] > 0 > beta_fast[-1]


def test_standstill_and_stop_and_go_stay_finite():
    """Stops with waiting times: no NaN, no reversing, speed zero while waiting."""
    from sideslip.sim.scenarios import PathBuilder

    b = PathBuilder().piece(40.0, 0.0, vcap_mps=10.0).stop_here(5.0)
    b.arc(8.0, math.pi / 2, vcap_mps=10.0).piece(30.0, 0.0, vcap_mps=10.0).stop_here(3.0)
    b.piece(40.0, 0.0, vcap_mps=10.0)
    path, x0 = b.build(2.5, 1.5, 2.0, 0.0)
    sc = Scenario("stops", "city", 0.7, 80.0, x0, path, tuple(s for s, _ in b.stops),
                  tuple(d for _, d in b.stops))
    res = simulate([sc])[0]
    assert res.ok
    assert np.all(np.isfinite(res.truth))
    vx = res.column("vx_mps")
    assert vx.min() > -0.05
    assert np.sum(np.abs(vx) < 0.01) > 5.0 * RATE  # it really stood still for ≥ 5 s


def test_watchdog_fails_only_the_bad_scenario():
    n = int(2.0 * RATE)
    good = Scenario("good", "test", 1.0, 2.0, initial_state(10.0), steer_table=np.zeros(n),
                    speed_table=np.full(n, 10.0))
    nan_steer = np.zeros(n)
    nan_steer[50:] = np.nan
    bad = Scenario("nan-steer", "test", 1.0, 2.0, initial_state(10.0), steer_table=nan_steer,
                   speed_table=np.full(n, 10.0))
    # an absurd road (µ = 50) and an unlimited engine: the speed runs away past 100 m/s
    runaway = Scenario("runaway", "test", 50.0, 2.0, initial_state(60.0),
                       steer_table=np.zeros(n), speed_table=np.full(n, 300.0),
                       driver=DriverParams(accel_max_mps2=1e4, speed_gain_per_s=100.0))
    plant = PlantParams(max_drive_force_n=1e8, max_drive_power_w=1e12)
    res = simulate([good, bad, runaway], plant)
    assert res[0].ok and np.all(np.isfinite(res[0].truth))
    with pytest.raises(SimulationError, match=r"nan-steer.*non-finite state at t="):
        raise res[1].error
    with pytest.raises(SimulationError, match=r"runaway.*divergence.*vx="):
        raise res[2].error
    assert res[1].truth is None and res[2].truth is None


def test_batch_equals_single_runs():
    """Scenarios are independent: a batch gives bit-identical results to one-by-one runs."""
    from sideslip.sim.scenarios import city, iso7401_step

    rng = np.random.default_rng(5)
    scs = [city(rng, 40.0, 1.0, "c"), iso7401_step(rng, 30.0, 0.7, "s")]
    batch = simulate(scs)
    for sc, rb in zip(scs, batch, strict=True):
        np.testing.assert_array_equal(simulate([sc])[0].truth, rb.truth)


def test_rhs_is_zero_for_a_car_at_rest():
    dx, aux = evaluate(initial_state(0.0), np.zeros(5), PlantParams())
    np.testing.assert_allclose(dx, 0.0, atol=1e-9)
    assert aux[0] == pytest.approx(0.0, abs=1e-9) and aux[1] == pytest.approx(0.0, abs=1e-9)


def test_steady_cornering_agrees_with_commonroad_multibody():
    """commonroad's multi-body model (29 states: suspension, roll, wheel spin, its own
    Magic Formula from the same coefficient set) with its parameters_vehicle2 car, and our
    plant fed the same mass, geometry, inertia, CoG height and tires: 0.2 g at 15 m/s.

    Yaw rate within 2 %; β within 0.2° (the multi-body model also has roll steer and lateral
    compliance, which our equivalent configuration leaves out).
    """
    from vehiclemodels.parameters_vehicle2 import parameters_vehicle2

    from sideslip.vehicle.presets import VehicleParams

    p = parameters_vehicle2()
    veh = VehicleParams(name="cr-vehicle2", source="commonroad parameters_vehicle2",
                        mass_kg=p.m, lf_m=p.a, lr_m=p.b, track_front_m=p.T_f,
                        track_rear_m=p.T_r, yaw_inertia_kgm2=p.I_z, cog_height_m=p.h_cg,
                        wheel_radius_m=p.R_w, steering_ratio=16.0,
                        cornering_stiffness_front_npr=1e5, cornering_stiffness_rear_npr=1e5)
    tire = COMMONROAD_PAC2002.replace(p_ky2=1e6, p_dy2=0.0, p_dx2=0.0,
                                      relaxation_length_y_m=0.05)
    plant = PlantParams(vehicle=veh, tire_front=tire, tire_rear=tire,
                        steering_compliance_rad_per_n=0.0, ackermann_fraction=0.0,
                        drag_area_m2=0.0, rolling_resistance=0.0)
    speed, duration, delta = 15.0, 4.0, 0.03
    h = 1.0 / 500.0
    t = np.arange(int(duration / h)) * h
    d = np.clip((t - 0.3) / 0.5, 0, 1) * delta
    rate = np.gradient(d, h)
    xs = commonroad_mb_rk4(speed, rate, h)
    r_mb, b_mb = xs[:, 5], np.arctan2(xs[:, 10], xs[:, 3])
    r_ours, b_ours, _ = _steer_run(plant, speed, d[::5])
    assert np.mean(r_ours[-50:]) == pytest.approx(np.mean(r_mb[-250:]), rel=0.02)
    assert abs(np.mean(b_ours[-50:]) - np.mean(b_mb[-250:])) < math.radians(0.2)
