"""Sign and unit checks at low excitation: a short, gentle city drive with a flipped sign or a
wrong unit is refused with a message naming it, and no real or simulated log is refused.

The gentle drive is simulated (``sideslip.sim``: a 20 s city scenario, |ay| ≤ 0.25 g, less
than 0.1 s above 2 m/s²) and rewritten into a foreign CSV (g, deg/s, steering-wheel degrees,
km/h) read with a mapping file.
"""

from __future__ import annotations

import functools
import glob
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from tests.conftest import shared_path, turning_recording

import sideslip.io as sio
from sideslip.errors import UnitError
from sideslip.signals import Recording, RecordingMeta, validate
from sideslip.signals.derived import vehicle_speed
from sideslip.units import G_MPS2
from sideslip.vehicle.presets import STADTPILOT_A6

MAPPING = """
[log]
vehicle = "stadtpilot-a6"
time = {{ column = "Time", unit = "s" }}

[channels.ay_mps2]
column = "LatAcc"
unit = "g"
sign = {ay_sign}

[channels.yaw_rate_radps]
column = "YawRate"
unit = "deg/s"

[channels.steer_angle_rad]
column = "SteeringWheelAngle"
unit = "deg"
steering_wheel = true

[channels.speed_mps]
column = "VehSpd"
unit = "km/h"
"""


@functools.lru_cache(maxsize=1)
def gentle_city_drive() -> Recording:
    """20 s of simulated city driving (seed 3: a junction turn at |ay| ≤ 0.23 g)."""
    from sideslip.sim import SensorConfig, measure, simulate
    from sideslip.sim.scenarios import city
    from sideslip.vehicle.dynamics import PlantParams

    plant = PlantParams()
    res = simulate([city(np.random.default_rng(3), 20.0, 1.0, "gentle-city")], plant)[0]
    assert res.truth is not None
    return measure(res.truth, plant, SensorConfig(), np.random.default_rng(3),
                   RecordingMeta(name="gentle-city", source="simulator",
                                 vehicle="stadtpilot-a6"))


def foreign_csv(tmp_path: Path, rec: Recording, *, flip_ay: bool = False, ay_sign: int = 1,
                speed_factor: float = 3.6) -> tuple[Path, Path]:
    """``rec`` as a logger's CSV (g, deg/s, steering wheel deg, km/h) and its mapping."""
    v = (rec["wheel_speed_rl_mps"] + rec["wheel_speed_rr_mps"]) / 2
    pd.DataFrame({
        "Time": rec.t_s,
        "LatAcc": (-1 if flip_ay else 1) * rec["ay_mps2"] / G_MPS2,
        "YawRate": np.degrees(rec["yaw_rate_radps"]),
        "SteeringWheelAngle": np.degrees(rec["steer_angle_rad"]) * STADTPILOT_A6.steering_ratio,
        "VehSpd": v * speed_factor,
    }).to_csv(tmp_path / "city.csv", index=False)
    (tmp_path / "city.toml").write_text(MAPPING.format(ay_sign=ay_sign))
    return tmp_path / "city.csv", tmp_path / "city.toml"


def test_the_gentle_drive_is_gentle_and_valid() -> None:
    rec = gentle_city_drive()
    ay, v = rec["ay_mps2"], vehicle_speed(rec)
    vr = v * rec["yaw_rate_radps"]
    assert rec.duration_s == pytest.approx(20.0, abs=0.1)
    assert np.max(np.abs(ay)) <= 0.25 * G_MPS2
    assert np.sum(np.abs(vr) > 2.0) < 0.1 * rec.meta.rate_hz  # nothing for a |v·r| > 2 check
    moving = v > 3.0
    assert np.corrcoef(ay[moving], vr[moving])[0, 1] > 0.98
    validate(rec)


def test_flipped_ay_in_a_gentle_drive_is_refused_naming_the_flip(tmp_path: Path) -> None:
    log, mapping = foreign_csv(tmp_path, gentle_city_drive(), flip_ay=True)
    with pytest.raises(UnitError, match=r"ay_mps2 against speed · yaw_rate_radps has slope "
                       r"-1\.\d+ \(correlation -0\.99\).*\\|ay\\| up to 2\.\d m/s².*the sign of "
                       r"ay_mps2 is flipped.*LatAcc"):
        sio.load(log, mapping=mapping)
    # the fix the message names: sign = -1 for the column
    (rec,) = sio.load(log, mapping=foreign_csv(tmp_path, gentle_city_drive(), flip_ay=True,
                                                  ay_sign=-1)[1])
    np.testing.assert_allclose(rec["ay_mps2"], gentle_city_drive()["ay_mps2"], atol=1e-9)


def test_flipped_yaw_rate_and_steering_in_a_gentle_drive_are_named() -> None:
    rec = gentle_city_drive()
    with pytest.raises(UnitError, match=r"the sign of yaw_rate_radps is flipped"):
        validate(rec.with_channels(yaw_rate_radps=-rec["yaw_rate_radps"]))
    with pytest.raises(UnitError, match=r"steer_angle_rad and yaw_rate_radps are "
                       r"anti-correlated.*steering sign is probably flipped"):
        validate(rec.with_channels(steer_angle_rad=-rec["steer_angle_rad"]))


def test_wrong_units_in_a_gentle_drive_are_named(tmp_path: Path) -> None:
    rec = gentle_city_drive()
    with pytest.raises(UnitError, match=r"slope 0\.1\d* .*ay_mps2 is in g"):
        validate(rec.with_channels(ay_mps2=rec["ay_mps2"] / G_MPS2))
    log, mapping = foreign_csv(tmp_path, rec, speed_factor=3.6 * 3.6)  # km/h declared, ×3.6
    with pytest.raises(UnitError, match=r"slope 0\.[23]\d* .*speed channels are in km/h.*VehSpd"):
        sio.load(log, mapping=mapping)


def test_straight_driving_with_an_ay_offset_is_not_judged() -> None:
    # a banked road and a sensor offset: ay = 0.4 m/s² + noise while v·r is noise
    rec = turning_recording(n=1500, amplitude_rad=0.0)
    rng = np.random.default_rng(5)
    validate(rec.with_channels(ay_mps2=0.4 + 0.1 * rng.standard_normal(len(rec)),
                               yaw_rate_radps=0.003 * rng.standard_normal(len(rec))))


def test_no_false_alarm_on_the_real_logs() -> None:
    n = 0
    for path in [shared_path("stanford-250lm"),
                 *map(Path, sorted(glob.glob(str(shared_path("me227-2021") / "*.mat"))))]:
        for rec in sio.load(path):  # reading validates; validate again at the observers' rate
            validate(rec, gaps=False)
            n += 1
    assert n == 32  # the race car and the 31 ME227 runs


def test_no_false_alarm_on_the_quick_simulated_data_set() -> None:
    from sideslip.sim import build_dataset

    recs = build_dataset("quick", seed=0)
    assert len(recs) >= 10
    for rec in recs:
        validate(rec)
