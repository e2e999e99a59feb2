import numpy as np
import pytest
from tests.conftest import turning_recording

from sideslip.errors import NonFiniteError, TimeBaseError, UnitError
from sideslip.signals import Recording, split_at_gaps, validate
from sideslip.units import G_MPS2


def _replace(rec: Recording, **chans) -> Recording:
    return rec.with_channels(**chans)


def test_good_recording_passes(turning):
    assert validate(turning) is turning


def test_nan_run_names_channel_and_span(turning):
    ay = turning["ay_mps2"].copy()
    ay[100:110] = np.nan
    with pytest.raises(NonFiniteError, match=r"ay_mps2 has 10 NaN/inf samples .* t=2\.000-2\.180 s"):
        validate(_replace(turning, ay_mps2=ay))


def test_steering_in_degrees_is_caught(turning):
    with pytest.raises(UnitError, match=r"steer_angle_rad reaches .*degrees"):
        validate(_replace(turning, steer_angle_rad=np.degrees(turning["steer_angle_rad"])))


def test_yaw_rate_in_deg_per_s_is_caught():
    rec = turning_recording(amplitude_rad=0.08)
    with pytest.raises(UnitError, match=r"yaw_rate_radps reaches .*deg/s"):
        validate(_replace(rec, yaw_rate_radps=np.degrees(rec["yaw_rate_radps"])))


def test_speed_in_kmh_is_caught_by_physics(turning):
    wheels = {k: turning[k] * 3.6 for k in turning.names if k.startswith("wheel_speed")}
    with pytest.raises(UnitError, match=r"slope 0\.27.*km/h"):
        validate(_replace(turning, **wheels))


def test_acceleration_in_g_is_caught_by_physics(turning):
    with pytest.raises(UnitError, match=r"ay_mps2 against speed · yaw_rate_radps has slope 0\.1.*in g"):
        validate(_replace(turning, ay_mps2=turning["ay_mps2"] / G_MPS2))


def test_flipped_ay_sign_is_caught(turning):
    with pytest.raises(UnitError, match=r"slope -1 .*the sign of ay_mps2 is flipped"):
        validate(_replace(turning, ay_mps2=-turning["ay_mps2"]))


def test_flipped_yaw_rate_sign_is_named(turning):
    # the steering angle sides with ay, so the yaw rate is the flipped one
    with pytest.raises(UnitError, match=r"the sign of yaw_rate_radps is flipped"):
        validate(_replace(turning, yaw_rate_radps=-turning["yaw_rate_radps"]))


def test_flipped_sign_without_steering_names_both(turning):
    rec = turning.without("steer_angle_rad")
    with pytest.raises(UnitError, match=r"ay_mps2 or yaw_rate_radps has the wrong sign"):
        validate(_replace(rec, ay_mps2=-rec["ay_mps2"]))


def test_flipped_steering_sign_is_caught(turning):
    with pytest.raises(UnitError, match="steering sign is probably flipped"):
        validate(_replace(turning, steer_angle_rad=-turning["steer_angle_rad"]))


def test_one_wheel_in_other_unit_is_caught(turning):
    with pytest.raises(UnitError, match="wheel_speed_rr_mps"):
        validate(_replace(turning, wheel_speed_rr_mps=turning["wheel_speed_rr_mps"] / 0.334))


def test_gap_raises_then_split_repairs():
    rec = turning_recording(n=1000)
    t = rec.t_s.copy()
    t[500:] += 2.0  # a 2 s gap
    gappy = Recording(t, rec.channels, rec.meta)
    with pytest.raises(TimeBaseError, match=r"1 time gap.*2020 ms long at t=9\.980-12\.000 s"):
        validate(gappy)
    segs = split_at_gaps(gappy)
    assert [len(s) for s in segs] == [500, 500]
    assert [s.meta.segment for s in segs] == [0, 1]
    assert "split at 1 time gap" in segs[1].meta.notes[-1]
    for s in segs:
        validate(s)


def test_dead_channel_is_caught():
    from sideslip.errors import SignalError

    rec = turning_recording(n=3000)
    with pytest.raises(SignalError, match=r"yaw_rate_radps is constant at 0 over all 3000"):
        validate(rec.with_channels(yaw_rate_radps=np.zeros(3000)))


def test_clipped_channel_is_caught():
    from sideslip.errors import SignalError

    rec = turning_recording(n=3000, amplitude_rad=0.06, v_mps=20.0)  # |ay| up to ~9 m/s²
    clipped = np.clip(rec["ay_mps2"], -6.0, 6.0)
    with pytest.raises(SignalError, match=r"ay_mps2 sits at its extreme value 6 .*saturates"):
        validate(rec.with_channels(ay_mps2=clipped))


def test_steady_circle_is_not_mistaken_for_clipping():
    # a steady circle logged by a quantising sensor repeats its extreme value for a long time
    rec = turning_recording(n=3000, amplitude_rad=0.0)
    n, v, radius = len(rec), 15.0, 60.0
    rng = np.random.default_rng(1)
    ay = np.round((v * v / radius + 0.02 * rng.standard_normal(n)) / 0.1) * 0.1
    chans = {"ay_mps2": ay, "yaw_rate_radps": np.full(n, v / radius) + 1e-4 * rng.random(n),
             "steer_angle_rad": np.full(n, 2.712 / radius + 0.002)}
    assert np.mean(ay == ay.max()) > 0.02
    validate(rec.with_channels(**chans))


def test_standstill_and_reverse_logs_validate():
    rec = turning_recording(n=3000, v_mps=12.0)
    n = len(rec)
    v = np.concatenate([np.linspace(12, 0, n // 3), np.zeros(n // 3),
                        np.linspace(0, 4, n - 2 * (n // 3))])
    chans = {k: v for k in ("wheel_speed_fl_mps", "wheel_speed_fr_mps", "wheel_speed_rl_mps",
                            "wheel_speed_rr_mps")}
    ay = rec["ay_mps2"] * v / 12.0
    validate(rec.with_channels(ay_mps2=ay, yaw_rate_radps=rec["yaw_rate_radps"] * v / 12.0,
                               **chans))
