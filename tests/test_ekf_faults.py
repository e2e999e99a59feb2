"""The EKF under an IMU fault: it falls back to the kinematic model and its σ grows."""

import numpy as np
from tests.conftest import turning_recording

from sideslip.observers import Monitored, make_observer, stream
from sideslip.observers.kinematic import kinematic_sideslip_for
from sideslip.signals.monitor import STUCK


def test_sigma_grows_while_the_imu_is_suspect_and_recovers():
    """A frozen accelerometer: flagged, kinematic fallback, σ up, then back to normal."""
    train = [turning_recording(n=3000, seed=i, v_mps=10 + 3 * i) for i in range(3)]
    ekf = Monitored(make_observer("ekf-dbm", "stadtpilot-a6").fit(train))
    rec = turning_recording(n=3000, seed=7, v_mps=14.0)
    a, b = 1000, 1600
    ay = np.array(rec["ay_mps2"])
    ay[a:b] = ay[a]  # the accelerometer freezes
    faulty = rec.with_channels(ay_mps2=ay)
    clean, est = ekf.estimate(rec), ekf.estimate(faulty)
    flags = est.diagnostics["input_faults"].astype(int)
    gated = np.flatnonzero(flags & STUCK)
    assert gated.size > 400 and gated[0] >= a
    assert not est.valid[gated].any()
    # while gated it reports the kinematic model's β with that model's (larger) σ
    kin = kinematic_sideslip_for(ekf.vehicle, faulty["steer_angle_rad"])
    np.testing.assert_array_equal(est.beta_rad[gated], kin[gated])
    sig, sig_clean = est.diagnostics["sigma_filter_rad"], clean.diagnostics["sigma_filter_rad"]
    assert np.all(sig[gated] > 2 * sig_clean[gated])
    assert np.all(np.isfinite(est.beta_rad)) and np.abs(est.beta_rad).max() < 0.5
    # and comes back once the measurements are trusted again
    end = gated[-1] + 300
    assert sig[end] < 1.2 * sig_clean[end]
    # streaming equals batch with the gate
    streamed = stream(ekf, faulty)
    np.testing.assert_array_equal(streamed.beta_rad, est.beta_rad)
    np.testing.assert_array_equal(streamed.sigma_rad, est.sigma_rad)


def test_the_gate_acts_on_the_fault_bits_it_is_given():
    """The raw observer gates exactly where ``faults`` carries a STUCK/SPIKE bit: there β̂ is
    the kinematic β; the same recording without bits is filtered throughout."""
    ekf = make_observer("ekf-dbm", "stadtpilot-a6")
    rec = turning_recording(n=1500, seed=3, v_mps=14.0)
    faults = np.zeros(len(rec), dtype=np.int32)
    faults[600:700] = STUCK
    gated, free = ekf.estimate(rec, faults), ekf.estimate(rec)
    kin = kinematic_sideslip_for(ekf.vehicle, rec["steer_angle_rad"])
    np.testing.assert_array_equal(gated.beta_rad[600:700], kin[600:700])
    assert not np.any(free.beta_rad[600:700] == kin[600:700])
    np.testing.assert_array_equal(gated.beta_rad[:600], free.beta_rad[:600])
    assert np.all(gated.diagnostics["mode"][600:700] == 0.0)
