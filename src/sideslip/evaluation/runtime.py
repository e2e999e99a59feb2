"""The benchmark's run time before it runs: the measured seconds of each fit on a reference
machine, scaled by a short calibration of this one and scheduled on the processes.

A fit's time is :attr:`~sideslip.observers.registry.ObserverTraits.benchmark_fit_s` (measured
on the paper and quick data sets), scaled linearly with the samples for other data and by
``calibration / REFERENCE_CALIBRATION_S`` for this machine (its load included: the
calibration runs under it). The fits are scheduled longest first on ``jobs`` processes (as
:func:`~.benchmark.run_benchmark` submits them); the run is the last to finish plus the
fixed cost of reading the data and writing the report.
"""

from __future__ import annotations

import heapq
import resource
import sys
import time
from collections.abc import Sequence

import numpy as np

from ..observers import observer_traits

#: Samples of the paper and quick data sets (``benchmark_fit_s`` was measured on them).
REFERENCE_SAMPLES = {"paper": 1_026_541, "quick": 45_001}
#: :func:`calibrate_s` on the machine ``benchmark_fit_s`` was measured on: the 2-core AMD
#: EPYC VM of 2026-12-24 with nothing else running, where the paper preset took 735 s with
#: --jobs 2 (calibration 59 ms) and the quick preset 62 s (its calibration 110 ms: its
#: constants are scaled to 59 ms). The calibration of that idle VM read 59-110 ms within
#: 15 minutes: the estimate is as good as that.
REFERENCE_CALIBRATION_S = 0.059
#: Reading (cached) data, splitting, the report: seconds on the reference machine.
FIXED_S = {"paper": 15.0, "quick": 3.7}


def calibrate_s(repeats: int = 5) -> float:
    """Seconds of a fixed single-threaded workload (element-wise array arithmetic in a
    Python loop, as the filters and the training epochs run it): the median of ``repeats``,
    which on a shared machine sees its load as the fits will (the minimum would see the
    best moment). No BLAS call: a multi-threaded BLAS on small matrices measures the cores'
    contention, not their speed (18.7 s instead of 1 s on 2 loaded cores)."""
    rng = np.random.default_rng(0)
    w = rng.standard_normal(4096) * 0.1
    times = []
    for _ in range(repeats):
        a = rng.standard_normal(4096)
        t0 = time.perf_counter()
        for _ in range(1000):
            a = np.tanh(a * w + 0.01)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def fit_s(name: str, preset: str, n_samples: int) -> float:
    """Seconds of one fit of observer ``name`` on the reference machine, for ``n_samples``
    (the samples the run reads: fitted and scored)."""
    paper, quick = observer_traits(name).benchmark_fit_s
    ref = quick if preset == "quick" else paper
    return ref * n_samples / REFERENCE_SAMPLES["quick" if preset == "quick" else "paper"]


def waits_for(names: Sequence[str]) -> list[list[int]]:
    """For each fit of observer ``names[i]``, the fits it waits for: those of the observers
    it repeats (:attr:`~sideslip.observers.registry.ObserverTraits.fit_repeats`)."""
    return [[k for k, g in enumerate(names) if g in observer_traits(f).fit_repeats]
            for f in names]


def fit_order(durations: Sequence[float], after: Sequence[Sequence[int]]) -> list[int]:
    """The order in which the benchmark offers its fits to a free process: costliest first,
    a fit's cost its own time and that of the fits waiting for it (``after[k]``: those fit
    ``k`` waits for)."""
    n = len(durations)
    weight = [durations[i] + sum(durations[k] for k in range(n) if i in after[k])
              for i in range(n)]
    return sorted(range(n), key=lambda i: (-weight[i], i))


def makespan_s(durations: Sequence[float], jobs: int,
               after: Sequence[Sequence[int]] | None = None) -> float:
    """When the last of ``durations`` ends on ``jobs`` processes, as the benchmark schedules
    them: whenever a process is free, the first ready fit of :func:`fit_order` (``after[i]``:
    the fits that must end before fit ``i`` starts); a free process with no ready fit waits
    for the next one to end."""
    n = len(durations)
    deps = [list(a) for a in after] if after is not None else [[] for _ in range(n)]
    pending = fit_order(durations, deps)
    free = [0.0] * max(1, min(jobs, n))
    end: dict[int, float] = {}
    while pending:
        t = heapq.heappop(free)
        ready = [i for i in pending if all(k in end and end[k] <= t for k in deps[i])]
        if not ready:  # wait for the next fit to end
            heapq.heappush(free, min(e for e in end.values() if e > t))
            continue
        i = ready[0]
        pending.remove(i)
        end[i] = t + durations[i]
        heapq.heappush(free, end[i])
    return max(end.values(), default=0.0)


def estimate_s(fits: Sequence[str], n_samples: int, preset: str, jobs: int,
               calibration_s: float) -> float:
    """Estimated wall time of a benchmark with one fit per name in ``fits``."""
    scale = calibration_s / REFERENCE_CALIBRATION_S
    fixed = FIXED_S["quick" if preset == "quick" else "paper"]
    fixed *= n_samples / REFERENCE_SAMPLES["quick" if preset == "quick" else "paper"]
    return scale * (fixed + makespan_s([fit_s(f, preset, n_samples) for f in fits], jobs,
                                       waits_for(fits)))


def peak_rss_mb() -> tuple[float, float]:
    """Peak resident memory, MB, of this process and of its largest finished child."""
    unit = 1.0 if sys.platform == "darwin" else 1024.0  # ru_maxrss: bytes there, KiB here
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * unit / 2**20
    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * unit / 2**20
    return own, child
