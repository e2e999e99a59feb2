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
#: EPYC VM of 2026-12-23, shared with other sessions (load average 7-10), where the paper
#: preset took 3323 s with --jobs 2 and the quick preset 172 s with --jobs 1.
REFERENCE_CALIBRATION_S = 0.38
#: Reading (cached) data, splitting, the report: seconds on the reference machine.
FIXED_S = {"paper": 146.0, "quick": 21.0}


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


def makespan_s(durations: Sequence[float], jobs: int) -> float:
    """When the last of ``durations`` ends, longest first on ``jobs`` processes."""
    ends = [0.0] * max(1, min(jobs, len(durations)))
    for d in sorted(durations, reverse=True):
        heapq.heapreplace(ends, ends[0] + d)
    return max(ends)


def estimate_s(fits: Sequence[str], n_samples: int, preset: str, jobs: int,
               calibration_s: float) -> float:
    """Estimated wall time of a benchmark with one fit per name in ``fits``."""
    scale = calibration_s / REFERENCE_CALIBRATION_S
    fixed = FIXED_S["quick" if preset == "quick" else "paper"]
    fixed *= n_samples / REFERENCE_SAMPLES["quick" if preset == "quick" else "paper"]
    return scale * (fixed + makespan_s([fit_s(f, preset, n_samples) for f in fits], jobs))


def peak_rss_mb() -> tuple[float, float]:
    """Peak resident memory, MB, of this process and of its largest finished child."""
    unit = 1.0 if sys.platform == "darwin" else 1024.0  # ru_maxrss: bytes there, KiB here
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * unit / 2**20
    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * unit / 2**20
    return own, child
