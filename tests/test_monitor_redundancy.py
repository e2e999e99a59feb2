"""The input monitor's wheel-speed redundancy checks (sideslip.signals.redundancy) on a drive of
the package's simulator with realistic sensors: the wheels' yaw rate against the truth, each
check against a known injected fault (flagged, within a stated delay) and the clean drive (not
flagged), the limits fitted on clean driving, a log without wheel speeds, streaming == batch,
and the fitted limits carried by an observer's artifact."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sideslip.signals.monitor import (
    IMU_CONSISTENCY,
    WHEEL_SCALE,
    WHEEL_SPEED,
    YAW_RATE,
    InputMonitor,
    input_faults,
)
from sideslip.signals.monitor_fit import fit_thresholds
from sideslip.signals.recording import Recording, RecordingMeta
from sideslip.signals.redundancy import (
    R_CALM,
    UNFITTED,
    MonitorThresholds,
    wheel_yaw_rates,
)
from sideslip.signals.schema import WHEEL_SPEEDS
from sideslip.sim import TRUTH_COLUMNS, SensorConfig, measure, simulate
from sideslip.sim.scenarios import city
from sideslip.vehicle.dynamics import PlantParams
from sideslip.vehicle.presets import STADTPILOT_A6

PLANT = PlantParams()
VEHICLE = STADTPILOT_A6
RATE = 50.0
#: The fault starts this far into the test half, s (the car drives at 14 m/s then).
FAULT_AT_S = 40.0
#: The delay within which every check must flag its fault (the README states it), s.
DELAY_S = 2.0


@pytest.fixture(scope="module")
def sim_drive():
    """A 300 s city drive (stops, straights, turns up to ≈ 0.3 g) of the simulator: its truth
    at 100 Hz and its realistic 50 Hz log (tyre radii 0.4 % apart, gyro bias, noise)."""
    res = simulate([city(np.random.default_rng(3), 300.0, 1.0, "city")], PLANT)[0]
    rec = measure(res.truth, PLANT, SensorConfig(), np.random.default_rng(7),
                  RecordingMeta(name="city", vehicle=VEHICLE.name))
    return res.truth, rec


@pytest.fixture(scope="module")
def halves(sim_drive):
    """(training pieces, test piece): the first 150 s in two pieces, the last 150 s."""
    _, rec = sim_drive
    n = len(rec) // 2
    idx = np.arange(len(rec))
    train = [rec.select((idx >= a) & (idx < b)) for a, b in ((0, n // 2), (n // 2, n))]
    return train, rec.select(idx >= n)


@pytest.fixture(scope="module")
def limits(halves) -> MonitorThresholds:
    return fit_thresholds(halves[0], VEHICLE)


def _add(rec: Recording, name: str, fn, start_s: float = FAULT_AT_S) -> Recording:  # noqa: ANN001
    v = np.array(rec[name])
    k = int(start_s * RATE)
    v[k:] = fn(v[k:])
    return rec.with_channels(**{name: v})


def _check(flags: np.ndarray, bit: int, rec: Recording, start_s: float = FAULT_AT_S) -> float:
    """The delay (s) from the fault's start (or the first sample after it at which the car
    moves faster than the checks' 4 m/s) to its first flag; asserts that ``bit`` is raised on
    ≥ 90 % of the moving samples from ``DELAY_S`` on and that nothing was flagged before."""
    k = int(start_s * RATE)
    moving = rec["wheel_speed_rl_mps"] > 4.0
    k0 = k + int(np.argmax(moving[k:]))
    hit = np.flatnonzero(flags[k0:] & bit)
    assert hit.size, f"bit {bit} never raised"
    assert not np.any(flags[:k] & (YAW_RATE | WHEEL_SCALE)), "flagged before the fault"
    late = np.zeros(len(rec), dtype=bool)
    late[k0 + int(DELAY_S * RATE):] = True
    share = float(np.mean((flags[late & moving] & bit) != 0))
    assert share >= 0.9, f"bit {bit} on {share:.0%} of the moving samples after {DELAY_S} s"
    return hit[0] / RATE


def test_wheel_yaw_rates_are_the_yaw_rate_of_a_rigid_body(sim_drive) -> None:
    """On the simulator's true wheel speeds (ω·R of each wheel, the plant's own) the rear axle's
    speed difference over its track is the yaw rate exactly while the rear wheels carry no
    longitudinal force (both roll along the body's x axis; the car is front-driven), to within
    their brake slip while braking; the front axle's over b_f·cos δ to within drive slip and
    the Ackermann and compliance angles."""
    truth, _ = sim_drive
    col = {c: truth[:, i] for i, c in enumerate(TRUTH_COLUMNS)}
    r_rear, r_front = wheel_yaw_rates(np.column_stack([col[w] for w in WHEEL_SPEEDS]),
                                      col["road_wheel_angle_rad"], VEHICLE)
    r = col["yaw_rate_radps"]
    moving = col["vx_mps"] > 3.0
    rolling = moving & (col["ax_mps2"] >= 0.0)
    assert rolling.sum() > 2000 and (moving & ~rolling).sum() > 1000
    np.testing.assert_allclose(r_rear[rolling], r[rolling], atol=1e-9)
    assert np.max(np.abs(r_rear - r)[moving]) < 0.02
    assert np.max(np.abs(r_front - r)[moving]) < 0.02


def test_limits_fitted_on_clean_driving(limits: MonitorThresholds) -> None:
    assert limits.wheels and "fitted on 2 recordings" in limits.note
    # the two pieces have the same tyres: the priors are trusted and the checks run at once
    assert limits.prior_samples > 500
    for name in ("yaw_rear_radps", "yaw_front_radps", "axle_yaw_radps"):
        assert 0.02 <= getattr(limits, name) < 0.05, name
    assert MonitorThresholds.from_dict(limits.to_dict()) == limits


def test_clean_drive_raises_no_redundancy_flag(halves, limits) -> None:
    _, test = halves
    flags = InputMonitor(VEHICLE, RATE, limits).flags(test)
    assert not np.any(flags & (YAW_RATE | WHEEL_SCALE))


def test_yaw_rate_bias_flagged_against_the_wheels(halves, limits) -> None:
    _, test = halves
    faulty = _add(test, "yaw_rate_radps", lambda v: v + 0.05)
    flags = InputMonitor(VEHICLE, RATE, limits).flags(faulty)
    assert _check(flags, YAW_RATE, faulty) <= DELAY_S
    assert not np.any(flags & WHEEL_SCALE), "a gyro fault is not a wheel fault"


def test_yaw_rate_bias_from_the_drive_start_is_flagged(halves, limits) -> None:
    """A bias present from t = 0: the wheels' calibration never reads the gyro, so it cannot
    take the bias in."""
    _, test = halves
    faulty = _add(test, "yaw_rate_radps", lambda v: v + 0.05, start_s=0.0)
    flags = InputMonitor(VEHICLE, RATE, limits).flags(faulty)
    assert _check(flags, YAW_RATE, faulty, start_s=0.0) <= DELAY_S


def _step_only(limits: MonitorThresholds) -> MonitorThresholds:
    """``limits`` with the absolute yaw checks (A, B, M) open: only the step check flags the
    gyro."""
    return dataclasses.replace(limits, yaw_rear_radps=math.inf, yaw_front_radps=math.inf,
                               yaw_both_radps=math.inf)


def test_step_check_fitted_below_the_absolute_limits(limits) -> None:
    """The drive's own baseline takes in the tyres' scales and the gyro's bias: the step
    check's gentle limit is below the absolute ones (whose floor is 0.02 rad/s)."""
    assert 0.005 <= limits.yaw_step_radps < limits.yaw_rear_radps


def test_step_check_alone_flags_a_yaw_rate_step(halves, limits) -> None:
    """The step check alone: +0.05 rad/s from 40 s flagged within the delay and on every
    gentle moving sample from the delay on (its limit in turns needs more turns than the
    150 s of training hold: off here, and the fit says so); +0.02 rad/s, below every absolute
    limit, flagged too, later and on part of them; the clean drive not flagged."""
    _, test = halves
    mon = InputMonitor(VEHICLE, RATE, _step_only(limits))
    assert "yaw_step_turn_radps" in limits.note
    clean = mon.flags(test)
    assert not np.any(clean & (YAW_RATE | WHEEL_SCALE))
    k = int(FAULT_AT_S * RATE)
    moving = test["wheel_speed_rl_mps"] > 4.0
    for bias, delay_s, share_min in ((0.05, 0.5, 0.99), (0.02, DELAY_S, 0.25)):
        flags, res = mon.run(_add(test, "yaw_rate_radps", lambda v, c=bias: v + c))
        assert not np.any(flags[:k] & (YAW_RATE | WHEEL_SCALE))
        hit = np.flatnonzero(flags[k:] & YAW_RATE)
        assert hit.size and hit[0] / RATE <= delay_s, bias
        gentle = moving & (res[:, R_CALM] == 1.0)
        gentle[:k + int(DELAY_S * RATE)] = False
        assert gentle.sum() > 20 * RATE
        share = float(np.mean((flags[gentle] & YAW_RATE) != 0))
        assert share >= share_min, (bias, share)
        assert not np.any(flags & WHEEL_SCALE), "a gyro fault is not a wheel fault"


def test_streaming_equals_batch_through_a_gyro_step(halves, limits) -> None:
    _, test = halves
    faulty = _add(test, "yaw_rate_radps", lambda v: v + 0.05)
    mon = InputMonitor(VEHICLE, RATE, limits)
    batch = mon.flags(faulty)
    mon.reset()
    np.testing.assert_array_equal(batch, [mon.step(s) for s in faulty.samples()])


def test_wheel_scale_fault_flagged_and_not_taken_for_the_gyro(halves, limits) -> None:
    _, test = halves
    faulty = _add(test, "wheel_speed_rl_mps", lambda v: 1.03 * v)
    flags = InputMonitor(VEHICLE, RATE, limits).flags(faulty)
    assert _check(flags, WHEEL_SCALE, faulty) <= DELAY_S
    assert not np.any(flags & YAW_RATE)
    assert not np.any(flags & WHEEL_SPEED), "3 % is far below the gross wheel check"


def test_gyro_checked_by_the_rear_axle_while_a_front_wheel_is_dropped(halves, limits) -> None:
    """The wheels' own faults are excluded: with FL at 0 (the gross wheel check flags it) the
    rear axle alone checks the gyro."""
    _, test = halves
    faulty = _add(_add(test, "wheel_speed_fl_mps", lambda v: 0 * v, start_s=0.0),
                  "yaw_rate_radps", lambda v: v + 0.05)
    flags = InputMonitor(VEHICLE, RATE, limits).flags(faulty)
    moving = faulty["wheel_speed_rl_mps"] > 4.0
    assert np.all(flags[moving] & WHEEL_SPEED)
    assert _check(flags, YAW_RATE, faulty) <= DELAY_S


def test_streaming_equals_batch_with_fitted_limits(halves, limits) -> None:
    _, test = halves
    faulty = _add(test, "wheel_speed_rl_mps", lambda v: 1.03 * v)
    mon = InputMonitor(VEHICLE, RATE, limits)
    batch = mon.flags(faulty)
    mon.reset()
    np.testing.assert_array_equal(batch, [mon.step(s) for s in faulty.samples()])


def test_bits_alone_equal_the_bits_with_residuals_and_streaming_holds_them(halves,
                                                                         limits) -> None:
    """``flags`` (the kernel compiled without its residual writes) gives ``run``'s bits; the
    streaming monitor's held residuals are ``run``'s rows, each held at its last finite
    value, sample by sample (what the substitutes read)."""
    _, test = halves
    faulty = _add(test, "yaw_rate_radps", lambda v: v + 0.05)
    mon = InputMonitor(VEHICLE, RATE, limits)
    bits, res = mon.run(faulty)
    assert np.any(bits & YAW_RATE)
    np.testing.assert_array_equal(mon.flags(faulty), bits)
    assert np.isfinite(res).any() and np.isnan(res).any()
    mon.reset()
    held = np.full(res.shape[1], np.nan)
    for i, sample in enumerate(faulty.samples()):
        assert mon.step(sample) == bits[i]
        np.testing.assert_array_equal(mon.residuals, res[i])
        held = np.where(np.isfinite(res[i]), res[i], held)
        np.testing.assert_array_equal(mon.held_residuals, held)


def test_log_without_wheel_speeds_gets_the_ay_check_only(halves) -> None:
    """Without wheel speeds only a_y/v checks the gyro: the fit says the wheel checks are off
    and why, a large gyro bias is flagged as an a_y/v inconsistency (not told apart from an
    a_y bias), one below the limit over the speed (0.33 m/s² / 14 m/s here) is not seen."""
    train, test = halves

    def strip(rec: Recording) -> Recording:
        chans = {k: v for k, v in rec.channels.items() if k not in WHEEL_SPEEDS}
        chans["speed_mps"] = np.mean([rec[w] for w in WHEEL_SPEEDS[2:]], axis=0)
        return Recording(rec.t_s, chans, rec.meta)

    limits = fit_thresholds([strip(r) for r in train], VEHICLE)
    assert not limits.wheels and "no wheel speeds" in limits.note
    assert 0.3 <= limits.consistency_mps2 < 1.2
    bare = strip(test)
    big = input_faults(VEHICLE, _add(bare, "yaw_rate_radps", lambda v: v + 0.15), limits)
    assert np.any(big & IMU_CONSISTENCY) and not np.any(big & (YAW_RATE | WHEEL_SCALE))
    assert limits.consistency_mps2 / 15.0 > 0.01
    small = input_faults(VEHICLE, _add(bare, "yaw_rate_radps", lambda v: v + 0.01), limits)
    assert not np.any(small & (YAW_RATE | WHEEL_SCALE | IMU_CONSISTENCY))


def test_unfitted_monitor_runs_no_wheel_checks(halves) -> None:
    _, test = halves
    faulty = _add(test, "yaw_rate_radps", lambda v: v + 0.05)
    assert UNFITTED.wheels is False and UNFITTED.consistency_mps2 == 1.2
    assert not np.any(input_faults(VEHICLE, faulty) & (YAW_RATE | WHEEL_SCALE))


def test_fit_turns_the_wheel_checks_off_where_the_wheels_do_not_follow_the_gyro(halves) -> None:
    train, _ = halves
    swapped = [r.with_channels(wheel_speed_rl_mps=r["wheel_speed_rr_mps"],
                               wheel_speed_rr_mps=r["wheel_speed_rl_mps"],
                               wheel_speed_fl_mps=r["wheel_speed_fr_mps"],
                               wheel_speed_fr_mps=r["wheel_speed_fl_mps"]) for r in train]
    limits = fit_thresholds(swapped, VEHICLE)
    assert not limits.wheels and "swapped" in limits.note


def test_observer_fits_and_stores_the_limits(tmp_path, halves) -> None:
    """An observer's fit fits the monitor on its training drives; the artifact carries the
    limits, and the monitored batch and stream of the loaded observer flag the same samples."""
    from sideslip.observers import Monitored, load_observer, make_observer

    train, test = halves
    obs = make_observer("kinematic", VEHICLE).fit(train)
    assert obs.monitor_thresholds == fit_thresholds(train, VEHICLE)
    again = load_observer(obs.save(tmp_path / "k.sideslip"))
    assert again.monitor_thresholds == obs.monitor_thresholds
    faulty = _add(test, "yaw_rate_radps", lambda v: v + 0.05)
    bits = Monitored(again).estimate(faulty).diagnostics["input_faults"].astype(int)
    assert np.any(bits & YAW_RATE)
    mon = InputMonitor(VEHICLE, RATE, again.monitor_thresholds)
    np.testing.assert_array_equal(bits, [mon.step(s) for s in faulty.samples()])
    assert math.isfinite(again.describe()["monitor"]["yaw_rear_radps"])


def test_an_exported_file_carries_the_limits(tmp_path, halves) -> None:
    """The ONNX file holds the fitted limits: run monitored, it flags what the observer flags."""
    pytest.importorskip("onnxruntime", reason="the export extra is not installed")
    torch = pytest.importorskip("torch")
    from sideslip.export import export_onnx
    from sideslip.export.runtime import OnnxStepper
    from sideslip.observers import Monitored, make_observer

    torch.set_num_threads(1)
    train, test = halves
    obs = make_observer("hybrid-mlp", VEHICLE, preset="quick", epochs=2, progress=False)
    obs.fit(train[:1], train[1:], calibrate=False)
    graph = OnnxStepper(export_onnx(obs, tmp_path / "m.onnx")).graph
    assert graph.monitor_thresholds == obs.monitor_thresholds and obs.monitor_thresholds.wheels
    faulty = _add(test, "yaw_rate_radps", lambda v: v + 0.05)
    mine = Monitored(obs).estimate(faulty)
    theirs = Monitored(graph).estimate(faulty)
    np.testing.assert_array_equal(mine.diagnostics["input_faults"],
                                  theirs.diagnostics["input_faults"])
    assert np.any(mine.diagnostics["input_faults"].astype(int) & YAW_RATE)
    np.testing.assert_array_equal(mine.valid, theirs.valid)


def test_limits_stored_before_the_step_check_keep_their_meaning() -> None:
    """Limits stored without the step check's and D's turn fields (an older artifact) run as
    they were fitted: no step check, D's one limit in turns too, within the wide circle."""
    new = MonitorThresholds(wheels=True, axle_yaw_radps=0.03, yaw_step_radps=0.01,
                            yaw_step_turn_radps=0.02)
    old = {k: v for k, v in new.to_dict().items()
           if k not in ("axle_yaw_turn_radps", "axles_max_mps2", "yaw_step_radps",
                        "yaw_step_turn_radps")}
    got = MonitorThresholds.from_dict(old)
    assert got.axle_yaw_turn_radps == 0.03 and got.axles_max_mps2 == 4.0
    assert math.isinf(got.yaw_step_radps) and math.isinf(got.yaw_step_turn_radps)
    assert MonitorThresholds.from_dict(new.to_dict()) == new
