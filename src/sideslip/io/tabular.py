"""Generic logs with a user mapping file: CSV, Parquet, flat MATLAB files, MDF4 (via :mod:`.mdf`).

The mapping (:mod:`sideslip.io.mapping`) says which column is which channel, in which unit,
with which sign. This module only gets the columns out of the file, loudly:

* CSV (pandas; ``[log].delimiter`` and ``[log].decimal`` for e.g. ``;`` and ``,``);
* Parquet (pyarrow; any Parquet file, not only our canonical one; a timestamp column may be the
  time base: it becomes seconds since its first value);
* MATLAB ``.mat``: top-level variables are the columns, ``struct.field`` reaches into structs.
  v7.3 files are HDF5 and need the optional package ``h5py``; without it the error says to
  save with ``save(..., '-v7')`` or to install h5py;
* MDF4 (``.mf4``, ``.mdf``, ``.dat``): :func:`sideslip.io.mdf.read_mdf` (asammdf, extra ``logs``);
* CAN logs (candump ``.log``, ``.asc``, ``.blf``) with a DBC: :func:`sideslip.io.canlog.read_can`;
* ROS 2 bags (``.mcap``, a rosbag2 folder or its ``.db3``): :func:`sideslip.io.rosbag.read_rosbag`.

Then :func:`sideslip.io.common.finish` converts to SI (:meth:`ColumnSpec.apply`, which calls
:func:`sideslip.units.to_si`, the only place with unit factors) and hands the channels to
:func:`sideslip.io.common.build_recordings`, which grids, splits at gaps and validates. A
validation error is re-raised with the file and the mapped column of each channel it names,
so that the user knows which line of the mapping file to fix.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import MappingError, ReaderError, TimeBaseError
from ..signals.recording import Recording
from .canlog import CAN_SUFFIXES, read_can
from .common import finish
from .mapping import ColumnMapping, as_mapping, missing_column_error
from .mdf import read_mdf
from .rosbag import ROS_SUFFIXES, is_rosbag2_dir, read_rosbag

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
    if is_rosbag2_dir(p) or p.suffix.lower() in ROS_SUFFIXES:
        return read_rosbag(p, m, interpolate_nan_s=interpolate_nan_s)
    if not p.is_file():
        raise ReaderError(f"{p}: not a file")
    kind = file_kind(p)
    if kind == "mdf":
        return read_mdf(p, m, interpolate_nan_s=interpolate_nan_s)
    if kind == "can":
        return read_can(p, m, interpolate_nan_s=interpolate_nan_s)
    if m.kind != "columns":
        names = "DBC signals" if m.kind == "can" else "ROS topics"
        raise MappingError(f"{m.origin}: the mapping names {names}, but {p} is a {p.suffix} "
                           "table: map its columns (column = \"...\")")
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
    """``csv``, ``parquet``, ``mat``, ``mdf`` or ``can`` from the suffix (else
    :class:`ReaderError`)."""
    s = p.suffix.lower()
    for kind, suffixes in (("csv", CSV_SUFFIXES), ("parquet", PARQUET_SUFFIXES),
                           ("mat", MAT_SUFFIXES), ("mdf", MDF_SUFFIXES), ("can", CAN_SUFFIXES)):
        if s in suffixes:
            return kind
    raise ReaderError(f"{p}: cannot tell the format from the suffix {p.suffix!r}; mapped logs "
                      f"are CSV {CSV_SUFFIXES}, Parquet {PARQUET_SUFFIXES}, MATLAB {MAT_SUFFIXES} "
                      f", MDF4 {MDF_SUFFIXES}, CAN {CAN_SUFFIXES} or ROS 2 {ROS_SUFFIXES}")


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


__all__ = ["file_kind", "read_mapped"]
