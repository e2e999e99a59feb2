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
