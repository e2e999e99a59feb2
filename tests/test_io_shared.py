"""Readers on the real logs in ../shared/data (skipped with a message where they are absent)."""

from __future__ import annotations

import numpy as np
import pytest
from tests.conftest import shared_path

import sideslip.io as sio
from sideslip.io.me227 import vehicle_params_from_mat
from sideslip.signals.validation import check_steering_scale
from sideslip.units import G_MPS2
from sideslip.vehicle.presets import ME227_2021, REVS_250LM

pytestmark = pytest.mark.shared_data


def test_stanford_250lm() -> None:
    d = shared_path("stanford-250lm")
    recs = sio.read(d)
    assert len(recs) == 1
    rec = recs[0]
    assert rec.meta.rate_hz == 100.0
    assert len(rec) == 55001
    assert rec.duration_s == pytest.approx(550.0, abs=1e-6)
    ay_max_g = np.abs(rec["ay_mps2"]).max() / G_MPS2
    assert 1.3 <= ay_max_g <= 1.7
    # the yaw rate is in rad/s: a car turns at well under 3.5 rad/s, and ay ≈ v·r in turns
    r = rec["yaw_rate_radps"]
    assert 0.3 < np.abs(r).max() < 1.5
    vr = rec["speed_mps"] * r
    turning = np.abs(vr) > 5.0
    assert turning.sum() > 10000
    assert np.median(rec["ay_mps2"][turning] / vr[turning]) == pytest.approx(1.0, abs=0.15)
    # ...and the file the reader ignores really is in deg/s (the README's trap)
    filt = np.loadtxt(d / "yawRateFilt.txt")
    big = np.abs(r) > 0.2
    assert np.median(filt[big] / r[big]) == pytest.approx(np.degrees(1.0), rel=0.05)
    assert rec.meta.speed_source == "reference vx (INS)"
    # the mapped readers' steering cross-check accepts this car at the limit (δ/δ_kin ≈ 1.7)
    check_steering_scale(rec, REVS_250LM, None)


def test_every_me227_file_reads_with_four_wheel_speeds() -> None:
    d = shared_path("me227-2021")
    files = sorted(d.glob("*.mat"))
    assert len(files) == 31
    recs = sio.read(d)
    names = {r.meta.name.split("#")[0] for r in recs}
    assert names == {f.stem for f in files}
    for rec in recs:
        assert rec.has_wheel_speeds, rec.meta.name
        assert rec.meta.rate_hz == 100.0
        assert np.all(np.isfinite(rec.matrix(list(rec.names))))
        assert np.allclose(np.diff(rec.t_s), 0.01)
        check_steering_scale(rec, ME227_2021, None)  # δ/δ_kin ≈ 1.1: accepted
    total_s = sum(r.duration_s for r in recs)
    assert 25 * 60 < total_s < 35 * 60  # README: ~31 min


def test_me227_preset_matches_params_in_the_logs() -> None:
    d = shared_path("me227-2021")
    for f in sorted(d.glob("*.mat"))[::5]:
        pv = vehicle_params_from_mat(f)
        v = ME227_2021
        assert pv["m"] == pytest.approx(v.mass_kg)
        assert pv["a"] == pytest.approx(v.lf_m)
        assert pv["b"] == pytest.approx(v.lr_m)
        assert pv["Izz"] == pytest.approx(v.yaw_inertia_kgm2)
        assert pv["hcg"] == pytest.approx(v.cog_height_m)
        assert pv["trackFront"] == pytest.approx(v.track_front_m)
        assert pv["trackRear"] == pytest.approx(v.track_rear_m)
        assert pv["Cf"] == pytest.approx(v.cornering_stiffness_front_npr)
        assert pv["Cr"] == pytest.approx(v.cornering_stiffness_rear_npr)
        assert pv["muF"] == pytest.approx(v.mu_nominal)
        assert pv["Re"] == pytest.approx(v.wheel_radius_m)
        assert pv["steerRatioMod"] == pytest.approx(v.steering_ratio)
        assert list(np.atleast_1d(pv["driveDistro"])) == [1, 0] and v.driven_axle == "front"
        assert pv["L"] == pytest.approx(v.wheelbase_m, abs=2e-3)  # the log rounds L to 2.63 m


def test_me227_log_through_a_mapping_file(tmp_path) -> None:
    """A user mapping with struct.field columns reads an ME227 log like the built-in reader."""
    f = shared_path("me227-2021", "group1controller_2021-05-15_aa.mat")
    m = tmp_path / "me227.toml"
    m.write_text("""
[log]
vehicle = "me227-2021"
time = { column = "t_10ms", unit = "s" }
[channels.ay_mps2]
column = "calc.ayCGFilt_mps2"
unit = "m/s^2"
[channels.yaw_rate_radps]
column = "OxTSData.yawRate_radps"
unit = "rad/s"
[channels.steer_angle_rad]
column = "vehicleData.pinionAngle_rad"
unit = "rad"
steering_wheel = true
""" + "".join(f"""[channels.wheel_speed_{w}_mps]
column = "vehicleData.{c}wheelSpeed_mps"
unit = "m/s"
""" for w, c in (("fl", "LF"), ("fr", "RF"), ("rl", "LR"), ("rr", "RR"))))
    mapped = sio.read(f, mapping=m)
    builtin = sio.read(f)
    assert len(mapped) == len(builtin)
    a, b = mapped[0], builtin[0]
    assert len(a) == len(b)
    np.testing.assert_allclose(a["ay_mps2"], b["ay_mps2"])
    np.testing.assert_allclose(a["wheel_speed_rr_mps"], b["wheel_speed_rr_mps"])
    # pinion angle / steering ratio ≈ the logged road-wheel angle
    moving = np.abs(b["steer_angle_rad"]) > 0.05
    ratio = np.median(a["steer_angle_rad"][moving] / b["steer_angle_rad"][moving])
    assert ratio == pytest.approx(1.0, abs=0.15)
