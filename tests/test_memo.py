"""The recording memo (sideslip.signals.memo) and its two users, the input monitor's bits and
its fitted limits: a second call gives the first call's arrays, equal to a fresh computation
bit for bit; another vehicle, other limits or another recording (even one with the same
samples) compute again; what is handed out is read-only; the budget evicts the oldest; an
entry keeps its recordings, so that no identity is reused while it lives."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np
import pytest

from conftest import turning_recording
from sideslip.signals import monitor, monitor_fit
from sideslip.signals.memo import RecordingMemo, is_memoising, memoising
from sideslip.signals.monitor import FAULTS_MEMO, input_faults_and_residuals
from sideslip.signals.monitor_fit import THRESHOLDS_MEMO, fit_thresholds
from sideslip.signals.recording import Recording
from sideslip.vehicle.presets import STADTPILOT_A6


@pytest.fixture(autouse=True)
def _empty_memos(request: pytest.FixtureRequest) -> Iterator[None]:
    """Empty memos, and a memoising scope (as the benchmark's fits run in) unless the test
    is about what happens outside one."""
    FAULTS_MEMO.clear()
    THRESHOLDS_MEMO.clear()
    if "outside" in request.node.name:
        yield
        return
    with memoising():
        yield


def test_outside_a_scope_nothing_is_kept_and_the_outermost_scope_forgets_on_leaving(
        ) -> None:
    rec = turning_recording(n=2000, seed=3)
    assert not is_memoising()
    first = input_faults_and_residuals(STADTPILOT_A6, rec)
    assert input_faults_and_residuals(STADTPILOT_A6, rec)[1] is not first[1]
    assert len(FAULTS_MEMO) == 0  # nothing holds the recording
    np.testing.assert_array_equal(input_faults_and_residuals(STADTPILOT_A6, rec)[0], first[0])
    with memoising():
        kept = input_faults_and_residuals(STADTPILOT_A6, rec)
        with memoising():  # a nested scope keeps what the outer one holds
            assert input_faults_and_residuals(STADTPILOT_A6, rec)[1] is kept[1]
        assert len(FAULTS_MEMO) == 1
    assert len(FAULTS_MEMO) == 0 and not is_memoising()


def _copy(rec: Recording) -> Recording:
    return Recording(rec.t_s, dict(rec.channels), rec.meta)


def test_the_monitor_gives_the_first_answer_again_equal_to_a_fresh_computation() -> None:
    rec = turning_recording(n=2000, seed=3)
    limits = fit_thresholds([rec], STADTPILOT_A6)
    flags, res = input_faults_and_residuals(STADTPILOT_A6, rec, limits)
    again = input_faults_and_residuals(STADTPILOT_A6, rec, limits)
    assert again[0] is flags and again[1] is res
    fresh = monitor._input_faults_and_residuals(STADTPILOT_A6, rec, limits)
    np.testing.assert_array_equal(flags, fresh[0])
    np.testing.assert_array_equal(res, fresh[1])  # NaN where NaN, bit for bit elsewhere
    assert not flags.flags.writeable and not res.flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        flags[0] = 1


def test_another_vehicle_other_limits_or_another_recording_compute_again() -> None:
    rec = turning_recording(n=2000, seed=3)
    limits = fit_thresholds([rec], STADTPILOT_A6)
    first = input_faults_and_residuals(STADTPILOT_A6, rec, limits)
    misses, hits = FAULTS_MEMO.misses, FAULTS_MEMO.hits
    other_car = dataclasses.replace(STADTPILOT_A6, lr_m=STADTPILOT_A6.lr_m + 0.1)
    other_limits = dataclasses.replace(limits, consistency_mps2=limits.consistency_mps2 * 0.5)
    assert other_limits != limits
    for vehicle, lim, r in ((other_car, limits, rec), (STADTPILOT_A6, other_limits, rec),
                            (STADTPILOT_A6, limits, _copy(rec))):
        assert input_faults_and_residuals(vehicle, r, lim)[1] is not first[1]
    assert (FAULTS_MEMO.misses, FAULTS_MEMO.hits) == (misses + 3, hits)


def test_the_fitted_limits_are_fitted_once_per_set_of_drives() -> None:
    a, b = turning_recording(n=2000, seed=1), turning_recording(n=2000, seed=2)
    first = fit_thresholds([a, b], STADTPILOT_A6)
    assert fit_thresholds([a, b], STADTPILOT_A6) is first
    assert fit_thresholds([b, a], STADTPILOT_A6) is not first  # another order: again
    assert fit_thresholds([a, b], STADTPILOT_A6) == monitor_fit._fit_thresholds(
        [a, b], STADTPILOT_A6)


def test_the_budget_evicts_the_least_recently_used_and_an_entry_keeps_its_recordings(
        ) -> None:
    memo: RecordingMemo[np.ndarray] = RecordingMemo("test", max_bytes=10**9, max_entries=2)
    recs = [turning_recording(n=100, seed=s) for s in range(3)]
    calls: list[int] = []

    def compute(i: int) -> np.ndarray:
        calls.append(i)
        return np.full(4, float(i))

    for i in (0, 1, 0, 2):  # 0 used again after 1: 1 is the least recently used
        memo.get([recs[i]], "k", lambda i=i: compute(i))
    assert calls == [0, 1, 2] and len(memo) == 2
    memo.get([recs[0]], "k", lambda: compute(0))
    memo.get([recs[1]], "k", lambda: compute(1))
    assert calls == [0, 1, 2, 1]
    ids = {id(r) for r in recs}
    del recs  # the memo's entries still hold two of them: their identities stay taken
    assert len({id(e[0][0]) for e in memo._entries.values()} & ids) == 2
    too_big: RecordingMemo[np.ndarray] = RecordingMemo("test", max_bytes=10)
    rec = turning_recording(n=100)
    too_big.get([rec], "k", lambda: np.zeros(100))
    assert len(too_big) == 0  # larger than the budget: computed, not kept
