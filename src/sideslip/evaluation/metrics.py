"""Error metrics and scores of the stated uncertainty σ.

The paper's metric is the mean absolute error in mrad (Section VI); beside it the RMSE, the
95th percentile and the maximum of |e|, as the public sideslip benchmark on ReV-StED
(Schäfke et al. 2026) reports them. Where an observer states a standard deviation σ per
sample, σ is scored as a Gaussian error bar: the share of errors inside ±1σ and ±2σ (0.683
and 0.954 for a calibrated Gaussian σ) and the mean negative log-likelihood of e under
N(0, σ²) (a proper scoring rule: lower is better; it punishes both a too narrow and a too wide
σ).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Iterable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass
from statistics import NormalDist
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..kernels.exact import ExactSum, exact_sum
from ..observers.uncertainty import gaussian_nll
from ..units import DEG_PER_RAD
from .quantiles import percentile

#: Nominal central probabilities of the reliability curve.
RELIABILITY_LEVELS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99)


@dataclass(frozen=True)
class ErrorStats:
    """Error statistics of β̂ − β_ref over ``n`` samples (NaN where ``n`` is 0), and scores of
    the stated σ over the ``n_sigma`` of them whose σ is finite and positive (NaN where
    ``n_sigma`` is 0, e.g. an observer that states no σ)."""

    mae_mrad: float
    rmse_mrad: float
    #: 95th percentile of |e| (linear interpolation between order statistics).
    p95_mrad: float
    max_mrad: float
    bias_mrad: float
    n: int
    #: Share (0–1) of the errors with |e| ≤ σ.
    coverage_1sigma: float = float("nan")
    #: Share (0–1) of the errors with |e| ≤ 2σ.
    coverage_2sigma: float = float("nan")
    #: Mean of ½·ln(2πσ²) + e²/(2σ²), e and σ in rad, nats per sample.
    nll: float = float("nan")
    n_sigma: int = 0
    #: Standard errors of the two coverages from their block-to-block spread (errors within
    #: a block are correlated, so the binomial √(p(1−p)/n) would be far too small): the
    #: cluster-robust √(J/(J−1)·Σ_j (Σ_i (y_ij − p))²)/N over the J blocks; NaN with < 2.
    coverage_1sigma_se: float = float("nan")
    coverage_2sigma_se: float = float("nan")
    #: Blocks (independent stretches of driving) the σ scores are over; 0 where not given.
    n_blocks: int = 0

    @property
    def mae_deg(self) -> float:
        return self.mae_mrad * 1e-3 * DEG_PER_RAD

    @property
    def rmse_deg(self) -> float:
        return self.rmse_mrad * 1e-3 * DEG_PER_RAD

    @property
    def max_deg(self) -> float:
        return self.max_mrad * 1e-3 * DEG_PER_RAD

    def to_dict(self) -> dict[str, float | int | None]:
        d = asdict(self)
        d.update(mae_deg=self.mae_deg, rmse_deg=self.rmse_deg, max_deg=self.max_deg)
        return json_safe(d)


def json_safe(d: dict[str, Any]) -> dict[str, Any]:
    """``d`` with every NaN float replaced by None (JSON has no NaN: an empty score is null)."""
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}


def scored_sigma(error_rad: np.ndarray, sigma_rad: ArrayLike | None) -> np.ndarray:
    """A mask of the samples whose σ can be scored: finite and > 0 (none where σ is None)."""
    if sigma_rad is None:
        return np.zeros(error_rad.shape, dtype=bool)
    s = np.asarray(sigma_rad, dtype=np.float64)
    if s.shape != error_rad.shape:
        raise ValueError(f"sigma_rad has shape {s.shape}, the errors {error_rad.shape}")
    return np.isfinite(s) & (s > 0)


def clustered_share_se(hit: NDArray[np.bool_], groups: NDArray[Any]) -> float:
    """Standard error of the share ``hit.mean()`` when the samples come in correlated groups
    (blocks of one drive): √(J/(J−1)·Σ_j (Σ_{i∈j} (y_i − p))²) / N (the cluster-robust
    variance of a mean); NaN with fewer than two groups."""
    _, inv = np.unique(groups, return_inverse=True)
    j = int(inv.max()) + 1 if inv.size else 0
    hits = np.bincount(inv, weights=hit.astype(np.float64), minlength=j).astype(np.float64)
    sizes = np.bincount(inv, minlength=j).astype(np.float64)
    return _clustered_se(hits, sizes)


def _clustered_se(hits: NDArray[np.float64], sizes: NDArray[np.float64]) -> float:
    """:func:`clustered_share_se` from each group's hits and size: Σ_{i∈j}(y_i − p) is
    h_j − n_j·p."""
    j, n = hits.size, exact_sum(sizes)
    if j < 2 or n == 0:
        return float("nan")
    r = hits - sizes * (exact_sum(hits) / n)
    return float(math.sqrt(j / (j - 1) * exact_sum(r * r)) / n)


class ErrorSums:
    """What :class:`ErrorStats` is made of, summed chunk by chunk (:meth:`add`) over one group
    of samples: counts, sums of |e|, e², e and the NLL, the range of |e|, the hits of ±1σ/±2σ
    and, per block label, the σ-scored samples and hits. Adding chunks gives the statistics
    of their union exactly: counts are integers and the sums :class:`~sideslip.kernels.exact.
    ExactSum`, rounded once, so the same samples give the same bits however they are chunked,
    ordered or aligned (in one process or on many workers, on any CPU). The 95th percentile
    needs the values again (:func:`pooled_error_stats`)."""

    def __init__(self) -> None:
        self.n = self.n_sigma = self.hit1 = self.hit2 = 0
        self.sum_abs, self.sum_sq, self.sum_e, self.sum_nll = (ExactSum(), ExactSum(),
                                                               ExactSum(), ExactSum())
        self.min_abs, self.max_abs = math.inf, -math.inf
        self.blocks: dict[int, NDArray[np.float64]] = {}
        self.grouped = False

    def add(self, error_rad: ArrayLike, sigma_rad: ArrayLike | None = None,
            groups: ArrayLike | None = None) -> None:
        """Add the samples of one chunk (errors, σ and block labels as :func:`error_stats`
        takes them)."""
        e = np.asarray(error_rad, dtype=np.float64)
        if e.size == 0:
            return
        a = np.abs(e)
        self.n += int(e.size)
        self.sum_abs.add(a)
        self.sum_sq.add(e * e)
        self.sum_e.add(e)
        self.min_abs = min(self.min_abs, float(a.min()))
        self.max_abs = max(self.max_abs, float(a.max()))
        ok = scored_sigma(e, sigma_rad)
        if not ok.any():
            return
        s = np.asarray(sigma_rad, dtype=np.float64)[ok]
        a_ok = a[ok]
        in1, in2 = a_ok <= s, a_ok <= 2.0 * s
        self.n_sigma += int(ok.sum())
        self.hit1 += int(in1.sum())
        self.hit2 += int(in2.sum())
        self.sum_nll.add(gaussian_nll(e[ok], s))
        if groups is not None:
            self.grouped = True
            labels, inv = np.unique(np.asarray(groups)[ok], return_inverse=True)
            per = np.stack([np.bincount(inv, minlength=labels.size).astype(np.float64),
                            np.bincount(inv, weights=in1, minlength=labels.size),
                            np.bincount(inv, weights=in2, minlength=labels.size)], axis=1)
            for label, row in zip(labels.tolist(), per, strict=True):
                old = self.blocks.get(label)
                self.blocks[label] = row if old is None else old + row

    def stats(self, p95_rad: float) -> ErrorStats:
        """The statistics, given the group's 95th percentile of |e| (rad)."""
        if self.n == 0:
            nan = float("nan")
            return ErrorStats(nan, nan, nan, nan, nan, 0)
        sigma: dict[str, Any] = {}
        if self.n_sigma:
            sigma = {"coverage_1sigma": self.hit1 / self.n_sigma,
                     "coverage_2sigma": self.hit2 / self.n_sigma,
                     "nll": self.sum_nll.value / self.n_sigma, "n_sigma": self.n_sigma}
            if self.grouped:
                per = np.array([self.blocks[k] for k in sorted(self.blocks)])
                sigma.update(coverage_1sigma_se=_clustered_se(per[:, 1], per[:, 0]),
                             coverage_2sigma_se=_clustered_se(per[:, 2], per[:, 0]),
                             n_blocks=len(self.blocks))
        return ErrorStats(
            mae_mrad=self.sum_abs.value / self.n * 1e3,
            rmse_mrad=math.sqrt(self.sum_sq.value / self.n) * 1e3,
            p95_mrad=p95_rad * 1e3,
            max_mrad=self.max_abs * 1e3,
            bias_mrad=self.sum_e.value / self.n * 1e3,
            n=self.n,
            **sigma,
        )


#: Re-readable chunks for :func:`pooled_error_stats`: each call gives, chunk by chunk, per
#: group the (errors, σ or None, block labels or None) of its samples in the chunk.
ErrorChunks = Callable[[], Iterable[Mapping[Hashable, tuple[Any, Any, Any]]]]


def pooled_error_stats(chunks: ErrorChunks) -> dict[Hashable, ErrorStats]:
    """:func:`error_stats` of every group over all chunks, reading the chunks once for the
    sums and a few more times for the exact 95th percentiles
    (:func:`~.quantiles.percentile`), never holding them together. Groups in the order
    first seen."""
    sums: dict[Hashable, ErrorSums] = {}
    for chunk in chunks():
        for key, (e, s, g) in chunk.items():
            sums.setdefault(key, ErrorSums()).add(e, s, g)

    def abs_errors() -> Iterator[dict[Hashable, NDArray[np.float64]]]:
        for chunk in chunks():
            yield {k: np.abs(np.asarray(e, dtype=np.float64)) for k, (e, _, _) in chunk.items()}

    p95 = percentile(abs_errors, 95, {k: x.n for k, x in sums.items()},
                     {k: (x.min_abs, x.max_abs) for k, x in sums.items() if x.n})
    return {k: x.stats(p95[k]) for k, x in sums.items()}


def error_stats(error_rad: ArrayLike, sigma_rad: ArrayLike | None = None,
                groups: ArrayLike | None = None) -> ErrorStats:
    """MAE, RMSE, P95 and max of |e|, and mean e (bias) of an error array in rad, reported in
    mrad; with ``sigma_rad`` (same shape, rad) the coverage of ±1σ and ±2σ and the mean
    Gaussian NLL over the samples whose σ is finite and positive; with ``groups`` (a block
    label per sample) the coverages' block-wise standard errors
    (:func:`clustered_share_se`). One chunk of :func:`pooled_error_stats`."""
    got = pooled_error_stats(lambda: [{0: (error_rad, sigma_rad, groups)}])
    return got[0] if 0 in got else ErrorSums().stats(float("nan"))


def reliability(error_rad: ArrayLike, sigma_rad: ArrayLike | None,
                levels: Sequence[float] = RELIABILITY_LEVELS) -> dict[str, Any] | None:
    """The reliability curve of a stated σ: for each nominal central probability p of
    ``levels``, the observed share of errors with |e| ≤ z_p·σ, where z_p = Φ⁻¹((1 + p)/2) is
    the half-width of the central Gaussian interval of probability p. A calibrated Gaussian σ
    gives observed = nominal. Over the samples whose σ is finite and positive; None where
    there is none. One chunk of :func:`pooled_reliability`."""
    return pooled_reliability([(error_rad, sigma_rad)], levels)


def pooled_reliability(chunks: Iterable[tuple[ArrayLike, ArrayLike | None]],
                       levels: Sequence[float] = RELIABILITY_LEVELS) -> dict[str, Any] | None:
    """:func:`reliability` over the (errors, σ) of all ``chunks``, counted chunk by chunk."""
    unit = NormalDist()
    half_widths = np.array([unit.inv_cdf(0.5 + 0.5 * p) for p in levels])
    hits = np.zeros(half_widths.size, dtype=np.int64)
    n = 0
    for error_rad, sigma_rad in chunks:
        e = np.asarray(error_rad, dtype=np.float64)
        ok = scored_sigma(e, sigma_rad)
        if not ok.any():
            continue
        z = np.abs(e[ok]) / np.asarray(sigma_rad, dtype=np.float64)[ok]
        hits += np.array([np.count_nonzero(z <= k) for k in half_widths])
        n += int(ok.sum())
    if n == 0:
        return None
    return {"nominal": [float(p) for p in levels],
            "observed": [float(h / n) for h in hits], "n_sigma": n}
