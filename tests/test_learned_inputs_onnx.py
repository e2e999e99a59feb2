"""ONNX export of learned observers on other channel sets than the paper's: trained on logs
without ax (automatic inputs), or with explicit inputs that leave out ax and the wheel
speeds (or ay as well); the exported graphs, σ included, equal the observers."""

import numpy as np
import pytest
import torch
from tests.test_export import (
    LEARNED,
    TOL_RAD,
    VEHICLE,
    assert_sigma_close,
    make_drive,
    observed,
    stream_with_sigma,
    train_recs,
    validation_recs,
)

from sideslip.export import OnnxStepper, export_onnx, read_metadata
from sideslip.observers import make_observer
from sideslip.signals import Recording


@pytest.fixture(scope="module")
def drive():
    return make_drive()


_SPEED_ONLY = ["ay_mps2", "yaw_rate_radps", "speed_mps", "steer_angle_rad"]
#: Without ay: σ's lateral-acceleration term is 0, in the observer and in the graph.
_NO_AY = ["yaw_rate_radps", "speed_mps", "steer_angle_rad"]


def _with_speed(rec: Recording) -> Recording:
    """The log with a speed_mps 3 % above its wheel speeds: a graph or observer taking its
    speed from the wheels instead would show in β̇_kin and at the minimum speed."""
    return rec.with_channels(speed_mps=1.03 * rec["wheel_speed_rl_mps"])


def _without_ax(rec: Recording) -> Recording:
    return rec.without("ax_mps2")


@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize("name, inputs, extra", [
    *((n, "no-ax", {}) for n in LEARNED),
    *((n, "explicit", {"inputs": _SPEED_ONLY}) for n in LEARNED),
    ("hybrid-mlp", "explicit", {"inputs": _NO_AY}),
    ("hybrid-gru", "no-ax", {"small_angle": True}),
])
def test_onnx_equals_the_observer_on_other_channel_sets(drive, tmp_path, name, inputs, extra,
                                                        dtype):
    """Trained on logs without ax (automatic inputs), or with explicit inputs that leave out
    ax and the wheel speeds: the graph reads the same columns, computes β̇_kin without the
    a_x term and takes the speed from the inputs, as the observer does; σ reads ay (where it
    is an input) and the speed from the inputs as well."""
    # explicit inputs: the logs keep ax and the wheel speeds (and ay), the model must not
    # read them
    prepare = _without_ax if inputs == "no-ax" else _with_speed
    recs, val, rec = [prepare(r) for r in train_recs()], [prepare(r) for r in
                                                          validation_recs()], prepare(drive)
    torch.set_num_threads(1)
    obs = make_observer(name, VEHICLE, preset="quick", epochs=2, progress=False, **extra)
    obs.fit(recs, val)
    assert "ax_mps2" not in obs.input_channels()
    path = export_onnx(obs, tmp_path / f"{name}.onnx", dtype=dtype)
    assert read_metadata(path)["channels"] == list(obs.input_channels())
    est = observed(obs, rec)
    assert 0.2 < est.valid.mean() < 0.8
    stepper = OnnxStepper(path, monitor=True)
    beta_s, valid_s, sigma_s = stream_with_sigma(stepper, rec)
    beta_b, valid_b, sigma_b = stepper.run_batch(rec, with_valid=True, with_sigma=True)
    tol = TOL_RAD if dtype == "float32" else 1e-12
    assert np.max(np.abs(beta_s - est.beta_rad)) < tol
    assert np.max(np.abs(beta_b - est.beta_rad)) < tol
    np.testing.assert_array_equal(valid_s, est.valid)
    np.testing.assert_array_equal(valid_b, est.valid)
    assert est.sigma_rad is not None
    assert_sigma_close(sigma_s, est.sigma_rad, dtype)
    assert_sigma_close(sigma_b, est.sigma_rad, dtype)
    assert np.all(np.isfinite(sigma_b[valid_b])) and np.all(sigma_b[valid_b] > 0.0)
    if "ay_mps2" not in obs.input_channels():
        # a = 0: σ depends on the speed only, constant within each constant-speed leg
        assert np.ptp(est.sigma_rad[:600]) == 0.0 == np.ptp(sigma_b[:600])
