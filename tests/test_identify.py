"""Vehicle identification from logs without a reference: recovered against known simulator
parameters (the plant's effective linear axle stiffness, a steering offset and a wheel-speed
scale written into the sensor channels), and what is not excited is named."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sideslip.errors import VehicleError
from sideslip.identify import identify_vehicle
from sideslip.signals.calibration import apply_steer_offset, steer_offset_applied_rad
from sideslip.signals.recording import Recording, RecordingMeta
from sideslip.signals.schema import WHEEL_SPEEDS
from sideslip.sim import SensorConfig, measure, simulate
from sideslip.sim.scenarios import city
from sideslip.vehicle.dynamics import PlantParams
from sideslip.vehicle.presets import STADTPILOT_A6, VehicleParams

PLANT = PlantParams()
#: Known errors written into the logged channels.
OFFSET_RAD = math.radians(1.5)
WHEEL_SCALE = 1.025
#: The base the user starts from: right mass and geometry, stiffnesses 40 % low (ratio kept).
BASE = STADTPILOT_A6.replace(cornering_stiffness_front_npr=0.6 * 1.2e5,
                             cornering_stiffness_rear_npr=0.6 * 1.5e5)


def _foreign(rec: Recording) -> Recording:
    """The recording as a car with a steering zero offset and a wheel-radius error logs it."""
    return rec.with_channels(steer_angle_rad=rec["steer_angle_rad"] + OFFSET_RAD,
                             **{w: rec[w] * WHEEL_SCALE for w in WHEEL_SPEEDS})


@pytest.fixture(scope="module")
def city_logs() -> list[Recording]:
    """Three 5-minute city drives (stops, straights, turns up to ≈ 0.3 g), realistic sensors."""
    rng = np.random.default_rng(11)
    res = simulate([city(rng, 300.0, 1.0, f"city{i}") for i in range(3)], PLANT)
    return [_foreign(measure(r.truth, PLANT, SensorConfig(), np.random.default_rng(i),
                             RecordingMeta(name=r.scenario.name, vehicle="stadtpilot-a6")))
            for i, r in enumerate(res)]


def test_recovers_offset_stiffness_and_wheel_scale(city_logs: list[Recording]) -> None:
    idn = identify_vehicle(city_logs, BASE)
    v = idn.vehicle
    # the sensor model adds its own offset per drive (σ 0.7° at the steering wheel, 0.04° at
    # the road wheel), so the truth is OFFSET_RAD to within that
    assert abs(math.degrees(v.steer_offset_rad - OFFSET_RAD)) < 0.2
    cf, cr = PLANT.effective_axle_cornering_stiffness_npr()
    assert abs(v.cornering_stiffness_front_npr / cf - 1) < 0.15
    assert abs(v.cornering_stiffness_rear_npr / cr - 1) < 0.15
    k_true = PLANT.linear_understeer_gradient_rad_per_mps2()
    k = idn.estimates["understeer_gradient_rad_per_mps2"]
    assert k.excited and abs(k.value / k_true - 1) < 0.15
    s = idn.estimates["wheel_speed_scale"]
    assert s.excited and abs(s.value / WHEEL_SCALE - 1) < 0.01
    assert v.wheel_radius_m == pytest.approx(BASE.wheel_radius_m / s.value)
    for name in ("steer_offset_rad", "cornering_stiffness_front_npr", "wheel_radius_m"):
        assert name not in v.assumptions
        assert idn.estimates[name].sigma > 0
    # the split between the axles is the base's, and the result says so
    assert v.cornering_stiffness_front_npr / v.cornering_stiffness_rear_npr == pytest.approx(0.8)
    assert any("only the combination" in w for w in idn.warnings)
    assert any("steer_offset_rad" in line for line in idn.lines())


def test_identified_vehicle_round_trips_through_toml(city_logs: list[Recording],
                                                     tmp_path: Path) -> None:
    v = identify_vehicle(city_logs, BASE).vehicle
    v.to_toml(tmp_path / "car.toml")
    back = VehicleParams.from_toml(tmp_path / "car.toml")
    assert back == v and back.steer_offset_rad == v.steer_offset_rad != 0.0


def test_without_a_gnss_speed_the_wheel_scale_is_not_identified(
        city_logs: list[Recording]) -> None:
    recs = [r.without("vx_ref_mps", "vy_ref_mps", "beta_ref_rad") for r in city_logs]
    idn = identify_vehicle(recs, BASE)
    assert not idn.estimates["wheel_speed_scale"].excited
    assert "wheel_radius_m" in idn.vehicle.assumptions
    assert idn.vehicle.wheel_radius_m == BASE.wheel_radius_m
    assert any("wheel-speed scale not identified" in w for w in idn.warnings)
    # relative scales of the wheels are still there
    assert "wheel_speed_fl_relative_scale" in idn.estimates


def _straight_log(n: int = 3000, offset_rad: float = 0.01, seed: int = 0) -> Recording:
    """60 s of straight driving at 15 m/s with a noisy steering angle about ``offset_rad``."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 50.0
    v = np.full(n, 15.0)
    ch = {"ax_mps2": 0.02 * rng.standard_normal(n), "ay_mps2": 0.05 * rng.standard_normal(n),
          "yaw_rate_radps": 0.002 * rng.standard_normal(n),
          "steer_angle_rad": offset_rad + 0.001 * rng.standard_normal(n),
          **{w: v + 0.02 * rng.standard_normal(n) for w in WHEEL_SPEEDS}}
    return Recording(t, ch, RecordingMeta(name="straight"))


def test_a_log_without_cornering_names_what_it_cannot_identify() -> None:
    idn = identify_vehicle([_straight_log()], BASE)
    assert abs(idn.vehicle.steer_offset_rad - 0.01) < 2e-4
    assert not idn.estimates["understeer_gradient_rad_per_mps2"].excited
    assert any("0.15 g" in w and "not identified" in w for w in idn.warnings)
    for name in ("cornering_stiffness_front_npr", "cornering_stiffness_rear_npr",
                 "wheel_radius_m"):
        assert name in idn.vehicle.assumptions
    assert idn.vehicle.cornering_stiffness_front_npr == BASE.cornering_stiffness_front_npr


def test_steer_offset_is_applied_once_and_identify_sees_through_it() -> None:
    rec = _straight_log(offset_rad=0.012)
    car = BASE.replace(steer_offset_rad=0.01)
    once = apply_steer_offset(rec, car)
    assert steer_offset_applied_rad(once) == 0.01
    assert np.allclose(once["steer_angle_rad"], rec["steer_angle_rad"] - 0.01)
    assert apply_steer_offset(once, car) is once  # idempotent
    other = apply_steer_offset(once, car.replace(steer_offset_rad=0.004))
    assert np.allclose(other["steer_angle_rad"], rec["steer_angle_rad"] - 0.004)
    assert any("steering zero offset" in n for n in other.meta.notes)
    # identification of a corrected log gives the total offset of the logged channel
    assert abs(identify_vehicle([once], BASE).vehicle.steer_offset_rad - 0.012) < 2e-4


def test_steer_offset_in_degrees_is_refused() -> None:
    with pytest.raises(VehicleError, match="steer_offset_rad.*degrees"):
        STADTPILOT_A6.replace(steer_offset_rad=10.9)
