"""Arithmetic on sample streams that every consumer of estimates shares (numpy only).

:func:`hold_last` (and :func:`held_results`, β̂, σ and validity together) is the batch form of
what a streaming observer does over a sample it skips
(a non-finite input): it holds its last estimate. :class:`sideslip.observers.Monitored` and the
ONNX runtime (:mod:`sideslip.export.runtime`, which must import without numba) both use it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray


def hold_last(keep: NDArray[np.bool_], kept: NDArray[Any], fill: float = 0.0) -> NDArray[Any]:
    """Per sample of a stream: the value of the last kept sample at or before it.

    ``keep`` (n,) marks the kept samples, ``kept`` holds their values in order
    (``keep.sum()`` entries); samples before the first kept one get ``fill``.
    """
    n = keep.shape[0]
    last = np.maximum.accumulate(np.where(keep, np.arange(n), -1))
    src = np.cumsum(keep) - 1  # index into ``kept`` of each kept sample
    out = np.full(n, fill, dtype=np.result_type(kept.dtype, np.float64))
    held = last >= 0
    out[held] = kept[src[last[held]]]
    return out


def held_results(keep: NDArray[np.bool_], beta_kept: NDArray[Any], sigma_kept: NDArray[Any],
                 valid_kept: NDArray[np.bool_]
                 ) -> tuple[NDArray[Any], NDArray[Any], NDArray[np.bool_]]:
    """Per sample of a stream, from the results of its kept samples: β̂ held over a skipped
    sample (:func:`hold_last`, 0 before the first kept one), σ NaN and valid False there."""
    beta = hold_last(keep, beta_kept)
    sigma = np.full(keep.shape[0], np.nan)
    sigma[keep] = sigma_kept
    valid = np.zeros(keep.shape[0], dtype=bool)
    valid[keep] = valid_kept
    return beta, sigma, valid
