"""Arithmetic on sample streams that every consumer of estimates shares (numpy only).

:func:`hold_last` is the batch form of what a streaming observer does over a sample it skips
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
