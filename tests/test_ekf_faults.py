"""The EKF under an IMU fault: the measurement update is gated and σ grows (issue 8)."""

import numpy as np
from tests.conftest import turning_recording

from sideslip.observers import make_observer
from sideslip.signals.monitor import IMU_CONSISTENCY


def test_sigma_grows_while_the_imu_is_suspect_and_recovers():
    train = [turning_recording(n=3000, seed=i, v_mps=10 + 3 * i) for i in range(3)]
    ekf = make_observer("ekf-dbm", "stadtpilot-a6").fit(train)
    rec = turning_recording(n=3000, seed=7, v_mps=14.0)
    a, b = 1000, 1600
    ay = np.array(rec["ay_mps2"])
    ay[a:b] += 3.0  # an accelerometer bias step
    faulty = rec.with_channels(ay_mps2=ay)
    clean, est = ekf.estimate(rec), ekf.estimate(faulty)
    flags = est.diagnostics["input_faults"].astype(int)
    gated = np.flatnonzero(flags & IMU_CONSISTENCY)
    assert gated.size > 200 and gated[0] >= a
    assert not est.valid[gated].any()
    # σ grows over the gated span (towards the model-only steady state), well above its
    # clean value at the same samples
    s = est.sigma_rad[gated[0]:gated[-1] + 1]
    assert np.all(np.diff(s[:50]) > 0)
    assert s[-1] > 1.2 * s[0]
    assert np.all(s > 1.3 * clean.sigma_rad[gated[0]:gated[-1] + 1])
    # and comes back once the measurements are trusted again
    end = gated[-1] + 300
    assert est.sigma_rad[end] < 1.2 * clean.sigma_rad[end]
    # streaming equals batch with the gate
    stream = ekf.estimate_streaming(faulty)
    np.testing.assert_array_equal(stream.beta_rad, est.beta_rad)
    np.testing.assert_array_equal(stream.sigma_rad, est.sigma_rad)
