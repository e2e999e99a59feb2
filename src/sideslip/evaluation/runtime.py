"""The benchmark's run time before it runs: a cost model of each fit measured on a reference
machine, scaled by a short calibration of this one and scheduled on the processes.

A fit of observer ``name`` costs, on the reference machine, ``a + b · work + c · n_all``
seconds (its :attr:`~sideslip.observers.registry.ObserverTraits.fit_cost`): a fixed part
(the fit's own start, the tuning searches of a fixed size), a part per unit of
:func:`fit_work` (what grows with the data: the samples a physics observer runs over, the
sample-steps a network trains for, its out-of-fold copies included) and the estimate of
every sample read. This machine's speed, its load included, is
``calibration / REFERENCE_CALIBRATION_S`` (:func:`calibrate_s`). The fits are scheduled as
:func:`~.benchmark.run_benchmark` submits them (:func:`makespan_s`); the run is the last to
finish plus the fixed cost of reading the data and writing the report (:data:`FIXED_COST`).

How close it comes on the runs it was fitted to, and what limits it, is measured and dated
in docs/benchmark.md (figures in a docstring would rot).
"""

from __future__ import annotations

import heapq
import resource
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..observers import observer_traits
from ..observers.uncertainty import MIN_HELD_OUT_SAMPLES, SIGMA_FOLDS

#: :func:`calibrate_s` on the machine the costs are given for: the 2-core AMD EPYC VM with
#: nothing else running (six calibrations there on 2026-12-24 05:40 read 3.3-4.6 ms, mean
#: 3.7). The costs were fitted by ``benchmarks/runtime_constants.py`` to the runs of
#: 2026-12-24 13:07-14:04 UTC (the paper preset, the quick one twice, the race log and
#: ME227's unseen drives; the GRU's compiled training step), each brought to this
#: calibration by its own (2.8-3.3 ms).
REFERENCE_CALIBRATION_S = 0.0037
#: Reading (cached) data, splitting, the report on the reference machine: seconds, fixed
#: and per sample read (the runs above: 5-18 s besides their fits, not growing with the
#: samples).
FIXED_COST = (10.2, 0.0)


@dataclass(frozen=True)
class DataSize:
    """What a benchmark's fits read: the samples they train and validate on (the split's
    train and validation parts) and every sample they estimate."""

    n_train: int
    n_validation: int
    n_all: int

    @classmethod
    def planned(cls, n_fit: int, n_scored: int, *, test_fraction: float,
                validation_fraction: float) -> DataSize:
        """The sizes before the split is drawn: ``n_fit`` samples to split (a test part
        among them where ``n_scored`` is 0) and ``n_scored`` others scored whole."""
        test = test_fraction if n_scored == 0 else 0.0
        return cls(round(n_fit * (1.0 - test - validation_fraction)),
                   round(n_fit * validation_fraction), n_fit + n_scored)


def calibrate_s(rounds: int = 600) -> float:
    """Seconds of a fixed single-threaded workload of the kinds the fits run: in each of
    ``rounds`` rounds, the compiled float64 forward pass of a chain of the paper's MLP's
    shape over 512 rows (:func:`~sideslip.kernels.dense.dense_chain_rows`: fixed-order loops
    and the package's own tanh, as the compiled filters and epochs run) and 2000 small array
    operations called from Python (the interpreter and the array library's dispatch, as the
    torch-trained networks step); the mean round, after one not counted (the compiled code
    loaded) and without the slowest 5 % (the scheduler's hiccups). About 3 s on the
    reference machine.

    The mean over 3 s, not a median or minimum of a few: a shared VM's speed can switch
    between states every second or so (the host's other tenants), and the fits run through
    all of them (what this gives on the reference VM, and how far it can be off there:
    docs/benchmark.md). On a loaded machine the mean sees the load as the fits will. No
    library's vectorised transcendental (NumPy's tanh runs a SIMD kernel on some CPUs and the
    C library's on others, a factor of several that the fits do not see) and no BLAS call (a
    multi-threaded BLAS on small matrices measures the cores' contention, not their
    speed)."""
    from ..kernels.dense import PackedChain, dense_chain_rows

    rng = np.random.default_rng(0)
    sizes = (8, 16, 32, 64, 128, 32, 16, 1)
    chain = PackedChain.of([(rng.standard_normal((n_in, n_out)) / np.sqrt(n_in),
                             np.zeros(n_out), k < len(sizes) - 2) for k, (n_in, n_out) in
                            enumerate(zip(sizes[:-1], sizes[1:], strict=True))])
    x, extra, out = rng.standard_normal((512, sizes[0])), np.zeros(512), np.empty((512, 1))
    a, w, b = rng.standard_normal(64), rng.standard_normal(64), np.empty(64)
    times = []
    for _ in range(rounds + 1):
        t0 = time.perf_counter()
        dense_chain_rows(chain.theta, chain.layout, chain.inject, x, extra, out)
        for _ in range(1000):
            np.multiply(a, w, out=b)
            np.add(b, a, out=b)
        times.append(time.perf_counter() - t0)
    kept = np.sort(times[1:])[: max(1, int(round(0.95 * rounds)))]
    return float(np.mean(kept))


def fit_work(name: str, preset: str, size: DataSize) -> float:
    """The part of a fit of observer ``name`` that grows with the data: the training
    sample-steps of a learned observer with training preset ``preset`` (samples × epochs,
    :meth:`~sideslip.training.config.TrainConfig.epochs_for`; with
    :data:`~sideslip.observers.uncertainty.SIGMA_FOLDS` copies on the other folds where the
    validation part is too small to calibrate σ on), the training samples of any other."""
    config = observer_traits(name).training_config(preset)
    if config is None:
        return float(size.n_train)
    n = max(size.n_train, 1)
    steps = config.epochs_for(n) * n
    if size.n_validation < MIN_HELD_OUT_SAMPLES:
        fold = n * (SIGMA_FOLDS - 1) // SIGMA_FOLDS
        steps += SIGMA_FOLDS * config.epochs_for(fold) * fold
    return float(steps)


def fit_s(name: str, preset: str, size: DataSize) -> float:
    """Seconds of one benchmark fit of observer ``name`` (fit, estimate of every sample,
    scores) on the reference machine."""
    a, b, c = observer_traits(name).fit_cost
    return a + b * fit_work(name, preset, size) + c * size.n_all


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


def estimate_s(fits: Sequence[str], size: DataSize, preset: str, jobs: int,
               calibration_s: float) -> float:
    """Estimated wall time of a benchmark with one fit per name in ``fits``."""
    scale = calibration_s / REFERENCE_CALIBRATION_S
    fixed = FIXED_COST[0] + FIXED_COST[1] * size.n_all
    return scale * (fixed + makespan_s([fit_s(f, preset, size) for f in fits], jobs,
                                       waits_for(fits)))


class Pace:
    """How fast this run's fits go: the seconds the finished ones took over what the cost
    model gives them on the reference machine (:func:`fit_s`), and when the fits end at that
    pace. The start's estimate (:func:`estimate_s`) rests on a calibration of 3 s; this
    one on the fits themselves, so it corrects the estimate where the calibration caught the
    machine faster or slower than the run finds it.

    ``modelled_s``: each fit's :func:`fit_s`; ``after``: what each waits for
    (:func:`waits_for`); ``jobs``: the processes."""

    def __init__(self, modelled_s: Sequence[float], after: Sequence[Sequence[int]],
                 jobs: int) -> None:
        self.modelled_s = list(modelled_s)
        self.makespan_ref_s = makespan_s(self.modelled_s, jobs, after)
        self._measured = 0.0
        self._modelled = 0.0
        self.n_done = 0

    def done(self, i: int, measured_s: float) -> None:
        """Fit ``i`` took ``measured_s`` seconds."""
        self._measured += measured_s
        self._modelled += self.modelled_s[i]
        self.n_done += 1

    @property
    def ratio(self) -> float:
        """Seconds of this run per second of the reference machine, over the finished fits
        (NaN before the first)."""
        return self._measured / self._modelled if self._modelled > 0 else float("nan")

    def to_go_s(self, elapsed_s: float) -> float:
        """Seconds until the last fit ends, ``elapsed_s`` after the first started: the
        schedule's length at :attr:`ratio`, less what has passed (0 once it is past)."""
        return max(0.0, self.ratio * self.makespan_ref_s - elapsed_s)

    def line(self, elapsed_s: float) -> str:
        """The progress line the benchmark prints after each fit."""
        n = len(self.modelled_s)
        if self.n_done >= n:
            return f"[run] {n}/{n} fits done in {elapsed_s / 60:.1f} min"
        return (f"[run] {self.n_done}/{n} fits done in {elapsed_s / 60:.1f} min; at their pace "
                f"(×{self.ratio:.2f} the reference machine) the fits end in about "
                f"{self.to_go_s(elapsed_s) / 60:.1f} min")


def peak_rss_mb() -> tuple[float, float]:
    """Peak resident memory, MB, of this process and of its largest finished child."""
    unit = 1.0 if sys.platform == "darwin" else 1024.0  # ru_maxrss: bytes there, KiB here
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * unit / 2**20
    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * unit / 2**20
    return own, child
