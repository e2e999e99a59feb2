"""How noisy the reference β itself is: its noise floor, estimated from the data.

An observer is scored against a reference β_ref = β + n. If n is white Gaussian noise of
standard deviation σ_n, even a perfect observer (β̂ = β) is charged an MAE of σ_n·√(2/π); an
observer whose MAE is at or below that floor cannot be told apart from a perfect one by this
reference.

σ_n is estimated from the high-frequency residual of β_ref against a local smooth fit: a
Savitzky–Golay filter (least-squares polynomial of ``order`` over a centred window of about
``window_s``; Savitzky & Golay 1964, Anal. Chem. 36(8)) gives the smooth part, and the residual
r = x − Hx of white noise has variance σ_n²·Σⱼ(δⱼ − hⱼ)² (the filter's noise gain; for a
least-squares smoother Σⱼ(δⱼ − hⱼ)² = 1 − h₀). The spread of r is taken robustly
(1.4826·median absolute deviation), so manoeuvre transients that the polynomial cannot follow
do not dominate it. The same estimate from sample-to-sample differences (kernel [1, −1], gain
2) is reported beside it as a cross-check: the signal's own change per sample inflates that
one, so it is an upper bound. Both see only the noise above the fit's bandwidth: noise that
was low-pass filtered (by the reference sensor or by resampling) is partly hidden from them.

Only samples whose reference is usable (:func:`~sideslip.signals.derived.usable_reference`)
are used, and only windows that lie wholly inside a run of such samples.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.signal import savgol_coeffs

from ..signals.derived import usable_reference
from ..signals.recording import Recording
from .quantiles import Chunks, median

#: Length of the local polynomial fit, s.
WINDOW_S = 0.2
#: Degree of the local polynomial fit.
ORDER = 2
#: Robust standard deviation of a Gaussian from its median absolute deviation.
MAD_TO_STD = 1.4826
#: Fewer residuals than this give no estimate.
MIN_RESIDUALS = 100


def smoothing_residual_kernel(rate_hz: float, window_s: float = WINDOW_S,
                              order: int = ORDER) -> np.ndarray:
    """The kernel δ − h that maps a signal to its residual against a centred Savitzky–Golay
    fit of degree ``order`` over the odd number of samples closest to ``window_s`` (at least
    ``order + 2``)."""
    n = max(order + 2, int(round(window_s * rate_hz)))
    n += 1 - n % 2
    k = -savgol_coeffs(n, order)
    k[n // 2] += 1.0
    return np.asarray(k, dtype=np.float64)


def _usable_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index spans of the runs of True in ``mask``."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(),
                    strict=True))


def highpass_residuals(recordings: Sequence[Recording],
                       kernel_for: Callable[[float], np.ndarray],
                       min_speed_mps: float) -> np.ndarray:
    """The residuals ``(k ⊛ β_ref) / √Σk²`` over every run of usable samples, with the kernel
    ``k = kernel_for(rate_hz)`` of each recording's rate: white noise of σ_n gives residuals
    of standard deviation σ_n whatever the kernel."""
    out: list[np.ndarray] = []
    for rec in recordings:
        if "beta_ref_rad" not in rec:
            continue
        kernel = kernel_for(rec.meta.rate_hz)
        gain = float(np.sum(kernel * kernel))
        beta = rec["beta_ref_rad"]
        for a, b in _usable_runs(usable_reference(rec, min_speed_mps)):
            if b - a >= kernel.size:
                out.append(np.convolve(beta[a:b], kernel[::-1], mode="valid") / math.sqrt(gain))
    return np.concatenate(out) if out else np.empty(0)


def robust_std(x: np.ndarray) -> float:
    """1.4826 × the median absolute deviation of ``x`` (the standard deviation for a Gaussian)."""
    return robust_stds(lambda: [{0: np.asarray(x, dtype=np.float64)}])[0][0]


def robust_stds(chunks: Chunks) -> dict[Hashable, tuple[float, int]]:
    """:func:`robust_std` and the number of values of every group of ``chunks`` (read a few
    times, never held together: the medians by :func:`~.quantiles.median`, exactly)."""
    n: dict[Hashable, int] = {}
    rng: dict[Hashable, tuple[float, float]] = {}
    for chunk in chunks():
        for k, v in chunk.items():
            if v.size:
                lo, hi = rng.get(k, (math.inf, -math.inf))
                rng[k] = (min(lo, float(v.min())), max(hi, float(v.max())))
            n[k] = n.get(k, 0) + int(v.size)
    mid = median(chunks, n, rng)

    def deviations() -> Iterator[dict[Hashable, np.ndarray]]:
        for chunk in chunks():
            yield {k: np.abs(v - mid[k]) for k, v in chunk.items()}

    spread = {k: (0.0, max(abs(lo - mid[k]), abs(hi - mid[k]))) for k, (lo, hi) in rng.items()}
    mad = median(deviations, n, spread)
    return {k: (float(MAD_TO_STD * mad[k]), n[k]) for k in n}


def _kernel_for(method: str, window_s: float, order: int) -> Callable[[float], np.ndarray]:
    """The residual kernel of ``method`` per sampling rate."""
    if method == "smooth-fit":
        def kernel_for(rate_hz: float) -> np.ndarray:
            return smoothing_residual_kernel(rate_hz, window_s, order)
    elif method == "difference":
        def kernel_for(rate_hz: float) -> np.ndarray:
            return np.array([1.0, -1.0])
    else:
        raise ValueError(f"unknown noise-floor method {method!r}: smooth-fit or difference")
    return kernel_for


def _sigma(residuals: np.ndarray) -> tuple[float, int]:
    """The robust std of ``residuals`` and their number (NaN below :data:`MIN_RESIDUALS`)."""
    return _enough(robust_std(residuals) if residuals.size else float("nan"),
                   int(residuals.size))


def _enough(sigma: float, n: int) -> tuple[float, int]:
    return (float("nan") if n < MIN_RESIDUALS else sigma), n


def noise_sigma(recordings: Sequence[Recording], min_speed_mps: float, *,
                method: str = "smooth-fit", window_s: float = WINDOW_S,
                order: int = ORDER) -> tuple[float, int]:
    """σ_n of the reference, rad, and the number of residuals it rests on (NaN, n below
    :data:`MIN_RESIDUALS`). ``method``: ``"smooth-fit"`` (residual against the local
    polynomial) or ``"difference"`` (sample-to-sample differences)."""
    return _sigma(highpass_residuals(recordings, _kernel_for(method, window_s, order),
                                     min_speed_mps))


@dataclass(frozen=True, eq=False)
class NoiseResiduals:
    """The high-pass residuals of one recording's reference (:func:`noise_residuals`), which
    :func:`pooled_noise_floor` pools over a data set: against the local smooth fit of
    ``window_s`` and ``order``, and the sample-to-sample differences, rad."""

    smooth_fit_rad: np.ndarray
    difference_rad: np.ndarray
    window_s: float = WINDOW_S
    order: int = ORDER


def noise_residuals(recording: Recording, min_speed_mps: float, *,
                    window_s: float = WINDOW_S, order: int = ORDER) -> NoiseResiduals:
    """The residuals of one recording that its noise floor rests on
    (:func:`highpass_residuals` with both kernels)."""
    return NoiseResiduals(
        highpass_residuals([recording], _kernel_for("smooth-fit", window_s, order),
                           min_speed_mps),
        highpass_residuals([recording], _kernel_for("difference", window_s, order),
                           min_speed_mps), window_s, order)


def pooled_noise_floor(parts: Iterable[NoiseResiduals], *, window_s: float = WINDOW_S,
                       order: int = ORDER) -> dict[str, Any]:
    """The reference's noise floor from the residuals of several recordings
    (:func:`noise_residuals` with ``window_s`` and ``order``), pooled: the keys of
    :func:`reference_noise_floor`."""
    if any((p.window_s, p.order) != (window_s, order) for p in parts):
        raise ValueError(f"residuals of other fits than window_s={window_s}, order={order}")

    def chunks() -> Iterator[dict[Hashable, np.ndarray]]:
        for p in parts:
            yield {"smooth-fit": p.smooth_fit_rad, "difference": p.difference_rad}

    got = robust_stds(chunks)
    s, n = _enough(*got.get("smooth-fit", (float("nan"), 0)))
    s_diff, _ = _enough(*got.get("difference", (float("nan"), 0)))
    if not math.isfinite(s):
        return {"sigma_mrad": None, "mae_floor_mrad": None, "sigma_difference_mrad": None,
                "window_s": window_s, "order": order, "n_residuals": n,
                "method": "no usable reference"}
    return {"sigma_mrad": s * 1e3, "mae_floor_mrad": s * math.sqrt(2 / math.pi) * 1e3,
            "sigma_difference_mrad": s_diff * 1e3 if math.isfinite(s_diff) else None,
            "window_s": window_s, "order": order, "n_residuals": n,
            "method": (f"robust std of the reference's residual against a local degree-{order} "
                       f"polynomial fit over {window_s:g} s (Savitzky-Golay), corrected for "
                       "the fit's noise gain; MAE floor = sigma·sqrt(2/pi)")}


def reference_noise_floor(recordings: Sequence[Recording], min_speed_mps: float, *,
                          window_s: float = WINDOW_S, order: int = ORDER) -> dict[str, Any]:
    """The reference's noise floor over ``recordings``: ``sigma_mrad`` (σ_n from the residual
    against the local smooth fit), ``mae_floor_mrad`` (σ_n·√(2/π), the MAE of a perfect
    observer), ``sigma_difference_mrad`` (the cross-check from sample-to-sample differences,
    an upper bound), ``window_s``, ``order``, ``n_residuals`` and ``method`` in words; the
    numbers are None where there are too few usable reference samples. The residuals of
    each recording (:func:`noise_residuals`), pooled (:func:`pooled_noise_floor`)."""
    return pooled_noise_floor([noise_residuals(r, min_speed_mps, window_s=window_s,
                                               order=order) for r in recordings],
                              window_s=window_s, order=order)


def within_noise_floor(mae_mrad: float | None, floor: dict[str, Any]) -> bool | None:
    """Whether an MAE is at or below the reference's MAE floor (None where either is
    unknown)."""
    lim = floor.get("mae_floor_mrad")
    if mae_mrad is None or lim is None or math.isnan(mae_mrad):
        return None
    return bool(mae_mrad <= lim)
