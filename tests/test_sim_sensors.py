"""Sensor models: σ, bias, quantisation and leakage as configured; ideal sensors exact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sideslip.signals import RecordingMeta
from sideslip.sim.integrate import TRUTH_COLUMNS
from sideslip.sim.sensors import InertialErrors, SensorConfig, inertial_errors, measure
from sideslip.units import G_MPS2
from sideslip.vehicle.dynamics import PlantParams

PLANT = PlantParams()


def _truth(n: int = 2000, vx: float = 20.0, vy: float = 0.0, ay: float = 0.0, r: float = 0.0,
           sw: float = 0.0) -> np.ndarray:
    """A constant 100 Hz truth (columns TRUTH_COLUMNS)."""
    t = np.zeros((n, len(TRUTH_COLUMNS)))
    c = {name: i for i, name in enumerate(TRUTH_COLUMNS)}
    t[:, c["t_s"]] = np.arange(n) / 100.0
    t[:, c["vx_mps"]] = vx
    t[:, c["vy_mps"]] = vy
    t[:, c["ay_mps2"]] = ay
    t[:, c["ayf_mps2"]] = ay
    t[:, c["yaw_rate_radps"]] = r
    t[:, c["steering_wheel_angle_rad"]] = sw
    for w in ("fl", "fr", "rl", "rr"):
        t[:, c[f"wheel_speed_{w}_mps"]] = vx
    return t


def test_white_noise_sigma_as_configured():
    err = InertialErrors(noise_sd=0.05, bias_sd=0.0, bias_drift_per_sqrt_s=0.0, scale_sd=0.0,
                         quantum=0.0)
    y = inertial_errors(np.zeros(200_000), 50.0, err, np.random.default_rng(1))
    assert np.std(y) == pytest.approx(0.05, rel=0.01)
    assert abs(np.mean(y)) < 5 * 0.05 / math.sqrt(y.size)


def test_bias_sigma_as_configured():
    """The per-recording bias has the configured σ over many recordings (±6 %, 1000 draws)."""
    err = InertialErrors(0.0, 0.08, 0.0, 0.0, 0.0)
    rng = np.random.default_rng(2)
    biases = [float(np.mean(inertial_errors(np.zeros(10), 50.0, err, rng))) for _ in range(1000)]
    assert np.std(biases) == pytest.approx(0.08, rel=0.06)


def test_bias_drift_is_a_random_walk():
    """Variance of the drift grows like q²·t (q the random-walk density)."""
    q = 0.01
    err = InertialErrors(0.0, 0.0, q, 0.0, 0.0)
    rng = np.random.default_rng(3)
    ends = [inertial_errors(np.zeros(50 * 100), 50.0, err, rng)[-1] for _ in range(400)]
    assert np.std(ends) == pytest.approx(q * math.sqrt(100.0), rel=0.1)


def test_scale_error_and_quantisation():
    err = InertialErrors(0.0, 0.0, 0.0, 0.02, 0.01)
    rng = np.random.default_rng(4)
    y = inertial_errors(np.full(100, 5.0), 50.0, err, rng)
    np.testing.assert_allclose(y / 0.01, np.round(y / 0.01), atol=1e-9)
    ratios = [inertial_errors(np.full(3, 5.0), 50.0, InertialErrors(0, 0, 0, 0.02, 0.0),
                              rng)[0] / 5.0 for _ in range(500)]
    assert np.std(ratios) == pytest.approx(0.02, rel=0.1)


def test_ideal_sensors_reproduce_the_truth():
    truth = _truth(ay=3.0, r=0.15, sw=0.3)
    rec = measure(truth, PLANT, SensorConfig.ideal(), np.random.default_rng(0),
                  RecordingMeta(name="ideal", rate_hz=50.0))
    assert len(rec) == 1000 and rec.meta.rate_hz == 50.0
    np.testing.assert_allclose(rec["ay_mps2"], 3.0)
    np.testing.assert_allclose(rec["yaw_rate_radps"], 0.15)
    np.testing.assert_allclose(rec["steer_angle_rad"], 0.3 / PLANT.vehicle.steering_ratio)
    np.testing.assert_allclose(rec["wheel_speed_rl_mps"], 20.0)
    np.testing.assert_allclose(rec["beta_ref_rad"], 0.0, atol=1e-12)
    np.testing.assert_allclose(rec["vx_ref_mps"], 20.0, rtol=1e-9)


def test_gravity_leakage_from_roll_adds_to_ay():
    """In a left turn the body rolls right (φ > 0): the sensor reads ay·cosφ + g·sinφ."""
    ay = 4.0
    cfg = SensorConfig.ideal().replace(gravity_leakage=True)
    rec = measure(_truth(ay=ay), PLANT, cfg, np.random.default_rng(0), RecordingMeta(name="l"))
    phi = PLANT.roll_gradient_rad_per_mps2 * ay
    np.testing.assert_allclose(rec["ay_mps2"], ay * math.cos(phi) + G_MPS2 * math.sin(phi))
    assert rec["ay_mps2"][0] > ay


def test_reference_beta_noise_is_about_a_tenth_of_a_degree():
    vy = 20.0 * math.tan(math.radians(2.0))
    rec = measure(_truth(n=40_000, vy=vy), PLANT, SensorConfig(), np.random.default_rng(5),
                  RecordingMeta(name="ref"))
    e = rec["beta_ref_rad"][100:-100] - math.atan2(vy, 20.0)
    assert 0.05 < math.degrees(np.std(e)) < 0.15


def test_steering_measured_at_the_wheel_with_offset_and_resolution():
    cfg = SensorConfig.ideal().replace(steer_offset_sd_rad=math.radians(1.0),
                                       steer_resolution_rad=math.radians(0.1))
    sw = math.radians(33.33)
    rec = measure(_truth(sw=sw), PLANT, cfg, np.random.default_rng(6), RecordingMeta(name="s"))
    meas_sw = rec["steer_angle_rad"] * PLANT.vehicle.steering_ratio
    np.testing.assert_allclose(meas_sw / math.radians(0.1), np.round(meas_sw / math.radians(0.1)),
                               atol=1e-6)
    offset = meas_sw[0] - sw
    assert 0 < abs(offset) < math.radians(4.0)
    assert np.ptp(meas_sw) == 0.0  # constant offset, no noise configured


def test_wheel_radius_error_scales_wheel_speeds():
    cfg = SensorConfig.ideal().replace(wheel_radius_error_sd=0.01)
    rng = np.random.default_rng(7)
    ratios = []
    for _ in range(100):
        rec = measure(_truth(n=20), PLANT, cfg, rng, RecordingMeta(name="w"))
        ratios.append(rec["wheel_speed_fl_mps"][0] / 20.0)
    assert np.std(ratios) == pytest.approx(0.01, rel=0.2)
