"""Graceful degradation (issue 28 item 2): while the input monitor flags a channel, a learned
observer reads what the other channels imply (sideslip.signals.substitute), in batch,
streaming and an exported ONNX file alike; a clean drive is untouched, bit for bit.

The drive is the simulator's city drive of test_monitor_redundancy (realistic sensors, tyre
radii 0.4 % apart), its limits fitted on the first half; faults start 40 s into the second."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sideslip.observers import Monitored, make_observer, stream
from sideslip.signals.monitor import (
    NONFINITE,
    STEERING,
    WHEEL_SCALE,
    WHEEL_SPEED,
    YAW_RATE,
    input_faults_and_residuals,
)
from sideslip.signals.recording import Recording
from sideslip.signals.schema import WHEEL_SPEEDS
from sideslip.signals.substitute import (
    SUB_FL,
    SUB_RL,
    SUB_STEER,
    SUB_WHEELS,
    SUB_YAW,
    substitute,
    unavailable,
)
from test_monitor_redundancy import FAULT_AT_S, RATE, VEHICLE, _add, halves, limits, sim_drive

__all__ = ["halves", "limits", "sim_drive"]  # the fixtures, shared with the monitor's tests

K0 = int(FAULT_AT_S * RATE)


def _substituted(rec: Recording, lim) -> tuple[Recording, np.ndarray, np.ndarray]:  # noqa: ANN001
    bits, res = input_faults_and_residuals(VEHICLE, rec, lim)
    out, sub = substitute(rec, bits, res, VEHICLE, lim)
    return out, sub, bits


def test_bits_read_are_the_monitors() -> None:
    from sideslip.signals import substitute as s

    assert (s.NONFINITE, s.WHEEL_SPEED, s.STEERING) == (NONFINITE, WHEEL_SPEED, STEERING)
    assert (s.YAW_RATE, s.WHEEL_SCALE) == (YAW_RATE, WHEEL_SCALE)


def test_clean_drive_is_not_substituted(halves, limits) -> None:
    _, test = halves
    out, sub, _ = _substituted(test, limits)
    assert out is test and not sub.any()


def test_dropped_wheel_from_its_partner_and_the_gyro(halves, limits) -> None:
    """FL reads 0 from 40 s on: on every flagged sample FL is rebuilt from FR and the gyro,
    w_fl = w_fr − b_f·(1 + κ)·cos δ·r (prior scale ρ), within 0.1 m/s of what it logged
    before the fault (the tyre radii and the noise of both wheels)."""
    _, test = halves
    faulty = _add(test, "wheel_speed_fl_mps", lambda v: 0 * v)
    out, sub, bits = _substituted(faulty, limits)
    flagged = (bits & WHEEL_SPEED) != 0
    moving = test["wheel_speed_rl_mps"] > 4.0
    assert flagged[K0:][moving[K0:]].mean() > 0.95 and not sub[:K0].any()
    np.testing.assert_array_equal(sub[flagged] & SUB_WHEELS, SUB_FL)
    err = np.abs(out["wheel_speed_fl_mps"] - test["wheel_speed_fl_mps"])[flagged]
    assert np.mean(err) < 0.05 and np.max(err) < 0.2
    for w in WHEEL_SPEEDS[1:]:
        np.testing.assert_array_equal(out[w], faulty[w])


def test_frozen_rear_wheel_from_its_partner(halves, limits) -> None:
    """RL frozen at its value at 40 s: flagged by the axle check or the gross check (which
    rear wheel: the one further from what the front axle and the gyro predict), rebuilt from
    RR within 0.1 m/s mean."""
    _, test = halves
    faulty = _add(test, "wheel_speed_rl_mps", lambda v: np.full_like(v, v[0]))
    out, sub, bits = _substituted(faulty, limits)
    s = (sub & SUB_RL) != 0
    assert s.sum() > 0.5 * np.sum(bits[K0:] & (WHEEL_SPEED | WHEEL_SCALE) != 0)
    before = np.mean(np.abs(faulty["wheel_speed_rl_mps"] - test["wheel_speed_rl_mps"])[s])
    after = np.mean(np.abs(out["wheel_speed_rl_mps"] - test["wheel_speed_rl_mps"])[s])
    assert before > 1.0 and after < 0.1


def test_biased_gyro_less_the_bias_the_wheels_see(halves, limits) -> None:
    """+0.05 rad/s from 40 s: while YAW_RATE is raised the gyro less the 1 s mean of its
    disagreement with the wheels is within 0.01 rad/s of the true yaw rate on average."""
    _, test = halves
    faulty = _add(test, "yaw_rate_radps", lambda v: v + 0.05)
    out, sub, bits = _substituted(faulty, limits)
    s = (sub & SUB_YAW) != 0
    assert not np.any(s & ((bits & YAW_RATE) == 0))
    moving = test["wheel_speed_rl_mps"] > 4.0
    assert s[K0:][moving[K0:]].mean() > 0.8
    err = out["yaw_rate_radps"][s] - test["yaw_rate_radps"][s]
    assert abs(np.mean(err)) < 0.01 and np.mean(np.abs(err)) < 0.015


def test_a_wheel_scale_fault_is_not_taken_for_a_gyro_bias(halves, limits) -> None:
    """RL 5 % fast: the rear axle disagrees with the gyro and with the front axle; the gyro
    is never substituted (nor is a wheel: the axle check names no wheel)."""
    _, test = halves
    faulty = _add(test, "wheel_speed_rl_mps", lambda v: 1.05 * v)
    _, sub, bits = _substituted(faulty, limits)
    assert np.any(bits & (WHEEL_SCALE | YAW_RATE))
    assert not np.any(sub & (SUB_YAW | SUB_WHEELS))


def test_steering_offset_less_the_offset_the_check_sees(halves, limits) -> None:
    _, test = halves
    off = math.radians(2.0)
    faulty = _add(test, "steer_angle_rad", lambda v: v + off)
    out, sub, bits = _substituted(faulty, limits)
    s = (sub & SUB_STEER) != 0
    assert s.any()
    np.testing.assert_array_equal(s, (bits & STEERING) != 0)
    err = np.abs(out["steer_angle_rad"] - test["steer_angle_rad"])[s]
    assert np.mean(err) < 0.4 * off


def test_log_without_wheel_speeds_gets_what_it_can(halves, limits) -> None:
    """Without wheel speeds a steering offset is still substituted; a gyro bias is not (only
    a_y/v sees it, and cannot tell it from an a_y bias), and the observer says so."""
    _, test = halves
    chans = {k: v for k, v in test.channels.items() if k not in WHEEL_SPEEDS}
    chans["speed_mps"] = np.mean([test[w] for w in WHEEL_SPEEDS[2:]], axis=0)
    bare = Recording(test.t_s, chans, test.meta)
    why = unavailable(bare.names)
    assert set(why) == {"yaw_rate_radps", *WHEEL_SPEEDS} and "no wheel speeds" in why[
        "yaw_rate_radps"]
    assert unavailable(test.names) == {}
    _, sub, _ = _substituted(_add(bare, "steer_angle_rad", lambda v: v + math.radians(2)),
                             limits)
    assert np.any(sub & SUB_STEER)
    _, sub, bits = _substituted(_add(bare, "yaw_rate_radps", lambda v: v + 0.2), limits)
    assert bits.any() and not np.any(sub & (SUB_YAW | SUB_WHEELS))


# ---------------------------------------------------------------- the observers
@pytest.fixture(scope="module")
def learned(halves):
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    train, _ = halves
    out = {}
    for name, kw in (("hybrid-mlp", {"epochs": 3}), ("hybrid-gru", {"epochs": 1}),
                     ("hybrid-tcn", {"epochs": 1, "channels": 8, "dilations": (1, 2, 4),
                                     "head": (8,), "window_len": 64,
                                     "ekf": {"fit_max_evals": 20}, "correction_gain": 0.7})):
        out[name] = make_observer(name, VEHICLE, preset="quick", progress=False, **kw).fit(
            train[:1], train[1:])
    return out


FAULTS = {
    "wheel FL drops to 0": ("wheel_speed_fl_mps", lambda v: 0 * v),
    "yaw-rate bias +0.05 rad/s": ("yaw_rate_radps", lambda v: v + 0.05),
    "steering offset +2°": ("steer_angle_rad", lambda v: v + math.radians(2.0)),
}


@pytest.mark.parametrize("name", ["hybrid-mlp", "hybrid-gru", "hybrid-tcn"])
def test_clean_drive_bit_identical(learned, halves, name) -> None:
    """Nothing flagged: the monitored observer's β̂ and σ are those it gives with the
    substitution switched off, bit for bit."""
    _, test = halves
    on = Monitored(learned[name])
    off = Monitored(learned[name])
    off.substitutes_inputs = False
    a, b = on.estimate(test), off.estimate(test)
    assert not a.diagnostics["substituted_inputs"].any()
    np.testing.assert_array_equal(a.beta_rad, b.beta_rad)
    np.testing.assert_array_equal(a.sigma_rad, b.sigma_rad)


@pytest.mark.parametrize("name", ["hybrid-mlp", "hybrid-gru", "hybrid-tcn"])
@pytest.mark.parametrize("fault", list(FAULTS))
def test_substitution_equal_in_batch_and_streaming(learned, halves, name, fault) -> None:
    _, test = halves
    faulty = _add(test, *FAULTS[fault])
    mon = Monitored(learned[name])
    batch = mon.estimate(faulty)
    sub = batch.diagnostics["substituted_inputs"]
    assert sub.any()
    # the network read the substitutes: its β̂ differs from the unsubstituted one there
    off = Monitored(learned[name])
    off.substitutes_inputs = False
    raw = off.estimate(faulty)
    assert np.any(raw.beta_rad[sub != 0] != batch.beta_rad[sub != 0])
    np.testing.assert_array_equal(raw.valid, batch.valid)
    streamed = stream(mon, faulty)
    np.testing.assert_allclose(streamed.beta_rad, batch.beta_rad, rtol=0, atol=1e-12)
    np.testing.assert_allclose(streamed.sigma_rad, batch.sigma_rad, rtol=1e-12)
    np.testing.assert_array_equal(streamed.valid, batch.valid)


@pytest.mark.parametrize("name", ["hybrid-mlp", "hybrid-gru", "hybrid-tcn"])
def test_substitution_equal_in_onnx(learned, halves, name, tmp_path) -> None:
    """The graph cannot substitute: the runtime wrapper (Monitored around the file, as
    OnnxStepper(path, monitor=True) runs it) does, and the metadata says so."""
    pytest.importorskip("onnxruntime", reason="the export extra is not installed")
    from sideslip.export import export_onnx
    from sideslip.export.runtime import OnnxStepper

    _, test = halves
    obs = learned[name]
    path = export_onnx(obs, tmp_path / f"{name}.onnx", dtype="float64")
    stepper = OnnxStepper(path, monitor=True)
    assert stepper.metadata["degradation"]["substitution"] is True
    assert "runtime wrapper" in stepper.metadata["degradation"]["where"]
    for fault in ("wheel FL drops to 0", "yaw-rate bias +0.05 rad/s"):
        faulty = _add(test, *FAULTS[fault])
        mine = Monitored(obs).estimate(faulty)
        assert mine.diagnostics["substituted_inputs"].any()
        beta, valid, sigma = stepper.run_batch(faulty, with_valid=True, with_sigma=True)
        np.testing.assert_allclose(beta, mine.beta_rad, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(valid, mine.valid)
        np.testing.assert_allclose(sigma, mine.sigma_rad, rtol=1e-7)
        stepper.reset()
        steps = np.array([stepper.step(s) for s in faulty.samples()])
        np.testing.assert_allclose(steps, mine.beta_rad, rtol=0, atol=1e-9)


def test_substitutes_bring_the_dropped_wheel_back_to_the_clean_estimate(learned, halves) -> None:
    """With FL at 0 the MLP read as logged leaves its training (β̂ far off the clean drive's);
    with the substitute (the wheel to within its noise) its β̂ on the substituted samples
    moves less than a fifth as far from the clean drive's."""
    _, test = halves
    faulty = _add(test, *FAULTS["wheel FL drops to 0"])
    obs = learned["hybrid-mlp"]
    clean = Monitored(obs).estimate(test).beta_rad
    est = Monitored(obs).estimate(faulty)
    off = Monitored(obs)
    off.substitutes_inputs = False
    raw = off.estimate(faulty).beta_rad
    s = est.diagnostics["substituted_inputs"] != 0
    moved = np.mean(np.abs(est.beta_rad - clean)[s])
    moved_raw = np.mean(np.abs(raw - clean)[s])
    assert moved < 0.2 * moved_raw, (moved, moved_raw)
