"""Exact quantiles of values that are read in chunks and never held together.

A pooled score over a fleet (the 95th percentile of |e|, the median of the reference's
residuals) must equal the one computed over all samples at once, without holding them. The
values are read in chunks (one drive at a time, from files), possibly several times: each pass
counts, per group, the values in :data:`BINS` equal bins of the interval known to hold the
wanted order statistic, and narrows the interval to its bin; once that bin holds at most
:data:`COLLECT` values, one more pass collects and sorts them. The k-th smallest value is
found exactly (order statistics are values of the data), in a few passes, with memory
O(:data:`BINS` + :data:`COLLECT`) per group. From the order statistics, :func:`percentile`
and :func:`median` interpolate as ``numpy.percentile`` (linear) and ``numpy.median`` do.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Iterable, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

#: Bins per counting pass.
BINS = 4096
#: A bin with at most this many values is collected and sorted.
COLLECT = 1 << 18

#: Re-readable chunks: each call gives, chunk by chunk, the values of every group in it.
Chunks = Callable[[], Iterable[Mapping[Hashable, NDArray[np.float64]]]]


class _Search:
    """Where one order statistic (0-based ``rank``) of one group lies: in [lo, hi] (``hi``
    included only while ``closed``), above ``below`` values; ``mode`` says what the next pass
    does: ``count`` (bins), ``collect`` (the values, few) or ``distinct`` (the count of each
    distinct value: an interval too narrow to split holds few of them)."""

    def __init__(self, rank: int, lo: float, hi: float) -> None:
        self.rank, self.lo, self.hi, self.closed, self.below = rank, lo, hi, True, 0
        self.mode = "count"
        self.value: float | None = None
        self.counts = np.zeros(BINS, dtype=np.int64)
        self.n_below = 0
        self.inner = (math.inf, -math.inf)
        self.found: list[NDArray[np.float64]] = []
        self.distinct: dict[float, int] = {}

    def inside(self, v: NDArray[np.float64]) -> NDArray[np.bool_]:
        return (v >= self.lo) & ((v <= self.hi) if self.closed else (v < self.hi))

    def read(self, v: NDArray[np.float64], edges: NDArray[np.float64] | None) -> None:
        """Take one chunk's values of the group in this pass."""
        inner = v[self.inside(v)]
        if self.mode == "collect":
            self.found.append(inner)
        elif self.mode == "distinct":
            for x, c in zip(*np.unique(inner, return_counts=True), strict=True):
                self.distinct[float(x)] = self.distinct.get(float(x), 0) + int(c)
        else:
            assert edges is not None
            self.n_below += int(np.count_nonzero(v < self.lo))
            if inner.size:
                self.inner = (min(self.inner[0], float(inner.min())),
                              max(self.inner[1], float(inner.max())))
            idx = np.clip(np.searchsorted(edges, inner, side="right") - 1, 0, BINS - 1)
            self.counts += np.bincount(idx, minlength=BINS)

    def settle(self, edges: NDArray[np.float64] | None) -> None:
        """After a pass: the value, or the next interval and mode."""
        k = self.rank - self.below
        if self.mode == "collect":
            self.value = float(np.sort(np.concatenate(self.found))[k])
            return
        if self.mode == "distinct":
            seen = 0
            for x in sorted(self.distinct):
                seen += self.distinct[x]
                if seen > k:
                    self.value = x
                    return
            raise AssertionError("the rank lies outside the interval")
        assert edges is not None
        k = self.rank - self.n_below
        if self.inner[0] == self.inner[1]:  # every value of the interval is the same
            self.value = self.inner[0]
            return
        cum = np.cumsum(self.counts)
        b = min(int(np.searchsorted(cum, k, side="right")), BINS - 1)
        before = (self.lo, self.hi, self.closed)
        self.below = self.n_below + (int(cum[b - 1]) if b > 0 else 0)
        self.lo, self.hi = float(edges[b]), float(edges[b + 1])
        self.closed = self.closed and b == BINS - 1
        if int(self.counts[b]) <= COLLECT:
            self.mode = "collect"
        elif (self.lo, self.hi, self.closed) == before:  # too narrow to split in bins
            self.mode = "distinct"
        self.counts[:] = 0
        self.n_below = 0
        self.inner = (math.inf, -math.inf)


def order_statistics(chunks: Chunks, wanted: Mapping[Hashable, Sequence[int]],
                     ranges: Mapping[Hashable, tuple[float, float]]
                     ) -> dict[tuple[Hashable, int], float]:
    """The values of the 0-based ``ranks`` ``wanted[group]`` among each group's finite
    values, exactly, by passes over ``chunks`` (module docstring); ``ranges[group]`` is the
    group's (min, max)."""
    searches = {(g, r): _Search(r, *ranges[g]) for g, ranks in wanted.items() for r in ranks}
    while True:
        open_ = {k: s for k, s in searches.items() if s.value is None}
        if not open_:
            break
        edges = {k: np.linspace(s.lo, s.hi, BINS + 1) for k, s in open_.items()
                 if s.mode == "count"}
        for chunk in chunks():
            for k, s in open_.items():
                v = chunk.get(k[0])
                if v is not None and v.size:
                    s.read(v, edges.get(k))
        for k, s in open_.items():
            s.settle(edges.get(k))
    return {k: float(s.value) for k, s in searches.items() if s.value is not None}


def percentile_ranks(n: int, q: float) -> tuple[int, int, float]:
    """(k, k + 1 clipped, t) such that ``numpy.percentile(x, q)`` (linear) of n values is
    x₍ₖ₎ + t·(x₍ₖ₊₁₎ − x₍ₖ₎), ranks 0-based."""
    h = np.true_divide(q, 100) * (n - 1)
    k = int(math.floor(h))
    return k, min(k + 1, n - 1), float(h - k)


def lerp(a: float, b: float, t: float) -> float:
    """``numpy.percentile``'s linear interpolation between neighbouring order statistics
    (the same operations, so the same rounding)."""
    d = b - a
    return float(b - d * (1 - t)) if t >= 0.5 else float(a + d * t)


def percentile(chunks: Chunks, q: float, counts: Mapping[Hashable, int],
               ranges: Mapping[Hashable, tuple[float, float]]) -> dict[Hashable, float]:
    """The ``q``-th percentile (``numpy.percentile``, linear) of each group with ``counts``
    values (NaN for none) and (min, max) ``ranges``."""
    wanted = {g: percentile_ranks(n, q)[:2] for g, n in counts.items() if n > 0}
    got = order_statistics(chunks, wanted, ranges)
    out = {}
    for g, n in counts.items():
        if n == 0:
            out[g] = float("nan")
            continue
        k, k1, t = percentile_ranks(n, q)
        out[g] = lerp(got[(g, k)], got[(g, k1)], t)
    return out


def median(chunks: Chunks, counts: Mapping[Hashable, int],
           ranges: Mapping[Hashable, tuple[float, float]]) -> dict[Hashable, float]:
    """The median (``numpy.median``: the mean of the two middle values for an even count) of
    each group (NaN for none)."""
    wanted = {g: ((n - 1) // 2, n // 2) for g, n in counts.items() if n > 0}
    got = order_statistics(chunks, wanted, ranges)
    return {g: (float("nan") if n == 0 else
                float(np.mean([got[(g, (n - 1) // 2)], got[(g, n // 2)]])))
            for g, n in counts.items()}
