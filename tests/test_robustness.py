"""Robustness of every observer: any finite input gives a finite β̂ (hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tests.conftest import turning_recording

from sideslip.observers import make_observer
from sideslip.signals import Recording, RecordingMeta
from sideslip.signals.schema import PAPER_INPUTS

OBSERVERS = ("kinematic", "ekf-dbm", "hybrid-mlp", "hybrid-mlp-stage1", "hybrid-gru")
LEARNED = {"hybrid-mlp", "hybrid-mlp-stage1", "hybrid-gru"}

_fitted: dict[str, object] = {}


def fitted(name: str):
    if name not in _fitted:
        kw = {"preset": "quick"} if name in LEARNED else {}
        obs = make_observer(name, "stadtpilot-a6", **kw)
        train = [turning_recording(n=1500, seed=i, v_mps=8 + 3 * i) for i in range(3)]
        _fitted[name] = obs.fit(train, [turning_recording(n=500, seed=9)])
    return _fitted[name]


RANGES = {
    "ax_mps2": (-30.0, 30.0), "ay_mps2": (-30.0, 30.0), "yaw_rate_radps": (-3.0, 3.0),
    "steer_angle_rad": (-0.7, 0.7),
    "wheel_speed_fl_mps": (-15.0, 80.0), "wheel_speed_fr_mps": (-15.0, 80.0),
    "wheel_speed_rl_mps": (-15.0, 80.0), "wheel_speed_rr_mps": (-15.0, 80.0),
}


@st.composite
def drives(draw):
    n = draw(st.integers(min_value=2, max_value=40))
    cols = {}
    for name in PAPER_INPUTS:
        lo, hi = RANGES[name]
        special = draw(st.sampled_from(["random", "zero", "const"]))
        if special == "zero":
            cols[name] = np.zeros(n)
        elif special == "const":
            cols[name] = np.full(n, draw(st.floats(lo, hi)))
        else:
            cols[name] = np.array(draw(st.lists(st.floats(lo, hi), min_size=n, max_size=n)))
    return Recording(np.arange(n) * 0.02, cols, RecordingMeta(rate_hz=50.0))


@pytest.mark.parametrize("name", OBSERVERS)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(rec=drives())
def test_any_finite_input_gives_finite_output(name, rec):
    obs = fitted(name)
    obs.reset()
    for s in rec.samples():
        out = obs.step(s)
        assert np.isfinite(out.beta_rad), (name, s)
        assert np.isnan(out.sigma_rad) or out.sigma_rad >= 0
    est = obs.estimate(rec)
    assert np.all(np.isfinite(est.beta_rad)), name


@pytest.mark.parametrize("name", OBSERVERS)
def test_standstill_and_reverse_are_finite(name):
    obs = fitted(name)
    rec = turning_recording(n=400, v_mps=12.0)
    v = np.concatenate([np.linspace(12, 0, 150), np.zeros(100), np.linspace(0, -4, 150)])
    chans = dict(rec.channels)
    for k in ("wheel_speed_fl_mps", "wheel_speed_fr_mps", "wheel_speed_rl_mps",
              "wheel_speed_rr_mps"):
        chans[k] = np.abs(v)  # wheel speeds carry no sign
    chans["ay_mps2"] = chans["ay_mps2"] * np.abs(v) / 12.0
    chans["yaw_rate_radps"] = chans["yaw_rate_radps"] * v / 12.0
    est = obs.estimate(Recording(rec.t_s, chans, rec.meta))
    assert np.all(np.isfinite(est.beta_rad)), name


def _with_dropouts(rec: Recording) -> Recording:
    """NaN/inf in several channels: at the start, single samples, a run, and a wheel speed."""
    chans = {k: np.array(v) for k, v in rec.channels.items()}
    chans["ax_mps2"][[0, 1, 300]] = np.nan
    chans["ay_mps2"][120:135] = np.nan
    chans["steer_angle_rad"][200] = np.inf
    chans["yaw_rate_radps"][250] = -np.inf
    chans["wheel_speed_rl_mps"][[60, 61, 62, 380]] = np.nan
    return Recording(rec.t_s, chans, rec.meta)


@pytest.mark.parametrize("name", OBSERVERS)
def test_batch_over_dropouts_equals_streaming(name):
    """A log with non-finite samples is estimated in batch (the observer runs over the finite
    samples only) and gives what streaming gives: held estimate, σ NaN, invalid (to the bit
    for the physics observers; the networks' one-row and many-row matrix products may round
    differently, ≤ 1e-12 rad as in their own streaming tests)."""
    obs = fitted(name)
    rec = _with_dropouts(turning_recording(n=400, seed=3, v_mps=12.0))
    batch = obs.estimate(rec)
    stream = obs.estimate_streaming(rec)
    atol = 1e-12 if name in LEARNED else 0.0
    np.testing.assert_allclose(batch.beta_rad, stream.beta_rad, rtol=0, atol=atol)
    np.testing.assert_array_equal(batch.valid, stream.valid & ~(
        (batch.diagnostics["input_faults"].astype(int) & obs.monitor_bits) != 0))
    if stream.sigma_rad is not None:
        np.testing.assert_array_equal(batch.sigma_rad, stream.sigma_rad)
    else:
        assert batch.sigma_rad is None
    skipped = ~np.isfinite(rec.matrix([c for c in rec.names if c in PAPER_INPUTS])).all(axis=1)
    if name != "kinematic":  # β_kin reads only δ: the others skip every non-finite sample
        assert not batch.valid[skipped].any()
        assert batch.beta_rad[0] == 0.0 and batch.beta_rad[121] == batch.beta_rad[119]


def test_a_log_without_any_finite_sample_holds_zero():
    obs = fitted("ekf-dbm")
    rec = turning_recording(n=50)
    est = obs.estimate(rec.with_channels(ay_mps2=np.full(50, np.nan)))
    assert np.all(est.beta_rad == 0.0) and not est.valid.any()
