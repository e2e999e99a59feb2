"""Exactly rounded sums whose result does not depend on how the values were chunked, ordered
or aligned in memory.

A float64 sum done by numpy depends on its chunking (pairwise blocks of 8 and 128), on the
order of the values, on the array's alignment (the SIMD head and tail loops) and on the CPU's
instruction set: the same samples pooled in one process and on two workers differ in the last
bits. :class:`ExactSum` instead adds every float64 exactly, as an integer, and rounds once:

* each value's bits give its 53-bit integer significand ``m`` (sign applied) and biased
  exponent ``e``, x = m·2^(e−1075) (a subnormal: ``e`` = 1); ``m`` is split again into a signed
  high part ``m >> 26`` (|·| < 2^27) and a low part (0 ≤ · < 2^26);
* a compiled loop adds the parts into int64 accumulators, one pair per exponent: integer
  addition is exact and its order irrelevant (at most :data:`_SLICE` = 2^30 values per call,
  so no accumulator can overflow);
* the accumulators are added into one Python integer, Σ x·2^1074 (the smallest subnormal is
  2^−1074), which merges exactly with another sum's;
* :attr:`ExactSum.value` rounds that integer once to the nearest float64 (``Fraction`` →
  ``float``, round half to even): the value ``math.fsum`` of all the values gives.

Non-finite values propagate as in ordinary float addition (any NaN, or +∞ and −∞ together,
give NaN; otherwise ±∞), independently of order.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numba
import numpy as np
from numpy.typing import ArrayLike

#: Values per compiled call: 2^30 parts below 2^27 sum to below 2^57 < 2^63, exactly.
_SLICE = 1 << 30
#: Scale of the integer accumulator: x·2^1074 is an integer for every finite float64.
_SHIFT = 1074
_LOW_BITS = 26


class ExactSum:
    """A running exact sum of float64 values (module docstring): :meth:`add` arrays in any
    chunking and order, :meth:`merge` other sums; :attr:`value` is the correctly rounded sum
    of everything added, the same bits however the values were split."""

    __slots__ = ("_int", "_special")

    def __init__(self) -> None:
        self._int = 0  # Σ x·2^_SHIFT over the finite values, exact
        self._special = 0.0  # Σ of the non-finite values (±∞ or NaN), order-independent

    def add(self, values: ArrayLike) -> ExactSum:
        """Add every element of ``values`` (any shape, converted to float64); returns self."""
        x = np.asarray(values, dtype=np.float64).ravel()
        if x.size == 0:
            return self
        finite = np.isfinite(x)
        if not finite.all():
            bad = x[~finite]
            # ±∞ and NaN add associatively among themselves: NaN if any NaN or both signs
            for v in (np.nan,) if np.isnan(bad).any() else np.unique(bad).tolist():
                self._special += float(v)
            x = x[finite]
        for start in range(0, x.size, _SLICE):
            self._int += _exact_int(x[start:start + _SLICE])
        return self

    def merge(self, other: ExactSum) -> ExactSum:
        """Add another sum's values (exactly); returns self."""
        self._int += other._int
        self._special += other._special
        return self

    @property
    def value(self) -> float:
        """The sum, rounded once to the nearest float64."""
        if self._special != 0.0 or self._special != self._special:  # ±∞ or NaN
            return self._special
        try:
            return float(Fraction(self._int, 1 << _SHIFT))
        except OverflowError:  # beyond float range: rounds to ±∞, as a float sum would end
            return math.inf if self._int > 0 else -math.inf


def exact_sum(values: ArrayLike) -> float:
    """The correctly rounded sum of ``values`` (as ``math.fsum``, vectorised):
    :class:`ExactSum` of one array."""
    return ExactSum().add(values).value


def _exact_int(x: np.ndarray) -> int:
    """Σ x·2^_SHIFT over finite ``x`` (at most :data:`_SLICE` values), as a Python integer."""
    acc = np.zeros((2, 2047), dtype=np.int64)
    _accumulate(np.ascontiguousarray(x).view(np.int64), acc)
    total = 0
    for e in np.flatnonzero(acc[0] | acc[1]).tolist():
        # m·2^(e−1075)·2^1074 = (hi·2^26 + lo)·2^(e−1)
        total += ((int(acc[0, e]) << _LOW_BITS) + int(acc[1, e])) << (e - 1)
    return total


@numba.njit(cache=True, nogil=True)
def _accumulate(bits: np.ndarray, acc: np.ndarray) -> None:  # pragma: no cover - compiled
    """Add the significand parts of the finite float64 values whose bits are ``bits`` into
    ``acc[0, e]`` (high) and ``acc[1, e]`` (low), ``e`` the biased exponent."""
    low_mask = np.int64((1 << _LOW_BITS) - 1)
    for i in range(bits.size):
        b = bits[i]
        e = (b >> 52) & 0x7FF
        if e == 0x7FF:
            continue  # non-finite: summed by the caller
        m = b & 0xFFFFFFFFFFFFF
        if e == 0:
            e = 1  # subnormal: m·2^(1−1075), no implicit bit
        else:
            m |= np.int64(1) << 52
        if b < 0:
            m = -m
        acc[0, e] += m >> _LOW_BITS
        acc[1, e] += m & low_mask
