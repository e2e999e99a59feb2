"""Resampling onto the observers' uniform time base.

The observers run at :data:`~sideslip.signals.schema.OBSERVER_RATE_HZ` (50 Hz, like the
paper); reference sensors log at 100 Hz, 200 Hz or 1 kHz.
Downsampling is anti-aliased (a zero-phase low-pass before taking samples): decimating by
slicing would fold everything above the new Nyquist frequency back into the band.
"""

from __future__ import annotations

from collections.abc import Mapping
from fractions import Fraction

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from ..errors import ConfigError, TimeBaseError
from .recording import Recording
from .validation import runs

FloatArray = NDArray[np.float64]

#: Anti-alias cut-off as a fraction of the target Nyquist frequency.
CUTOFF_FRACTION = 0.8


def lowpass(x: FloatArray, fs_hz: float, cutoff_hz: float, order: int = 4) -> FloatArray:
    """Zero-phase Butterworth low-pass (forward-backward, so the order doubles)."""
    if cutoff_hz >= 0.5 * fs_hz:
        return np.asarray(x, dtype=np.float64)
    sos = signal.butter(order, cutoff_hz, fs=fs_hz, output="sos")
    x = np.asarray(x, dtype=np.float64)
    if x.size <= 3 * (2 * sos.shape[0] + 1):
        return x
    return signal.sosfiltfilt(sos, x)


def _rational(ratio: float) -> Fraction:
    f = Fraction(ratio).limit_denominator(1000)
    if abs(float(f) - ratio) > 1e-9 * ratio:
        raise ConfigError(f"resampling ratio {ratio} is not a simple rational number")
    return f


def resample_recording(rec: Recording, rate_hz: float) -> Recording:
    """Resample a uniformly sampled recording to ``rate_hz`` (anti-aliased when downsampling).

    Uses a polyphase FIR (``scipy.signal.resample_poly``, Kaiser window, linear phase with the
    delay compensated), so channels are neither delayed nor aliased.
    """
    if rate_hz <= 0:
        raise ConfigError(f"rate_hz must be positive, got {rate_hz}")
    src = rec.meta.rate_hz
    if abs(src - rate_hz) < 1e-9:
        return rec
    f = _rational(rate_hz / src)
    up, down = f.numerator, f.denominator
    n_out = int(np.ceil(len(rec) * up / down))
    t = rec.t_s[0] + np.arange(n_out) / rate_hz
    chans = {k: signal.resample_poly(v, up, down, padtype="line")[:n_out]
             for k, v in rec.channels.items()}
    note = (f"resampled {src:g} Hz -> {rate_hz:g} Hz (polyphase FIR, anti-aliased)"
            if rate_hz < src else f"upsampled {src:g} Hz -> {rate_hz:g} Hz (polyphase FIR)")
    return Recording(t, chans, rec.meta.replace(rate_hz=rate_hz).with_note(note))


def to_uniform_grid(
    t_s: FloatArray,
    columns: Mapping[str, FloatArray],
    rate_hz: float,
    *,
    max_fill_s: float = 0.1,
    name: str = "log",
) -> tuple[FloatArray, dict[str, FloatArray], list[str], list[tuple[float, float]]]:
    """Put samples with a jittery or gappy time base onto a uniform grid at ``rate_hz``.

    Short gaps (≤ ``max_fill_s``) are filled by linear interpolation and reported; longer gaps
    are returned as ``(t0, t1)`` spans so the caller can split there (the grid points inside
    them are NaN). Returns ``(t_grid, columns, notes, long_gaps)``.
    """
    t = np.asarray(t_s, dtype=np.float64)
    if t.size < 2:
        raise TimeBaseError(f"{name}: needs at least 2 samples, has {t.size}")
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.flatnonzero(dt <= 0)[0])
        raise TimeBaseError(f"{name}: timestamps not strictly increasing at t={t[i]:.6g} -> "
                            f"{t[i + 1]:.6g} s (index {i})")
    period = 1.0 / rate_hz
    # grid aligned to the first sample
    n = int(np.floor((t[-1] - t[0]) / period + 1e-9)) + 1
    grid = t[0] + np.arange(n) * period
    notes: list[str] = []
    gap_idx = np.flatnonzero(dt > 1.5 * period)
    short = [i for i in gap_idx if dt[i] <= max_fill_s + 1e-9]
    long_ = [(float(t[i]), float(t[i + 1])) for i in gap_idx if dt[i] > max_fill_s + 1e-9]
    if short:
        filled = sum(int(round(dt[i] / period)) - 1 for i in short)
        notes.append(f"filled {filled} missing sample(s) in {len(short)} short gap(s) "
                     f"(≤ {max_fill_s * 1e3:.0f} ms, longest {max(dt[short]) * 1e3:.0f} ms) by "
                     "linear interpolation")
    out: dict[str, FloatArray] = {}
    inside_long = np.zeros(n, dtype=bool)
    for a, b in long_:
        inside_long |= (grid > a + 1e-9) & (grid < b - 1e-9)
    for k, v in columns.items():
        g = np.interp(grid, t, np.asarray(v, dtype=np.float64))
        g[inside_long] = np.nan
        out[k] = g
    if long_:
        notes.append(f"{len(long_)} gap(s) longer than {max_fill_s * 1e3:.0f} ms left unfilled "
                     f"(first at t={long_[0][0]:.3f} s)")
    return grid, out, notes, long_


def align_channels(
    streams: Mapping[str, tuple[FloatArray, FloatArray]],
    rate_hz: float,
    *,
    max_fill_s: float = 0.1,
) -> tuple[FloatArray, dict[str, FloatArray], list[str]]:
    """Bring channels logged at different rates onto one grid at ``rate_hz``.

    ``streams`` maps channel -> (t, values) with its own time base. A stream sampled faster
    than ``rate_hz`` is low-pass filtered at 0.8 × the target Nyquist frequency before it is
    interpolated, so that nothing aliases. The grid spans the overlap of all streams.
    """
    if not streams:
        raise ConfigError("align_channels needs at least one stream")
    t0 = max(float(np.asarray(t)[0]) for t, _ in streams.values())
    t1 = min(float(np.asarray(t)[-1]) for t, _ in streams.values())
    if t1 <= t0:
        raise TimeBaseError("the channels' time spans do not overlap: "
                            + ", ".join(f"{k} {t[0]:.3f}-{t[-1]:.3f} s"
                                        for k, (t, _) in streams.items()))
    period = 1.0 / rate_hz
    grid = t0 + np.arange(int(np.floor((t1 - t0) / period + 1e-9)) + 1, dtype=np.float64) * period
    out: dict[str, FloatArray] = {}
    notes: list[str] = []
    for k, (t, v) in streams.items():
        t = np.asarray(t, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        fs = 1.0 / float(np.median(np.diff(t)))
        if fs > 1.01 * rate_hz:
            v = lowpass(v, fs, CUTOFF_FRACTION * 0.5 * rate_hz)
            notes.append(f"{k}: {fs:.0f} Hz low-pass filtered at "
                         f"{CUTOFF_FRACTION * 0.5 * rate_hz:.1f} Hz, then sampled at {rate_hz:g} Hz")
        g = np.interp(grid, t, v)
        dt = np.diff(t)
        for i in np.flatnonzero(dt > max_fill_s):
            g[(grid > t[i]) & (grid < t[i + 1])] = np.nan
        out[k] = g
    return grid, out, notes


def nan_runs_to_segments(t: FloatArray, columns: Mapping[str, FloatArray]) -> list[tuple[int, int]]:
    """Index ranges where every column is finite (to split around unfilled gaps)."""
    ok = np.ones(t.shape, dtype=bool)
    for v in columns.values():
        ok &= np.isfinite(v)
    return runs(ok)
