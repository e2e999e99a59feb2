"""Robustness of every observer: any finite input gives a finite β̂ (hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tests.conftest import turning_recording

from sideslip.observers import (
    Monitored,
    make_observer,
    observer_config,
    observer_names,
    observer_traits,
    stream,
)
from sideslip.signals import Recording, RecordingMeta
from sideslip.signals.monitor import NONFINITE, WHEEL_SPEED, input_faults_and_residuals
from sideslip.signals.schema import PAPER_INPUTS
from sideslip.signals.substitute import SUB_FL, substitute

OBSERVERS = observer_names()

_fitted: dict[str, object] = {}


def fitted(name: str):
    if name not in _fitted:
        obs = make_observer(name, "stadtpilot-a6", **observer_config(name, "quick"))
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
    obs = Monitored(fitted(name))
    obs.reset()
    for s in rec.samples():
        out = obs.step(s)
        assert np.isfinite(out.beta_rad), (name, s)
        assert np.isnan(out.sigma_rad) or out.sigma_rad >= 0
    est = obs.estimate(rec)
    assert np.all(np.isfinite(est.beta_rad)), name


@pytest.mark.parametrize("name", OBSERVERS)
def test_standstill_and_reverse_are_finite(name):
    obs = Monitored(fitted(name))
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


#: Where :func:`_with_dropouts` puts a non-finite value into an input the observers read.
DROPOUTS = np.zeros(400, dtype=bool)
DROPOUTS[[0, 1, 300, 200, 250, 60, 61, 62, 380]] = True
DROPOUTS[120:135] = True


@pytest.mark.parametrize("name", OBSERVERS)
def test_batch_over_dropouts_equals_streaming(name):
    """A log with non-finite samples is estimated in batch (the observer runs over the finite
    samples only) and gives what streaming gives: held estimate, σ NaN, invalid (to the bit
    for the physics observers; the networks' one-row and many-row matrix products may round
    differently, ≤ 1e-12 rad as in their own streaming tests)."""
    obs = Monitored(fitted(name))
    rec = _with_dropouts(turning_recording(n=400, seed=3, v_mps=12.0))
    batch = obs.estimate(rec)
    streamed = stream(obs, rec)
    atol = 1e-12 if observer_traits(name).learned else 0.0
    np.testing.assert_allclose(batch.beta_rad, streamed.beta_rad, rtol=0, atol=atol)
    np.testing.assert_array_equal(batch.valid, streamed.valid)
    if streamed.sigma_rad is not None:
        # σ to the bit, except where a network's own σ (the TCN's head) went through the
        # same one-row vs many-row products as β̂
        np.testing.assert_allclose(batch.sigma_rad, streamed.sigma_rad, rtol=1e-12 if atol else 0)
    else:
        assert batch.sigma_rad is None
    faults = batch.diagnostics["input_faults"].astype(int)
    np.testing.assert_array_equal((faults & NONFINITE) != 0, DROPOUTS)
    if name == "kinematic":  # β_kin reads only δ: it skips the non-finite δ only
        skipped = ~np.isfinite(rec["steer_angle_rad"])
    else:
        skipped = DROPOUTS
    for est in (batch, streamed):
        assert not est.valid[DROPOUTS].any()  # a non-finite input is a fault for every one
        assert not est.valid[skipped].any() and np.all(np.isnan(est.sigma_rad[skipped])
                                                       if est.sigma_rad is not None else True)
        held = np.flatnonzero(skipped)
        held = held[held > 0]
        prev = np.array([max((j for j in range(i) if not skipped[j]), default=-1) for i in held])
        expect = np.where(prev >= 0, est.beta_rad[np.maximum(prev, 0)], 0.0)
        np.testing.assert_array_equal(est.beta_rad[held], expect)
    if name != "kinematic":
        assert batch.beta_rad[0] == 0.0 and batch.beta_rad[121] == batch.beta_rad[119]


@pytest.mark.parametrize("name", OBSERVERS)
def test_streaming_applies_the_input_monitor(name):
    """A front-left wheel reading 30 % low on samples 150-249 (not a speed wheel of this
    front-driven car, so the speed and every other check are unaffected): the monitor flags
    exactly those samples; the monitored stream and batch mark them invalid (where the
    observer's ``monitor_bits`` include the fault), a raw stream of the observer does not. A
    learned observer reads the wheel rebuilt from its partner there (sideslip.signals.
    substitute): its monitored stream is its raw stream of the substituted drive."""
    span = np.zeros(400, dtype=bool)
    span[150:250] = True
    rec = turning_recording(n=400, seed=3, v_mps=12.0)
    w = np.array(rec["wheel_speed_fl_mps"])
    w[span] *= 0.7
    rec = rec.with_channels(wheel_speed_fl_mps=w)
    obs = fitted(name)
    raw = stream(obs, rec)
    streamed = stream(Monitored(obs), rec)
    batch = Monitored(obs).estimate(rec)
    faults = batch.diagnostics["input_faults"].astype(int)
    np.testing.assert_array_equal(faults != 0, span)
    np.testing.assert_array_equal(faults[span], WHEEL_SPEED)
    expected = raw.valid & ~span if obs.monitor_bits & WHEEL_SPEED else raw.valid
    np.testing.assert_array_equal(streamed.valid, expected)
    np.testing.assert_array_equal(batch.valid, expected)
    if Monitored(obs).substitutes_inputs:
        th = obs.monitor_thresholds
        fixed, sub = substitute(rec, *input_faults_and_residuals(obs.vehicle, rec, th),
                                obs.vehicle, th)
        np.testing.assert_array_equal(sub != 0, span)
        assert np.all(sub[span] == SUB_FL)
        np.testing.assert_array_equal(streamed.beta_rad, stream(obs, fixed).beta_rad)
    else:
        np.testing.assert_array_equal(streamed.beta_rad, raw.beta_rad)
    assert raw.valid[span].any(), "the observer itself must not see this fault"


def test_a_log_without_any_finite_sample_holds_zero():
    obs = Monitored(fitted("ekf-dbm"))
    rec = turning_recording(n=50)
    est = obs.estimate(rec.with_channels(ay_mps2=np.full(50, np.nan)))
    assert np.all(est.beta_rad == 0.0) and not est.valid.any()


def test_a_log_at_another_rate_is_refused_in_batch_and_streaming():
    """A log read at its native rate (sideslip.io.read) must not reach an observer silently:
    the monitor's time constants and every fitted observer assume OBSERVER_RATE_HZ."""
    from sideslip.errors import TimeBaseError
    from sideslip.signals.resample import resample_recording

    obs = Monitored(make_observer("ekf-dbm", "stadtpilot-a6"))
    rec = turning_recording(n=400, rate_hz=100.0)
    with pytest.raises(TimeBaseError, match=r"100 Hz.*observers run at 50 Hz.*rate_hz=50"):
        obs.estimate(rec)
    with pytest.raises(TimeBaseError, match=r"0\.01 s apart.*50 Hz"):
        stream(obs, rec)
    at_50 = resample_recording(rec, 50.0)
    assert np.array_equal(obs.estimate(at_50).beta_rad, stream(obs, at_50).beta_rad)


def test_a_vehicle_steering_offset_must_have_been_applied_to_the_recording():
    """Fitted on corrected angles, an observer fed the logged ones would be off by the offset:
    Monitored refuses a recording whose steering angle lacks the vehicle's offset, and accepts
    it once apply_steer_offset has subtracted it (the same numbers as an offset-free car on the
    corrected angle)."""
    from sideslip.errors import ConfigError
    from sideslip.signals.calibration import apply_steer_offset
    from sideslip.vehicle import get_vehicle

    base = get_vehicle("stadtpilot-a6")
    car = base.replace(name="car-with-offset", steer_offset_rad=0.01)
    rec = turning_recording(n=400)
    logged = rec.with_channels(steer_angle_rad=rec["steer_angle_rad"] + 0.01)
    obs = Monitored(make_observer("kinematic", car))
    with pytest.raises(ConfigError, match="steering zero offset of 0.01 rad.*apply_steer_offset"):
        obs.estimate(logged)
    fixed = obs.estimate(apply_steer_offset(logged, car)).beta_rad
    np.testing.assert_allclose(fixed, Monitored(make_observer("kinematic", base))
                               .estimate(rec).beta_rad, atol=1e-15)
