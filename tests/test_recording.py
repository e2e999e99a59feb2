import numpy as np
import pytest
from tests.conftest import turning_recording

from sideslip.errors import ChannelMissingError, TimeBaseError
from sideslip.signals import CHANNELS, PAPER_INPUTS, Recording, RecordingMeta, input_channels


def test_schema_names_carry_units_and_frames():
    for name, ch in CHANNELS.items():
        suffix = name.rsplit("_", 1)[1]
        assert suffix in {"s", "mps2", "radps", "mps", "rad"}, name
        assert ch.plausible_max > 0
    assert PAPER_INPUTS == ("ax_mps2", "ay_mps2", "yaw_rate_radps", "wheel_speed_fl_mps",
                            "wheel_speed_fr_mps", "wheel_speed_rl_mps", "wheel_speed_rr_mps",
                            "steer_angle_rad")


def test_input_channels_falls_back_to_speed():
    assert input_channels(PAPER_INPUTS) == PAPER_INPUTS
    speed_only = ("ax_mps2", "ay_mps2", "yaw_rate_radps", "speed_mps", "steer_angle_rad")
    assert input_channels(speed_only)[3] == "speed_mps"
    with pytest.raises(ChannelMissingError, match="steer_angle_rad"):
        input_channels(("ax_mps2", "ay_mps2", "yaw_rate_radps", "speed_mps"))


def test_unknown_channel_suggests_close_name():
    with pytest.raises(ChannelMissingError, match="ay_mps2"):
        Recording(np.arange(3.0), {"ay_mps": np.zeros(3)})


def test_length_mismatch_names_channel():
    with pytest.raises(TimeBaseError, match="ay_mps2 has 2 samples"):
        Recording(np.arange(3.0), {"ay_mps2": np.zeros(2)})


@pytest.mark.parametrize("t, kind", [([0.0, 0.02, 0.02, 0.04], "duplicate"),
                                     ([0.0, 0.02, 0.01, 0.04], "decreasing")])
def test_bad_time_base_names_time(t, kind):
    with pytest.raises(TimeBaseError, match=rf"{kind} timestamps at t=0\.02"):
        Recording(np.array(t), {"ay_mps2": np.zeros(4)}, RecordingMeta(name="log"))


def test_recording_is_immutable_and_slices():
    rec = turning_recording(n=100)
    with pytest.raises(ValueError):
        rec["ay_mps2"][0] = 1.0
    s = rec.slice(10, 20)
    assert len(s) == 10 and s.t_s[0] == rec.t_s[10]
    assert rec.sample(5)["t_s"] == rec.t_s[5]
    assert list(rec.samples())[5] == rec.sample(5)
    with pytest.raises(ChannelMissingError, match="speed_mps.*missing"):
        rec["speed_mps"]


def test_reference_speed_without_reference_velocities_is_the_speed_of_the_vehicles_wheels():
    """Without vx_ref/vy_ref the samples to train on and to score are chosen by the in-car
    speed the observers use: the non-driven wheels of the recording's own vehicle (not the
    mean of all four, which a spinning driven axle would raise)."""
    from sideslip.signals.derived import reference_speed, usable_reference
    from sideslip.vehicle import get_vehicle

    fwd = get_vehicle("stadtpilot-a6").replace(name="fwd-car", driven_axle="front")
    rec = turning_recording(n=200, v_mps=3.2)
    ch = {k: v for k, v in rec.channels.items() if k not in ("vx_ref_mps", "vy_ref_mps")}
    rear = 0.5 * (ch["wheel_speed_rl_mps"] + ch["wheel_speed_rr_mps"])
    ch["wheel_speed_fl_mps"] = ch["wheel_speed_fl_mps"] + 1.0  # the driven wheels spin
    ch["wheel_speed_fr_mps"] = ch["wheel_speed_fr_mps"] + 1.0
    spun = Recording(rec.t_s, ch, rec.meta.with_vehicle(fwd))
    np.testing.assert_array_equal(reference_speed(spun), np.abs(rear))
    np.testing.assert_array_equal(usable_reference(spun, 3.5), np.abs(rear) >= 3.5)
