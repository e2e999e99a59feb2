"""The benchmark's fits in parallel processes give the numbers of one process; its run-time
estimate schedules them as they run."""

from __future__ import annotations

from typing import Any

import pytest
from tests.conftest import turning_recording

from sideslip.evaluation.benchmark import BenchmarkConfig, run_benchmark
from sideslip.evaluation.runtime import estimate_s, fit_s, makespan_s, waits_for
from sideslip.vehicle import get_vehicle

#: What differs between two identical runs: wall times, and when and where they ran.
CLOCK = {"fit_s", "estimate_s", "estimate_samples_per_s", "date", "machine", "seconds",
         "elapsed_s", "epoch_s", "time_s", "timings"}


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
    one = run_benchmark(recs, veh, cfg, jobs=1).to_json()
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
    one = estimate_s(fits, 45_001, "quick", 1, calibration_s=0.2)
    two = estimate_s(fits, 45_001, "quick", 2, calibration_s=0.2)
    assert two < one
    # a machine twice as slow in the calibration: twice the time
    assert estimate_s(fits, 45_001, "quick", 2, calibration_s=0.4) == pytest.approx(2 * two)
    # a fit scales with the samples it reads
    assert fit_s("hybrid-gru", "paper", 2_000_000) == pytest.approx(
        2 * fit_s("hybrid-gru", "paper", 1_000_000))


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
