"""What every reader does after it has mapped columns to channels: one home for it.

:func:`build_recordings` puts the channels on a uniform grid at the log's native rate (short
dropouts filled by interpolation and reported), splits at longer gaps into segments, derives
β_ref from the reference velocities where a log gives only those
(:func:`~sideslip.signals.derived.with_reference_sideslip`) and validates each segment.
Readers only translate names, units and signs.

For the logs read with a mapping file (:mod:`.tabular`, :mod:`.mdf`), :func:`finish` converts
the mapped columns to SI (:func:`convert_channels`), calls :func:`build_recordings`, checks the
steering scale and re-raises a validation error with the file and the mapped column of each
channel it names (:func:`with_context`), so that the user knows which line of the mapping
file to fix.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import (
    MappingError,
    NonFiniteError,
    ReaderError,
    SideslipError,
    SignalError,
    TimeBaseError,
    UnitError,
)
from ..signals.derived import with_reference_sideslip
from ..signals.recording import Recording, RecordingMeta, time_stamp_problem
from ..signals.resample import (
    align_channels,
    nan_runs_to_segments,
    resample_recording,
    to_uniform_grid,
)
from ..signals.validation import check_finite, check_steering_scale, runs, validate
from .mapping import ColumnMapping

FloatArray = NDArray[np.float64]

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
        cols, filled, filled_spans = fill_short_nan_runs(t, cols, interpolate_nan_s)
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
        rec = with_reference_sideslip(
            Recording(grid[a:b], {c: v[a:b] for c, v in gridded.items()}, m))
        if check:
            validate(rec)
        out.append(rec)
    if not out:
        raise ReaderError(f"{meta.source or meta.name}: no segment of usable length")
    return out


def _sorted_error(t: NDArray[np.float64], meta: RecordingMeta) -> Recording:
    # constructing a Recording raises the detailed TimeBaseError
    return Recording(t, {}, meta)


def fill_short_nan_runs(t: NDArray[np.float64], cols: dict[str, NDArray[np.float64]],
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


# ---------------------------------------------------------------------- mapped logs
def check_time_column(t_s: FloatArray, path: Path | str, column: str) -> None:
    """Raise :class:`TimeBaseError` naming the column and row for NaN, duplicate or
    decreasing time stamps (time stamps are never repaired: which sample is right is unknown)."""
    t = np.asarray(t_s, dtype=np.float64)
    if t.size < 2:
        raise ReaderError(f"{path}: a log needs at least 2 samples, found {t.size}")
    problem = time_stamp_problem(t)
    if problem is None:
        return
    kind, i, count = problem
    if kind == "non-finite":
        raise TimeBaseError(f"{path}: time column {column!r} holds {t[i]} at row {i} "
                            f"({count} non-finite time stamp(s)); every sample needs a time")
    raise TimeBaseError(
        f"{path}: time column {column!r} is not strictly increasing: {kind} time stamps "
        f"t={t[i]:.6g} s -> {t[i + 1]:.6g} s at rows {i}-{i + 1} ({count} such step(s)). "
        "Sort or de-duplicate the log, or check that the time column and its unit are right.")


def convert_channels(m: ColumnMapping, raw: Mapping[str, FloatArray]) -> dict[str, FloatArray]:
    """Raw columns -> SI channels with each :class:`ColumnSpec` (unit, scale, offset, sign,
    steering ratio)."""
    ratio = m.steering_ratio
    return {name: m.channels[name].apply(v, name, ratio) for name, v in raw.items()}


def _mapping_notes(m: ColumnMapping) -> list[str]:
    notes = [f"mapped by {m.origin}: {m.describe()}"]
    if m.vehicle and m.vehicle != m.vehicle_params().name:
        notes.append(f"vehicle {m.vehicle_params().name!r} from {m.vehicle}")
    s = m.channels.get("steer_angle_rad")
    if s is not None and s.steering_wheel:
        notes.append(f"steer_angle_rad = steering-wheel angle / {m.steering_ratio:g} "
                     f"(steering ratio of {'the mapping' if s.steering_ratio else m.vehicle})")
    return notes


def _meta_for(p: Path, m: ColumnMapping, notes: list[str]) -> RecordingMeta:
    speed = m.channels.get("speed_mps")
    meta = RecordingMeta(
        name=m.name or p.stem, source=str(p), scenario=m.scenario,
        speed_source=(speed.source or f"column {speed.column!r}") if speed is not None else "",
        notes=tuple(notes))
    return meta.with_vehicle(m.vehicle_params()) if m.vehicle else meta


def with_context(e: SideslipError, p: Path, m: ColumnMapping) -> SideslipError:
    """The same error, with the file and the mapped column of each channel it names."""
    msg = str(e)
    named = [n for n in m.channels if n in msg
             # the consistency check speaks of "the speed channels"
             or ("speed" in msg.replace("_speed_", "").replace("speed_mps", "")
                 and (n == "speed_mps" or n.startswith("wheel_speed_")))]
    if not named:
        return type(e)(f"{msg} [file {p}; mapping {m.origin}]")
    cols = "; ".join(f"{n} <- {m.channels[n].describe()}" for n in named)
    return type(e)(f"{msg} [file {p}; mapping {m.origin}: {cols}]")


def finish(p: Path, m: ColumnMapping, t_s: FloatArray, raw: Mapping[str, FloatArray], *,
           interpolate_nan_s: float = 0.0, notes: list[str] | None = None,
           converted: bool = False, rate_hz: float | None = None) -> list[Recording]:
    """Convert (unless ``converted``), grid, split and validate; errors get the mapping context.

    ``rate_hz`` is the grid rate for :func:`build_recordings` (default: the log's own). A
    ``[log].rate_hz`` that differs from it is reached by anti-aliased resampling afterwards.
    """
    assert m.time is not None or converted
    if not converted:
        check_time_column(t_s, p, m.time.column if m.time else "t")
    chans = dict(raw) if converted else convert_channels(m, raw)
    meta = _meta_for(p, m, [*_mapping_notes(m), *(notes or [])])
    try:
        recs = build_recordings(t_s, chans, meta, rate_hz=rate_hz,
                                interpolate_nan_s=interpolate_nan_s)
        if m.vehicle and "steer_angle_rad" in m.channels:
            vehicle = m.vehicle_params()
            for rec in recs:
                check_steering_scale(rec, vehicle, m.steering_ratio)
        if m.rate_hz is not None and rate_hz is None:
            recs = [resample_recording(r, m.rate_hz) for r in recs]
    except MappingError:
        raise
    except (UnitError, NonFiniteError, TimeBaseError, SignalError, ReaderError) as e:
        raise with_context(e, p, m) from None
    return recs


# ---------------------------------------------------------------------- one time base per signal
def check_stream_time(p: Path | str, what: str, t: FloatArray) -> None:
    """Raise :class:`TimeBaseError` for a signal's own time base that is not strictly
    increasing; ``what`` names the signal (``MDF channel 'X' (for ay_mps2)``)."""
    problem = time_stamp_problem(t)
    if problem is None:
        return
    kind, i, _ = problem
    if kind == "non-finite":
        raise TimeBaseError(f"{p}: {what} has a non-finite time stamp at sample {i}")
    raise TimeBaseError(f"{p}: {what} has {kind} time stamps t={t[i]:.6g} s -> {t[i + 1]:.6g} s "
                        f"at samples {i}-{i + 1}")


def finish_streams(p: Path, m: ColumnMapping, streams: Mapping[str, tuple[FloatArray, FloatArray]],
                   notes: list[str], interpolate_nan_s: float, *, label: str,
                   item: str = "signal") -> list[Recording]:
    """Recordings from signals that each carry their own time base (MDF, CAN, ROS 2).

    ``streams`` maps channel -> ``(t_s, values in SI)``. The signals are brought onto one
    uniform grid at ``[log].rate_hz`` or, by default, the rate of the fastest signal
    (:func:`~sideslip.signals.resample.align_channels`: a faster signal is low-pass filtered
    at 0.8 × the grid's Nyquist frequency before it is sampled, every signal is linearly
    interpolated onto the grid, and gaps longer than 100 ms are left empty, which splits the
    log into segments). The per-signal rates go into the notes and into
    ``meta.extra["signal_rates_hz"]`` (``channel=rate`` pairs); ``label`` names the format
    and ``item`` what it calls a signal, for the messages.
    """
    rates: dict[str, float] = {}
    si: dict[str, tuple[FloatArray, FloatArray]] = {}
    filled_spans: list[tuple[float, float]] = []
    for ch, (t, vs) in streams.items():
        what = f"{label} {item} {m.channels[ch].column!r} (for {ch})"
        check_stream_time(p, what, t)
        rates[ch] = native_rate_hz(t, f"{p}: {what}")
        bad = ~np.isfinite(vs)
        if bad.any():
            if interpolate_nan_s > 0:
                try:
                    filled, fill_notes, spans = fill_short_nan_runs(t, {ch: vs},
                                                                     interpolate_nan_s)
                except ReaderError as e:
                    raise with_context(e, p, m) from None
                vs = filled[ch]
                notes.extend(fill_notes)
                filled_spans.extend(spans)
            else:
                r = runs(bad)
                where = "; ".join(f"t={t[a]:.3f}-{t[b - 1]:.3f} s" for a, b in r[:3])
                raise with_context(NonFiniteError(
                    f"{p.stem}: channel {ch} has {int(bad.sum())} NaN/inf samples in {len(r)} "
                    f"run(s): {where}. Fix the log, cut these spans, or pass interpolate_nan_s "
                    "to fill short runs (the filled samples are reported)."), p, m) from None
        si[ch] = (t, vs)
    rate = m.rate_hz if m.rate_hz is not None else max(rates.values())
    slower = sorted(ch for ch, r in rates.items() if r < 0.99 * rate)
    notes.append(f"{label} signal rates: " + ", ".join(f"{ch} {r:g} Hz" for ch, r in rates.items())
                 + f"; aligned on one {rate:g} Hz grid")
    if slower:
        notes.append(f"linearly interpolated up to {rate:g} Hz: {', '.join(slower)}")
    try:
        grid, aligned, align_notes = align_channels(si, rate)
    except SideslipError as e:
        raise with_context(e, p, m) from None
    notes.extend(align_notes)
    # NaN on the grid only where a signal has a gap > 100 ms: drop those grid points, and the
    # common gridding splits the log there into segments (and says so).
    ok = np.ones(grid.size, dtype=bool)
    for v in aligned.values():
        ok &= np.isfinite(v)
    if ok.sum() < 2:
        raise ReaderError(f"{p}: the mapped {label} signals have fewer than 2 common samples")
    recs = finish(p, m, grid[ok], {k: v[ok] for k, v in aligned.items()}, converted=True,
                  notes=notes, rate_hz=rate, interpolate_nan_s=0.0)
    rates_extra = ("signal_rates_hz", ";".join(f"{ch}={r:g}" for ch, r in rates.items()))
    recs = [r.with_meta(extra=tuple(sorted({*r.meta.extra, rates_extra}))) for r in recs]
    if filled_spans:
        recs = [r.with_meta(filled_spans=tuple(sorted(set(filled_spans)))) for r in recs]
    return recs
