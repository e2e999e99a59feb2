"""What every reader does after it has mapped columns to channels: one home for it.

:func:`build_recordings` puts the channels on a uniform grid at the log's native rate (short
dropouts filled by interpolation and reported), splits at longer gaps into segments, and
validates each segment. Readers only translate names, units and signs.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from ..errors import ReaderError
from ..signals.recording import Recording, RecordingMeta
from ..signals.resample import nan_runs_to_segments, to_uniform_grid
from ..signals.validation import check_finite, runs, validate

#: Dropouts up to this length are filled by linear interpolation (and reported).
MAX_FILL_S = 0.1


def native_rate_hz(t_s: NDArray[np.float64], name: str) -> float:
    """The nominal rate of a time base: the median step, rounded to a sensible value."""
    t = np.asarray(t_s, dtype=np.float64)
    if t.size < 2:
        raise ReaderError(f"{name}: a log needs at least 2 samples, found {t.size}")
    dt = float(np.median(np.diff(t)))
    if not dt > 0:
        raise ReaderError(f"{name}: cannot determine a sample rate (median time step {dt})")
    rate = 1.0 / dt
    for nice in (1000, 500, 400, 200, 100, 50, 40, 25, 20, 10):
        if abs(rate - nice) / nice < 0.02:
            return float(nice)
    return round(rate, 3)


def build_recordings(
    t_s: NDArray[np.float64],
    channels: Mapping[str, NDArray[np.float64]],
    meta: RecordingMeta,
    *,
    rate_hz: float | None = None,
    max_fill_s: float = MAX_FILL_S,
    interpolate_nan_s: float = 0.0,
    check: bool = True,
) -> list[Recording]:
    """Uniform grid, gap handling and validation for one log; returns its segments."""
    t = np.asarray(t_s, dtype=np.float64)
    if t.size == 0:
        raise ReaderError(f"{meta.source or meta.name}: the log holds no samples")
    if not channels:
        raise ReaderError(f"{meta.source or meta.name}: no channel could be read")
    if not np.all(np.isfinite(t)):
        i = int(np.flatnonzero(~np.isfinite(t))[0])
        raise ReaderError(f"{meta.source or meta.name}: time stamp {i} is {t[i]}")
    rate = rate_hz or native_rate_hz(t, meta.source or meta.name)
    cols = {k: np.asarray(v, dtype=np.float64) for k, v in channels.items()}
    notes: list[str] = []
    if interpolate_nan_s > 0:
        cols, filled, filled_spans = _fill_short_nan_runs(t, cols, interpolate_nan_s)
        notes.extend(filled)
        meta = meta.replace(filled_spans=(*meta.filled_spans, *filled_spans))
    else:
        # Check NaN before gridding so the message names the original time span.
        check_finite(Recording(t, cols, meta) if np.all(np.diff(t) > 0) else
                     _sorted_error(t, meta))
    grid, gridded, grid_notes, long_gaps = to_uniform_grid(t, cols, rate, max_fill_s=max_fill_s,
                                                           name=meta.source or meta.name)
    notes.extend(grid_notes)
    meta = meta.replace(rate_hz=rate, notes=(*meta.notes, *notes))
    pieces = nan_runs_to_segments(grid, gridded) if long_gaps else [(0, grid.size)]
    out: list[Recording] = []
    for k, (a, b) in enumerate(pieces):
        if b - a < 2:
            continue
        m = meta if len(pieces) == 1 else meta.replace(
            name=f"{meta.name}#{k}", segment=k,
            notes=(*meta.notes, f"segment {k} of {len(pieces)}: split at gaps longer than "
                   f"{max_fill_s * 1e3:.0f} ms"))
        rec = Recording(grid[a:b], {c: v[a:b] for c, v in gridded.items()}, m)
        if check:
            validate(rec)
        out.append(rec)
    if not out:
        raise ReaderError(f"{meta.source or meta.name}: no segment of usable length")
    return out


def _sorted_error(t: NDArray[np.float64], meta: RecordingMeta) -> Recording:
    # constructing a Recording raises the detailed TimeBaseError
    return Recording(t, {}, meta)


def _fill_short_nan_runs(t: NDArray[np.float64], cols: dict[str, NDArray[np.float64]],
                         max_s: float) -> tuple[dict[str, NDArray[np.float64]], list[str],
                                                list[tuple[float, float]]]:
    """Interpolate interior NaN runs up to ``max_s``; returns the columns, notes and the time
    spans filled (observers flag samples in them invalid)."""
    notes = []
    out = {}
    spans: list[tuple[float, float]] = []
    for k, v in cols.items():
        bad = ~np.isfinite(v)
        if not bad.any():
            out[k] = v
            continue
        v = v.copy()
        good = ~bad
        for a, b in runs(bad):
            span = t[min(b, t.size - 1)] - t[max(a - 1, 0)]
            if a == 0 or b == t.size or span > max_s:
                raise ReaderError(
                    f"channel {k}: NaN/inf run at t={t[a]:.3f}-{t[b - 1]:.3f} s is "
                    f"{'at the edge of the log' if a == 0 or b == t.size else f'{span:.3f} s long'}"
                    f"; only interior runs up to {max_s} s are interpolated. Cut the log there."
                )
            spans.append((float(t[a]), float(t[b - 1])))
        v[bad] = np.interp(t[bad], t[good], v[good])
        notes.append(f"{k}: interpolated {int(bad.sum())} NaN/inf sample(s) (runs ≤ {max_s} s, "
                     "on request)")
        out[k] = v
    return out, notes, sorted(set(spans))
