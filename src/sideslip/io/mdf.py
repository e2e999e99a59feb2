"""MDF4 logs (ASAM MDF, ``.mf4``) with a user mapping file, via asammdf (extra ``logs``).

The mapping's ``column`` is the MDF channel name (``group`` picks the data group where a name
occurs in several). Each MDF signal carries its own time base (its group's master channel), so
``[log].time`` is not used. The signals are brought onto one uniform grid with
:func:`sideslip.signals.resample.align_channels` (a faster signal is low-pass filtered before it
is sampled, so nothing aliases) at ``[log].rate_hz`` or, by default, the rate of the fastest
mapped signal (rounded to a nominal rate: 100, 200, 1000 Hz…). A slower signal is
linearly interpolated onto that grid, and the notes say so. Gaps longer than 100 ms in a
signal split the log into segments (as for every reader:
:func:`sideslip.io.common.build_recordings`).

Where the MDF file declares a unit that :mod:`sideslip.units` knows and it differs from the
mapping's unit, that is an error: one of the two is wrong, and guessing which would be silent.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import (
    MappingError,
    ReaderError,
    UnitError,
)
from ..signals.recording import Recording
from ..units import canonical_unit
from .common import convert_channels, finish_streams
from .mapping import ColumnMapping, as_mapping, missing_column_error

FloatArray = NDArray[np.float64]


def _asammdf() -> Any:
    try:
        import asammdf
    except ImportError:
        raise ReaderError("reading MDF4 logs needs the package asammdf: pip install "
                          "'sideslip[logs]' (or pip install asammdf)") from None
    return asammdf


@contextlib.contextmanager
def _quiet_asammdf() -> Iterator[None]:
    """Silence asammdf's own reports on a corrupt file: its log messages, and the exception
    its ``MDF4.__del__`` raises after a failed open. The error we raise says what happened."""
    log = logging.getLogger("asammdf")
    old_level, old_hook = log.level, sys.unraisablehook

    def hook(u: Any) -> None:
        if not getattr(u.object, "__module__", "").startswith("asammdf"):
            old_hook(u)

    log.setLevel(logging.CRITICAL)
    sys.unraisablehook = hook
    try:
        yield
    finally:
        sys.unraisablehook = old_hook
        log.setLevel(old_level)


def read_mdf(path: str | Path, mapping: str | Path | ColumnMapping, *,
             interpolate_nan_s: float = 0.0) -> list[Recording]:
    """Read an MDF4 log with a mapping into validated recordings (see the module docstring)."""
    p = Path(path)
    m = as_mapping(mapping)
    asammdf = _asammdf()
    if not p.is_file():
        raise ReaderError(f"{p}: no such file")
    if p.stat().st_size == 0:
        raise ReaderError(f"{p}: the file is empty")
    with p.open("rb") as f:
        magic = f.read(8)
    if not magic.startswith(b"MDF "):
        raise ReaderError(f"{p}: not an MDF file (it starts with {magic!r}, an MDF file with "
                          "b'MDF     ')")
    with _quiet_asammdf():
        err: ReaderError | None = None
        try:
            mdf = asammdf.MDF(str(p))
        except Exception as e:  # asammdf raises assorted errors on corrupt files
            err = ReaderError(f"{p}: cannot read as MDF (truncated or corrupt?): "
                              f"{type(e).__name__}: {e}")
        gc.collect()  # asammdf's half-built object complains in __del__: let it do so here
    if err is not None:
        raise err
    try:
        with _quiet_asammdf():
            streams, notes = _streams(p, m, mdf)
    finally:
        with contextlib.suppress(Exception):
            mdf.close()
    if m.time is not None:
        notes.append(f"[log].time ({m.time.column!r}) not used: MDF signals carry their own "
                     "time base")
    si = {ch: (t, convert_channels(m, {ch: v})[ch]) for ch, (t, v) in streams.items()}
    return finish_streams(p, m, si, notes, interpolate_nan_s, label="MDF",
                          item="channel")


def _streams(p: Path, m: ColumnMapping, mdf: Any) -> tuple[dict[str, tuple[FloatArray, Any]],
                                                           list[str]]:
    try:
        names = list(mdf.channels_db)
    except Exception as e:
        raise ReaderError(f"{p}: corrupt MDF channel directory: {type(e).__name__}: {e}") from None
    streams: dict[str, tuple[FloatArray, Any]] = {}
    notes: list[str] = []
    for ch, spec in m.channels.items():
        if spec.column not in names:
            raise missing_column_error(p, spec.column, f"the {ch}", names)
        occurrences = list(mdf.channels_db[spec.column])
        if spec.group is None and len({g for g, _ in occurrences}) > 1:
            groups = sorted({g for g, _ in occurrences})
            raise MappingError(f"{p}: MDF channel {spec.column!r} (for {ch}) occurs in data groups "
                               f"{groups}; set group = N in [channels.{ch}]")
        try:
            sig = mdf.get(spec.column, group=spec.group) if spec.group is not None else \
                mdf.get(spec.column)
        except Exception as e:
            raise ReaderError(f"{p}: cannot read MDF channel {spec.column!r} (for {ch}): "
                              f"{type(e).__name__}: {e}") from None
        t = np.asarray(sig.timestamps)
        v = np.asarray(sig.samples)
        if v.dtype.kind not in "biuf" or v.ndim != 1:
            raise MappingError(f"{p}: MDF channel {spec.column!r} (for {ch}) is not a numeric "
                               f"signal (dtype {v.dtype}, shape {v.shape})")
        if t.shape != v.shape or t.size < 2:
            raise ReaderError(f"{p}: MDF channel {spec.column!r} (for {ch}) has {v.size} "
                              f"samples and {t.size} time stamps; needs at least 2 of each")
        _check_unit(p, ch, spec.column, spec.unit, getattr(sig, "unit", "") or "")
        streams[ch] = (t.astype(np.float64), v.astype(np.float64))
    return streams, notes


def _check_unit(p: Path, ch: str, column: str, declared: str, in_file: str) -> None:
    if not in_file.strip():
        return
    try:
        file_unit = canonical_unit(in_file)
    except UnitError:
        return  # a unit we do not know (e.g. "Nm", "counts"): the mapping decides
    if file_unit != canonical_unit(declared):
        raise UnitError(f"{p}: channel {ch}: the MDF file says column {column!r} is in "
                        f"{in_file!r} but the mapping declares {declared!r}; fix the mapping's "
                        "unit (or its scale) so that both agree")


__all__ = ["read_mdf"]
