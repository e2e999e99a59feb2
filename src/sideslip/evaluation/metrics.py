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
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from statistics import NormalDist
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..observers.uncertainty import coverage, gaussian_nll
from ..units import DEG_PER_RAD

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
    if j < 2:
        return float("nan")
    r = hit.astype(np.float64) - float(hit.mean())
    sums = np.bincount(inv, weights=r, minlength=j)
    return float(math.sqrt(j / (j - 1) * float(np.sum(sums * sums))) / hit.size)


def error_stats(error_rad: ArrayLike, sigma_rad: ArrayLike | None = None,
                groups: ArrayLike | None = None) -> ErrorStats:
    """MAE, RMSE, P95 and max of |e|, and mean e (bias) of an error array in rad, reported in
    mrad; with ``sigma_rad`` (same shape, rad) the coverage of ±1σ and ±2σ and the mean
    Gaussian NLL over the samples whose σ is finite and positive; with ``groups`` (a block
    label per sample) the coverages' block-wise standard errors
    (:func:`clustered_share_se`)."""
    e = np.asarray(error_rad, dtype=np.float64)
    if e.size == 0:
        nan = float("nan")
        return ErrorStats(nan, nan, nan, nan, nan, 0)
    a = np.abs(e)
    ok = scored_sigma(e, sigma_rad)
    sigma: dict[str, Any] = {}
    if ok.any():
        s = np.asarray(sigma_rad, dtype=np.float64)[ok]
        sigma = {"coverage_1sigma": coverage(e[ok], s, 1.0),
                 "coverage_2sigma": coverage(e[ok], s, 2.0),
                 "nll": float(np.mean(gaussian_nll(e[ok], s))), "n_sigma": int(ok.sum())}
        if groups is not None:
            g = np.asarray(groups)[ok]
            a_ok = np.abs(e[ok])
            sigma.update(coverage_1sigma_se=clustered_share_se(a_ok <= s, g),
                         coverage_2sigma_se=clustered_share_se(a_ok <= 2.0 * s, g),
                         n_blocks=int(np.unique(g).size))
    return ErrorStats(
        mae_mrad=float(a.mean() * 1e3),
        rmse_mrad=float(np.sqrt(np.mean(e * e)) * 1e3),
        p95_mrad=float(np.percentile(a, 95) * 1e3),
        max_mrad=float(a.max() * 1e3),
        bias_mrad=float(e.mean() * 1e3),
        n=int(e.size),
        **sigma,
    )


def reliability(error_rad: ArrayLike, sigma_rad: ArrayLike | None,
                levels: Sequence[float] = RELIABILITY_LEVELS) -> dict[str, Any] | None:
    """The reliability curve of a stated σ: for each nominal central probability p of
    ``levels``, the observed share of errors with |e| ≤ z_p·σ, where z_p = Φ⁻¹((1 + p)/2) is
    the half-width of the central Gaussian interval of probability p. A calibrated Gaussian σ
    gives observed = nominal. Over the samples whose σ is finite and positive; None where
    there is none."""
    e = np.asarray(error_rad, dtype=np.float64)
    ok = scored_sigma(e, sigma_rad)
    if not ok.any():
        return None
    z = np.abs(e[ok]) / np.asarray(sigma_rad, dtype=np.float64)[ok]
    unit = NormalDist()
    half_widths = [unit.inv_cdf(0.5 + 0.5 * p) for p in levels]
    return {"nominal": [float(p) for p in levels],
            "observed": [float(np.mean(z <= k)) for k in half_widths],
            "n_sigma": int(ok.sum())}
