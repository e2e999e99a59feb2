"""Generic logs with a user mapping file: CSV, Parquet, flat MATLAB files, MDF4 (via :mod:`.mdf`).

The mapping (:mod:`sideslip.io.mapping`) says which column is which channel, in which unit,
with which sign. This module only gets the columns out of the file, loudly:

* CSV (pandas; ``[log].delimiter`` and ``[log].decimal`` for e.g. ``;`` and ``,``);
* Parquet (pyarrow; any Parquet file, not only our canonical one; a timestamp column may be the
  time base: it becomes seconds since its first value);
* MATLAB ``.mat``: top-level variables are the columns, ``struct.field`` reaches into structs.
  v7.3 files are HDF5 and need the optional package ``h5py``; without it the error says to
  save with ``save(..., '-v7')`` or to install h5py;
* MDF4 (``.mf4``, ``.mdf``, ``.dat``): :func:`sideslip.io.mdf.read_mdf` (asammdf, extra ``logs``).

Then :func:`finish` converts to SI (:meth:`ColumnSpec.apply`, which calls
:func:`sideslip.units.to_si`, the only place with unit factors) and hands the channels to
:func:`sideslip.io.common.build_recordings`, which grids, splits at gaps and validates. A
validation error is re-raised with the file and the mapped column of each channel it names,
so that the user knows which line of the mapping file to fix.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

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
from ..signals.recording import Recording, RecordingMeta, time_stamp_problem
from ..signals.resample import resample_recording
from ..vehicle.presets import VehicleParams
from .common import build_recordings
from .mapping import ColumnMapping, as_mapping, missing_column_error

FloatArray = NDArray[np.float64]

CSV_SUFFIXES = (".csv", ".tsv", ".txt")
PARQUET_SUFFIXES = (".parquet", ".pq")
MAT_SUFFIXES = (".mat",)
MDF_SUFFIXES = (".mf4", ".mdf", ".dat")


def read_mapped(path: str | Path, mapping: str | Path | ColumnMapping, *,
                interpolate_nan_s: float = 0.0) -> list[Recording]:
    """Read a CSV, Parquet, flat MATLAB or MDF4 log with a mapping into validated recordings.

    Parameters
    ----------
    path:
        The log file.
    mapping:
        A :class:`ColumnMapping` or the path of a mapping TOML file.
    interpolate_nan_s:
        Interior NaN/inf runs up to this length, s, are filled by linear interpolation (and
        reported in ``meta.notes``); 0 (default) makes any NaN an error.
    """
    p = Path(path)
    m = as_mapping(mapping)
    if not p.exists():
        raise ReaderError(f"{p}: no such file")
    if not p.is_file():
        raise ReaderError(f"{p}: not a file")
    kind = file_kind(p)
    if kind == "mdf":
        from .mdf import read_mdf

        return read_mdf(p, m, interpolate_nan_s=interpolate_nan_s)
    if m.time is None:
        raise MappingError(f"{m.origin}: a {p.suffix} log needs [log].time = {{ column = ..., "
                           "unit = \"s\" }} (only MDF signals carry their own time base)")
    getter: Callable[[str, bool], FloatArray]
    if kind == "csv":
        getter, n_rows = _csv_columns(p, m)
    elif kind == "parquet":
        getter, n_rows = _parquet_columns(p, m)
    else:
        getter, n_rows = _mat_columns(p, m)
    if n_rows == 0:
        raise ReaderError(f"{p}: the log has column names but no data rows")
    t_s = m.time.apply(getter(m.time.column, True))
    raw = {name: getter(spec.column, False) for name, spec in m.channels.items()}
    for name, v in raw.items():
        if v.shape != t_s.shape:
            raise ReaderError(f"{p}: channel {name} (column {m.channels[name].column!r}) has "
                              f"{v.size} samples but the time column {m.time.column!r} has "
                              f"{t_s.size}")
    return finish(p, m, t_s, raw, interpolate_nan_s=interpolate_nan_s)


def file_kind(p: Path) -> str:
    """``csv``, ``parquet``, ``mat`` or ``mdf`` from the suffix (else :class:`ReaderError`)."""
    s = p.suffix.lower()
    for kind, suffixes in (("csv", CSV_SUFFIXES), ("parquet", PARQUET_SUFFIXES),
                           ("mat", MAT_SUFFIXES), ("mdf", MDF_SUFFIXES)):
        if s in suffixes:
            return kind
    raise ReaderError(f"{p}: cannot tell the format from the suffix {p.suffix!r}; mapped logs "
                      f"are CSV {CSV_SUFFIXES}, Parquet {PARQUET_SUFFIXES}, MATLAB {MAT_SUFFIXES} "
                      f"or MDF4 {MDF_SUFFIXES}")


# ---------------------------------------------------------------------- SI, grid, validation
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


def mapping_notes(m: ColumnMapping) -> list[str]:
    notes = [f"mapped by {m.origin}: {m.describe()}"]
    s = m.channels.get("steer_angle_rad")
    if s is not None and s.steering_wheel:
        notes.append(f"steer_angle_rad = steering-wheel angle / {m.steering_ratio:g} "
                     f"(steering ratio of {'the mapping' if s.steering_ratio else m.vehicle})")
    return notes


def meta_for(p: Path, m: ColumnMapping, notes: list[str]) -> RecordingMeta:
    speed = m.channels.get("speed_mps")
    return RecordingMeta(
        name=m.name or p.stem, source=str(p), vehicle=m.vehicle, scenario=m.scenario,
        speed_source=(speed.source or f"column {speed.column!r}") if speed is not None else "",
        notes=tuple(notes))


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
    meta = meta_for(p, m, [*mapping_notes(m), *(notes or [])])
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


#: Accepted range of δ / δ_kin (see :func:`check_steering_scale`).
STEER_SCALE_RANGE = (0.4, 5.0)


def check_steering_scale(rec: Recording, vehicle: VehicleParams, steering_ratio: float | None,
                         min_cornering_s: float = 2.0) -> None:
    """Raise :class:`UnitError` where the road-wheel angle is off the kinematic one by a factor.

    In a turn the road-wheel angle is near the kinematic (Ackermann) angle
    δ_kin = L·r/v, larger by the understeer term K·ay (Gillespie, eq. 6-15). The median of
    δ/δ_kin over at least ``min_cornering_s`` of cornering (|r| > 0.1 rad/s, v > 3 m/s,
    |δ_kin| > 0.01 rad) must lie in :data:`STEER_SCALE_RANGE`. Measured on the real logs:
    1.10 on each of the 31 ME227 runs, 1.71 on the race car at the limit (stanford-250lm).
    A steering-wheel angle mapped as a road-wheel angle gives ≈ the steering ratio (12-20);
    a road-wheel angle declared ``steering_wheel = true`` gives ≈ 1/ratio; degrees declared
    as rad ≈ 57.
    """
    from ..signals.derived import vehicle_speed

    if not (rec.has("steer_angle_rad", "yaw_rate_radps")
            and (rec.has_wheel_speeds or "speed_mps" in rec)):
        return
    v = vehicle_speed(rec, vehicle)
    r = rec["yaw_rate_radps"]
    d = rec["steer_angle_rad"]
    kin = vehicle.wheelbase_m * r / np.maximum(v, 0.1)
    sel = (v > 3.0) & (np.abs(r) > 0.1) & (np.abs(kin) > 0.01) & np.isfinite(d)
    if sel.sum() < max(50, int(min_cornering_s * rec.meta.rate_hz)):
        return
    k = float(np.median(d[sel] / kin[sel]))
    lo, hi = STEER_SCALE_RANGE
    if lo < k < hi or k <= 0:  # k <= 0: a flipped sign, reported by check_consistency
        return
    idx = np.flatnonzero(sel)
    ratio = steering_ratio or vehicle.steering_ratio
    candidates = {
        "a steering-wheel angle mapped as the road-wheel angle: set steering_wheel = true "
        f"(ratio {vehicle.steering_ratio:g} of {vehicle.name})": vehicle.steering_ratio,
        "a road-wheel angle declared steering_wheel = true (remove it)": 1.0 / ratio,
        "degrees declared as rad (unit = \"deg\")": 180.0 / np.pi,
        "rad declared as degrees (unit = \"rad\")": np.pi / 180.0,
    }
    best = min(candidates, key=lambda c: abs(np.log(k / candidates[c])))
    raise UnitError(
        f"{rec.meta.name}: steer_angle_rad is {k:.3g} × the kinematic angle L·r/v (L = "
        f"{vehicle.wheelbase_m:g} m) over {int(sel.sum())} cornering samples "
        f"(t={rec.t_s[idx[0]]:.1f}-{rec.t_s[idx[-1]]:.1f} s); a consistent log gives 1-2. "
        f"Most likely {best}.")


# ---------------------------------------------------------------------- column sources
def _numeric(values: Any, p: Path, column: str, *, is_time: bool, time_unit: str = "s",
             row_offset: int = 0) -> FloatArray:
    """A column as float64; a non-number names the row and the value (never coerced to NaN)."""
    import pandas as pd

    s = values if isinstance(values, pd.Series) else pd.Series(values)
    if is_time and (pd.api.types.is_datetime64_any_dtype(s) or
                    pd.api.types.is_timedelta64_dtype(s)):
        return _datetime_seconds(s, p, column, time_unit)
    if pd.api.types.is_bool_dtype(s):
        return s.to_numpy(dtype=np.float64, na_value=np.nan)
    if pd.api.types.is_numeric_dtype(s):
        try:
            return s.to_numpy(dtype=np.float64, na_value=np.nan)
        except (TypeError, ValueError) as e:
            raise ReaderError(f"{p}: column {column!r} cannot be read as numbers: {e}") from None
    # object / string column: numbers written as text, or something else
    conv = pd.to_numeric(s, errors="coerce")
    spelled_nan = s.astype(str).str.strip().str.lower().isin(["", "nan", "inf", "-inf", "+inf"])
    failed = conv.isna() & s.notna() & ~spelled_nan
    if failed.any():
        if is_time:
            try:
                dt = pd.to_datetime(s, format="ISO8601")
            except (ValueError, TypeError, OverflowError):
                dt = None
            if dt is not None:
                return _datetime_seconds(dt, p, column, time_unit)
        i = int(np.flatnonzero(failed.to_numpy())[0])
        raise ReaderError(
            f"{p}: column {column!r} holds {str(s.iloc[i])[:40]!r} at row {i + row_offset}, "
            f"not a number ({int(failed.sum())} such value(s)). Check [log].delimiter / "
            "[log].decimal, or remove a units row below the header.")
    return conv.to_numpy(dtype=np.float64, na_value=np.nan)


def _datetime_seconds(s: Any, p: Path, column: str, time_unit: str) -> FloatArray:
    import pandas as pd

    if time_unit != "s":
        raise MappingError(f"{p}: time column {column!r} holds date-times; declare its unit as "
                           f"\"s\" (it becomes seconds since the first time stamp), not "
                           f"{time_unit!r}")
    s = pd.Series(s)
    if pd.api.types.is_timedelta64_dtype(s):
        return s.dt.total_seconds().to_numpy(dtype=np.float64, na_value=np.nan)
    first = s.dropna()
    if first.empty:
        raise TimeBaseError(f"{p}: time column {column!r} holds no time stamp")
    return (s - first.iloc[0]).dt.total_seconds().to_numpy(dtype=np.float64, na_value=np.nan)


def _frame_getter(df: Any, p: Path, m: ColumnMapping, row_offset: int
                  ) -> tuple[Callable[[str, bool], FloatArray], int]:
    names = [str(c) for c in df.columns]
    by_name = {str(c): c for c in df.columns}

    def get(column: str, is_time: bool) -> FloatArray:
        if column not in by_name:
            what = "time" if is_time else _channel_of(m, column)
            raise missing_column_error(p, column, what, names)
        unit = m.time.unit if (is_time and m.time is not None) else "s"
        return _numeric(df[by_name[column]], p, column, is_time=is_time, time_unit=unit,
                        row_offset=row_offset)

    return get, len(df)


def _channel_of(m: ColumnMapping, column: str) -> str:
    for n, s in m.channels.items():
        if s.column == column:
            return f"the {n}"
    return "a"


def _csv_columns(p: Path, m: ColumnMapping) -> tuple[Callable[[str, bool], FloatArray], int]:
    import pandas as pd

    if p.stat().st_size == 0:
        raise ReaderError(f"{p}: the file is empty")
    try:
        df = pd.read_csv(p, sep=m.delimiter, decimal=m.decimal, skipinitialspace=True,
                         low_memory=False, encoding="utf-8", encoding_errors="strict")
    except pd.errors.EmptyDataError:
        raise ReaderError(f"{p}: the file is empty (no header, no data)") from None
    except UnicodeDecodeError as e:
        raise ReaderError(f"{p}: not a UTF-8 text file (binary or another encoding?): {e}") \
            from None
    except Exception as e:  # pandas raises assorted errors on malformed text
        raise ReaderError(f"{p}: cannot read as CSV (separator {m.delimiter!r}): "
                          f"{type(e).__name__}: {e}") from None
    df.columns = [str(c).strip() for c in df.columns]
    _check_last_line(p, m.delimiter, len(df.columns))
    # row numbers in messages: the data row index (0 = first row under the header)
    return _frame_getter(df, p, m, row_offset=0)


def _check_last_line(p: Path, delimiter: str, n_columns: int) -> None:
    """A last line with fewer fields than the header means a file cut while being written."""
    with p.open("rb") as f:
        f.seek(max(0, p.stat().st_size - 65536))
        tail = f.read()
    lines = [ln for ln in tail.splitlines() if ln.strip()]
    if len(lines) < 2:
        return
    n = lines[-1].decode("utf-8", "replace").count(delimiter) + 1
    if n < n_columns:
        raise ReaderError(f"{p}: the last line has {n} of {n_columns} fields: the file looks "
                          "truncated; delete its last line or export it again")


def _parquet_columns(p: Path, m: ColumnMapping) -> tuple[Callable[[str, bool], FloatArray], int]:
    import pyarrow.parquet as pq

    if p.stat().st_size == 0:
        raise ReaderError(f"{p}: the file is empty")
    try:
        names = list(pq.read_schema(str(p)).names)
    except Exception as e:
        raise ReaderError(f"{p}: cannot read as Parquet (empty, truncated or not Parquet?): "
                          f"{type(e).__name__}: {e}") from None
    for col in m.columns():
        if col not in names:
            is_time = m.time is not None and col == m.time.column
            raise missing_column_error(p, col, "time" if is_time else _channel_of(m, col), names)
    try:
        df = pq.read_table(str(p), columns=m.columns()).to_pandas()
    except Exception as e:
        raise ReaderError(f"{p}: cannot read the Parquet data (truncated or corrupt?): "
                          f"{type(e).__name__}: {e}") from None
    return _frame_getter(df, p, m, row_offset=0)


# ---------------------------------------------------------------------- MATLAB
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _mat_header(p: Path) -> bytes:
    with p.open("rb") as f:
        return f.read(520)


def _is_hdf5_mat(header: bytes) -> bool:
    # MATLAB v7.3: a 512-byte user block with the text header, then HDF5
    return (header.startswith(b"MATLAB 7.3") or header.startswith(HDF5_SIGNATURE)
            or header[512:520] == HDF5_SIGNATURE)


def _load_mat(p: Path) -> tuple[Callable[[str], Any | None], list[str], Callable[[], None]]:
    """``(lookup, names, close)``: ``lookup("a.b")`` gives the variable/field or None."""
    header = _mat_header(p)
    if not header:
        raise ReaderError(f"{p}: the file is empty")
    if _is_hdf5_mat(header):
        return _load_mat73(p)
    import scipy.io

    try:
        data = scipy.io.loadmat(str(p), squeeze_me=True, struct_as_record=False)
    except NotImplementedError:
        return _load_mat73(p)
    except Exception as e:  # scipy raises assorted errors on corrupt files
        raise ReaderError(f"{p}: cannot read as a MATLAB file (empty, truncated or not a .mat?): "
                          f"{type(e).__name__}: {e}") from None
    top = {k: v for k, v in data.items() if not k.startswith("__")}

    def lookup(dotted: str) -> Any | None:
        obj: Any = top
        for part in dotted.split("."):
            if isinstance(obj, dict):
                if part not in obj:
                    return None
                obj = obj[part]
            elif hasattr(obj, "_fieldnames"):
                if part not in obj._fieldnames:
                    return None
                obj = getattr(obj, part)
            else:
                return None
        return obj

    names: list[str] = []
    for k, v in top.items():
        names.append(k)
        for f in getattr(v, "_fieldnames", []) or []:
            names.append(f"{k}.{f}")
            for g in getattr(getattr(v, f), "_fieldnames", []) or []:
                names.append(f"{k}.{f}.{g}")
    return lookup, names, lambda: None


def _load_mat73(p: Path) -> tuple[Callable[[str], Any | None], list[str], Callable[[], None]]:
    try:
        import h5py
    except ImportError:
        raise ReaderError(f"{p}: a MATLAB v7.3 (HDF5) file; reading it needs the package h5py "
                          "(pip install h5py), or save the file in MATLAB with "
                          "save(FILE, '-v7')") from None
    try:
        f = h5py.File(str(p), "r")
    except Exception as e:
        raise ReaderError(f"{p}: cannot open as a MATLAB v7.3 (HDF5) file (truncated?): "
                          f"{type(e).__name__}: {e}") from None
    names: list[str] = []

    def visit(name: str, obj: Any) -> None:
        if not name.startswith("#") and isinstance(obj, h5py.Dataset) and name.count("/") <= 2:
            names.append(name.replace("/", "."))

    try:
        f.visititems(visit)
    except Exception as e:
        f.close()
        raise ReaderError(f"{p}: corrupt MATLAB v7.3 file: {type(e).__name__}: {e}") from None

    def lookup(dotted: str) -> Any | None:
        key = dotted.replace(".", "/")
        try:
            if key not in f or not isinstance(f[key], h5py.Dataset):
                return None
            return np.asarray(f[key][()]).T  # MATLAB is column-major
        except Exception as e:
            raise ReaderError(f"{p}: cannot read {dotted} from the v7.3 file: "
                              f"{type(e).__name__}: {e}") from None

    return lookup, names, f.close


def _mat_columns(p: Path, m: ColumnMapping) -> tuple[Callable[[str, bool], FloatArray], int]:
    lookup, names, close = _load_mat(p)
    cols: dict[str, FloatArray] = {}
    try:
        for column in m.columns():
            is_time = m.time is not None and column == m.time.column
            obj = lookup(column)
            if obj is None:
                what = "time" if is_time else _channel_of(m, column)
                raise missing_column_error(p, column, what, names)
            a = np.asarray(obj)
            if a.dtype.kind not in "biuf":
                raise MappingError(f"{p}: variable {column!r} is not numeric (MATLAB class "
                                   f"{type(obj).__name__}, dtype {a.dtype}); map a numeric "
                                   "vector")
            a = np.squeeze(a)
            if a.ndim == 0:
                a = a.reshape(1)
            if a.ndim != 1:
                raise MappingError(f"{p}: variable {column!r} has shape {a.shape}, not a vector; "
                                   "a flat MATLAB log has one vector per signal")
            cols[column] = a.astype(np.float64)
    finally:
        close()

    def get(column: str, is_time: bool) -> FloatArray:
        return cols[column]

    assert m.time is not None
    return get, cols[m.time.column].size


__all__ = ["check_steering_scale", "check_time_column", "convert_channels", "file_kind", "finish",
           "read_mapped"]
