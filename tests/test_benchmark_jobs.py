"""The benchmark's fits in parallel processes give the numbers of one process; its run-time
estimate schedules them as they run."""

from __future__ import annotations

import math
from typing import Any

import pytest
from tests.conftest import turning_recording

from sideslip.evaluation.benchmark import BenchmarkConfig, run_benchmark
from sideslip.evaluation.runtime import (
    DataSize,
    Pace,
    calibrate_s,
    estimate_s,
    fit_s,
    fit_work,
    makespan_s,
    waits_for,
)
from sideslip.signals.monitor import FAULTS_MEMO
from sideslip.vehicle import get_vehicle

#: What differs between two identical runs: wall times, and when and where they ran.
CLOCK = {"fit_s", "estimate_s", "estimate_samples_per_s", "date", "machine", "seconds",
         "elapsed_s", "epoch_s", "time_s", "timings", "run_time"}


def _without_clock(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _without_clock(v) for k, v in x.items() if k not in CLOCK}
    if isinstance(x, list | tuple):
        return [_without_clock(v) for v in x]
    return x


@pytest.mark.slow
def test_two_processes_give_the_results_of_one() -> None:
    recs = [turning_recording(n=2500, seed=i, name=f"r{i}", v_mps=8 + 2 * i,
                              amplitude_rad=0.03 + 0.01 * i) for i in range(6)]
    veh = get_vehicle("stadtpilot-a6")
    cfg = BenchmarkConfig(preset="quick", n_seeds=2,
                          observers=("kinematic", "ekf-dbm", "hybrid-mlp", "hybrid-gru"))
    lines: list[str] = []
    hits = FAULTS_MEMO.hits
    one = run_benchmark(recs, veh, cfg, jobs=1).to_json()
    # the fits shared the monitor's work, and the memo let it go after them
    assert FAULTS_MEMO.hits > hits and len(FAULTS_MEMO) == 0
    two = run_benchmark(recs, veh, cfg, jobs=2, log=lines.append).to_json()
    assert one["observers"]["hybrid-mlp"]["n_seeds"] == 2
    # a learned observer's seeds differ from one another (each really trained) ...
    seeds = one["observers"]["hybrid-mlp"]["overall"]["seeds"]
    assert seeds[0]["mae_mrad"] != seeds[1]["mae_mrad"]
    # ... and every number is the serial run's, to the last bit
    assert _without_clock(two) == _without_clock(one)
    assert set(two["timings"]) == set(one["timings"])
    # every fit reported once, in whichever order they finished
    done = [ln for ln in lines if "fitted on the training split" in ln]
    assert len(done) == 1 + 1 + 2 + 2
    # and after each, where the run stands at the fits' own pace
    progress = [ln for ln in lines if ln.startswith("[run] ")]
    assert [ln.split()[1] for ln in progress] == [f"{k}/6" for k in range(1, 7)]
    assert "the fits end in about" in progress[0] and "fits done in" in progress[-1]


def test_the_estimate_schedules_the_fits_longest_first() -> None:
    assert makespan_s([3, 3, 2, 2, 2], 2) == 7  # 3+2+2 | 3+2
    assert makespan_s([3, 3, 2, 2, 2], 1) == 12
    assert makespan_s([5, 1, 1], 8) == 5
    # a fit that waits for another (the TCN for the EKF it repeats) starts when that one ends,
    # and the one waited for goes first though it is shorter
    assert makespan_s([2, 1], 2, after=[[], [0]]) == 3
    assert makespan_s([1, 4, 4, 4, 3, 3, 3], 2, after=[[], [0], [0], [0], [], [], []]) == 12
    assert waits_for(["hybrid-tcn", "ekf-dbm", "hybrid-mlp"]) == [[1], [], []]
    assert waits_for(["hybrid-tcn", "hybrid-mlp"]) == [[], []]
    fits = ["ekf-dbm", "hybrid-tcn", "hybrid-gru", "hybrid-mlp"]
    quick = DataSize(32_050, 3_544, 45_001)
    one = estimate_s(fits, quick, "quick", 1, calibration_s=0.2)
    two = estimate_s(fits, quick, "quick", 2, calibration_s=0.2)
    assert two < one
    # a machine twice as slow in the calibration: twice the time
    assert estimate_s(fits, quick, "quick", 2, calibration_s=0.4) == pytest.approx(2 * two)


def test_a_fits_work_is_its_training_sample_steps_with_the_out_of_fold_copies() -> None:
    """The part of a fit that grows with the data, counted as training runs it: samples ×
    epochs (the GRU's capped by its budget of sample-steps), and the σ calibration's three
    copies, each on two thirds of the samples, where the validation part is too small."""
    paper = DataSize(728_005, 78_403, 1_026_541)
    assert fit_work("hybrid-mlp", "paper", paper) == 30 * 728_005
    assert fit_work("hybrid-gru", "paper", paper) == (6_000_000 // 728_005) * 728_005
    assert fit_work("hybrid-tcn", "paper", paper) == (12_000_000 // 728_005) * 728_005
    race = DataSize(19_651, 1_450, 27_501)  # validation < 5000 reference samples
    fold = 19_651 * 2 // 3
    assert fit_work("hybrid-mlp", "paper", race) == 30 * 19_651 + 3 * 30 * fold
    assert fit_work("ekf-dbm", "paper", race) == 19_651  # a physics observer: its samples
    # the fit's time grows with its work and with the samples it estimates
    big = DataSize(2 * 728_005, 78_403, 1_026_541)
    assert fit_s("hybrid-mlp", "paper", big) > fit_s("hybrid-mlp", "paper", paper)
    assert fit_s("kinematic", "paper", DataSize(728_005, 78_403, 2 * 1_026_541)) > fit_s(
        "kinematic", "paper", paper)
    # the sizes before the split: 70 % train, 10 % validation of the blocks
    assert DataSize.planned(1000, 0, test_fraction=0.2, validation_fraction=0.1) == DataSize(
        700, 100, 1000)
    # trained on other drives: their 90 % / 10 %; every sample of both read
    assert DataSize.planned(1000, 500, test_fraction=0.2, validation_fraction=0.1) == DataSize(
        900, 100, 1500)


def test_the_pace_rescales_the_schedule_by_the_finished_fits() -> None:
    """Fits of 4, 2, 2 reference seconds on 2 processes: a schedule of 4 s. The first two
    took 1.5× their modelled time: the fits end at 1.5 × 4 = 6 s, 3 s after the 3 s gone."""
    pace = Pace([4.0, 2.0, 2.0], [[], [], []], 2)
    assert pace.makespan_ref_s == 4.0
    assert math.isnan(pace.ratio)
    pace.done(1, 3.0)
    pace.done(2, 3.0)
    assert pace.ratio == 1.5
    assert pace.to_go_s(3.0) == 3.0
    assert pace.to_go_s(7.0) == 0.0  # past the projection: nothing left, not negative
    assert "2/3 fits done" in pace.line(3.0) and "×1.50" in pace.line(3.0)
    pace.done(0, 6.0)
    assert pace.line(6.0) == "[run] 3/3 fits done in 0.1 min"


def test_the_calibration_is_a_positive_duration_of_a_few_milliseconds() -> None:
    c = calibrate_s(rounds=3)
    assert 1e-4 < c < 1.0


@pytest.mark.slow
def test_the_tcn_reuses_the_ekfs_tuning_with_the_same_numbers(monkeypatch: pytest.MonkeyPatch
                                                               ) -> None:
    """The hybrid TCN tunes the EKF-DBM it runs on, as the benchmark's ekf-dbm does: it waits
    for that fit and is handed its memoised searches (observers.filters.tuning), in one
    process or two, and its numbers are those of a run that memoises nothing."""
    from sideslip.observers.filters import tuning

    recs = [turning_recording(n=1500, seed=i, name=f"r{i}", v_mps=8 + 2 * i,
                              amplitude_rad=0.03 + 0.01 * i) for i in range(4)]
    veh = get_vehicle("stadtpilot-a6")
    cfg = BenchmarkConfig(preset="quick", n_seeds=1, observers=("hybrid-tcn", "ekf-dbm"))
    lines: list[str] = []
    tuning.clear_memo()
    two = run_benchmark(recs, veh, cfg, jobs=2, log=lines.append).to_json()
    tuning.clear_memo()
    one = run_benchmark(recs, veh, cfg, jobs=1).to_json()
    assert tuning.memo_entries()  # the serial run memoised its searches ...
    tuning.clear_memo()
    searches = []
    real = tuning.multistart_nelder_mead

    def unmemoised(*args: Any, **kwargs: Any) -> Any:
        searches.append(kwargs.pop("memo_key"))
        return real(*args, **kwargs)

    monkeypatch.setattr("sideslip.observers.filters.ekf.multistart_nelder_mead", unmemoised)
    none = run_benchmark(recs, veh, cfg, jobs=1).to_json()
    assert not tuning.memo_entries()
    # ... a search came again (the TCN's seeds tune the EKF of the ekf-dbm fit), and the
    # numbers are those of the run that recomputed it, to the last bit
    assert len(searches) > len(set(searches))
    assert _without_clock(one) == _without_clock(none)
    assert _without_clock(two) == _without_clock(none)
    # the ekf-dbm fit ended before any TCN fit in the pool
    order = [ln.split("]")[0] for ln in lines if "fitted on the training split" in ln]
    assert order.index("[ekf-dbm") < order.index("[hybrid-tcn")
