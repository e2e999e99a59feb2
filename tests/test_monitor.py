import numpy as np
import pytest
from tests.conftest import turning_recording

from sideslip.signals.monitor import (
    IMU_CONSISTENCY,
    SPIKE,
    STEERING,
    STUCK,
    WHEEL_SPEED,
    InputMonitor,
)
from sideslip.vehicle import get_vehicle


@pytest.fixture
def monitor():
    return InputMonitor(get_vehicle("stadtpilot-a6"))


def _stream(m, rec):
    m.reset()
    return np.array([m.step(s) for s in rec.samples()])


def test_clean_drive_raises_no_flag(monitor):
    rec = turning_recording(n=3000, amplitude_rad=0.03)
    assert not monitor.flags(rec).any()


def test_streaming_equals_batch(monitor):
    rec = turning_recording(n=1500)
    w = rec["wheel_speed_rl_mps"].copy()
    w[500:900] = 0.0
    rec = rec.with_channels(wheel_speed_rl_mps=w)
    np.testing.assert_array_equal(monitor.flags(rec), _stream(monitor, rec))


def _without_ax(rec):
    from sideslip.signals import Recording

    return Recording(rec.t_s, {k: v for k, v in rec.channels.items() if k != "ax_mps2"},
                     rec.meta)


@pytest.mark.parametrize("with_ax", [True, False], ids=["with-ax", "no-ax"])
@pytest.mark.parametrize("fault, bit", [
    ("wheel_drop", WHEEL_SPEED), ("wheel_freeze", WHEEL_SPEED), ("ay_stuck", STUCK),
    ("ay_bias", IMU_CONSISTENCY), ("ay_spike", SPIKE), ("steer_offset", STEERING),
])
def test_injected_faults_are_flagged(monitor, fault, bit, with_ax):
    """Every fault is flagged, from its start on and not before, also on a log that has no ax
    (many CAN exports): the monitor then watches the other channels, in batch and streaming."""
    rec = turning_recording(n=3000, amplitude_rad=0.03, v_mps=12.0)
    if not with_ax:
        rec = _without_ax(rec)
    a, b = 1000, 2000
    ch = {}
    if fault == "wheel_drop":
        w = rec["wheel_speed_fl_mps"].copy()
        w[a:b] = 0.0
        ch["wheel_speed_fl_mps"] = w
    elif fault == "wheel_freeze":
        w = rec["wheel_speed_fl_mps"].copy()
        w[a:b] = 5.0  # frozen at a value it had when slower
        ch["wheel_speed_fl_mps"] = w
    elif fault == "ay_stuck":
        ay = rec["ay_mps2"].copy()
        ay[a:b] = ay[a]
        ch["ay_mps2"] = ay
    elif fault == "ay_bias":
        ay = rec["ay_mps2"].copy()
        ay[a:b] += 3.0
        ch["ay_mps2"] = ay
    elif fault == "ay_spike":
        ay = rec["ay_mps2"].copy()
        ay[a + 10] = 60.0
        ch["ay_mps2"] = ay
    else:
        d = rec["steer_angle_rad"].copy()
        d[a:b] += np.radians(3.0)
        ch["steer_angle_rad"] = d
    faulty = rec.with_channels(**ch)
    flags = monitor.flags(faulty)
    assert np.any(flags[a:b] & bit), fault
    assert not np.any(flags[:a]), "no flag before the fault"
    if not with_ax:
        np.testing.assert_array_equal(flags, _stream(monitor, faulty))


def test_samples_interpolated_by_a_reader_are_flagged_and_survive_the_round_trip(tmp_path):
    from sideslip.io import read_canonical, write_canonical
    from sideslip.io.common import build_recordings
    from sideslip.observers import Monitored, make_observer
    from sideslip.signals.monitor import FILLED

    rec = turning_recording(n=2000, amplitude_rad=0.03)
    ay = np.array(rec["ay_mps2"])
    ay[700:705] = np.nan  # a 0.1 s dropout of one channel
    chans = {**rec.channels, "ay_mps2": ay}
    (fixed,) = build_recordings(rec.t_s, chans, rec.meta, interpolate_nan_s=0.2)
    assert fixed.meta.filled_spans == ((rec.t_s[700], rec.t_s[704]),)
    assert np.all(np.isfinite(fixed["ay_mps2"]))
    again = read_canonical(write_canonical(fixed, tmp_path / "r.parquet"))
    assert again.equals(fixed)
    for name in ("kinematic", "ekf-dbm"):
        est = Monitored(make_observer(name, "stadtpilot-a6").fit([rec])).estimate(again)
        faults = est.diagnostics["input_faults"].astype(int)
        assert np.all(faults[700:705] & FILLED) and not np.any(faults[:700] & FILLED)
        assert not est.valid[700:705].any()
