"""Readers: one module per format, each a table column -> channel / unit / sign / scale; and
the writer of the estimate file.

:func:`read` recognises the format and returns validated recordings at the log's native rate
(``meta.rate_hz`` says which); :func:`load` does the same and resamples to the observers' rate
(:data:`~sideslip.signals.schema.OBSERVER_RATE_HZ`, 50 Hz like the paper).
:func:`sideslip.signals.validation.check_rate` refuses a recording at another rate where an
observer needs that rate, naming the fix.

=====================================  ==========================================
source                                 module
=====================================  ==========================================
folder of one-signal text files        :mod:`sideslip.io.stanford`
ME227 MATLAB struct logs (.mat)        :mod:`sideslip.io.me227`
CSV / Parquet / flat .mat + mapping    :mod:`sideslip.io.tabular` (:mod:`.mapping`)
MDF4 + mapping                         :mod:`sideslip.io.mdf`
CAN log (candump, ASC, BLF) + DBC      :mod:`sideslip.io.canlog` (decode: :mod:`.dbc`)
live CAN bus (python-can) + DBC        :mod:`sideslip.io.live` (decode: :mod:`.dbc`)
ROS 2 bag (MCAP, rosbag2 SQLite)       :mod:`sideslip.io.rosbag`
canonical Parquet (ours)               :mod:`sideslip.io.canonical`
per-sample estimates (written, read)   :mod:`sideslip.io.estimates`
=====================================  ==========================================
"""

from __future__ import annotations

from pathlib import Path

from ..errors import ReaderError
from ..signals.calibration import apply_steer_offset
from ..signals.recording import Recording
from ..signals.resample import resample_recording
from ..signals.schema import OBSERVER_RATE_HZ
from ..vehicle.presets import get_vehicle
from .canonical import is_canonical, read_canonical, write_canonical
from .me227 import is_me227_mat, read_me227
from .rosbag import is_rosbag2_dir
from .stanford import is_stanford_dir, read_stanford

MAPPED_SUFFIXES = (".csv", ".parquet", ".pq", ".mat", ".mf4", ".mdf", ".dat", ".log", ".asc",
                   ".blf", ".mcap", ".db3")


def detect_format(path: str | Path) -> str:
    """``stanford``, ``me227``, ``canonical``, ``mapped`` (a rosbag2 bag folder too) or
    ``folder`` (raises if unknown)."""
    p = Path(path)
    if not p.exists():
        raise ReaderError(f"{p}: no such file or folder")
    if p.is_dir():
        if is_rosbag2_dir(p):
            return "mapped"
        return "stanford" if is_stanford_dir(p) else "folder"
    if is_canonical(p):
        return "canonical"
    if is_me227_mat(p):
        return "me227"
    if p.suffix.lower() in MAPPED_SUFFIXES:
        return "mapped"
    raise ReaderError(f"{p}: unknown log format {p.suffix!r}; supported: a folder of one-signal "
                      ".txt files, ME227 .mat, canonical .parquet, or CSV/Parquet/.mat/MDF4 or a "
                      "CAN log (.log, .asc, .blf) or a ROS 2 bag (.mcap, rosbag2 folder) with a "
                      "mapping file (--mapping)")


def read(path: str | Path, *, mapping: str | Path | None = None, vehicle: str | None = None,
         interpolate_nan_s: float = 0.0, calibrate: bool = True) -> list[Recording]:
    """Read a log file or a folder of logs into validated recordings at their native rate.

    ``meta.rate_hz`` of each recording is that rate. The observers run at
    :data:`OBSERVER_RATE_HZ`: use :func:`load` (or :func:`sideslip.signals.resample_recording`)
    to hand them a recording (:func:`sideslip.signals.check_rate` says so). ``mapping`` is a TOML
    mapping file for CSV, Parquet, flat MATLAB and MDF4 logs. ``vehicle`` (a preset name or a
    vehicle TOML file) overrides the vehicle the recordings' metadata name: its name, and its
    parameters where they are not a preset's (:meth:`RecordingMeta.with_vehicle`).

    With ``calibrate`` (the default) each recording gets the calibration its vehicle carries
    (``vehicle``, else the vehicle file or preset the log or mapping names), applied here once
    (:func:`~sideslip.signals.calibration.apply_steer_offset`): ``steer_angle_rad`` is the
    logged angle minus the vehicle's ``steer_offset_rad`` (the one ``sideslip identify``
    writes), which is what every observer, exported ONNX file and streaming step expects.
    ``calibrate=False`` gives the angle as logged (what ``identify`` estimates the offset
    from).
    """
    recs = _read(path, mapping, vehicle, interpolate_nan_s)
    return calibrated(recs) if calibrate else recs


def calibrated(recordings: list[Recording]) -> list[Recording]:
    """Each recording with its own vehicle's steering zero offset subtracted (once: a recording
    already corrected by it is returned unchanged); a recording that names no known vehicle is
    returned as read."""
    out = []
    for r in recordings:
        params = r.meta.vehicle_parameters()
        out.append(r if params is None else apply_steer_offset(r, params))
    return out


def _read(path: str | Path, mapping: str | Path | None, vehicle: str | None,
          interpolate_nan_s: float) -> list[Recording]:
    """:func:`read` without the calibration."""
    p = Path(path)
    fmt = detect_format(p)
    recs: list[Recording]
    if mapping is not None and fmt in ("mapped", "me227", "canonical"):
        fmt = "mapped"
    if fmt == "stanford":
        recs = read_stanford(p, interpolate_nan_s=interpolate_nan_s)
    elif fmt == "me227":
        recs = read_me227(p, interpolate_nan_s=interpolate_nan_s)
    elif fmt == "canonical":
        recs = [read_canonical(p)]
    elif fmt == "mapped":
        if mapping is None:
            raise ReaderError(f"{p}: a {p.suffix} log needs a mapping file (--mapping FILE.toml) "
                              "that says which column is which channel, in which unit; see "
                              "docs/logs.md, 'Bring your own log'")
        from .tabular import read_mapped

        recs = read_mapped(p, mapping, interpolate_nan_s=interpolate_nan_s)
    else:  # folder of logs
        entries = log_paths(p)
        if not entries:
            raise ReaderError(f"{p}: the folder holds no readable log" + _subfolder_hint(p))
        recs = []
        for f in entries:
            recs.extend(_read(f, mapping, vehicle, interpolate_nan_s))
        return recs
    if vehicle is not None:
        params = get_vehicle(vehicle)
        recs = [Recording(r.t_s, r.channels, r.meta.with_vehicle(params)) for r in recs]
    return recs


def log_paths(folder: Path) -> list[Path]:
    """What :func:`read` reads of a folder of logs, each one drive: its log files (a mapped
    suffix, or canonical Parquet; hidden files skipped), then its subfolders of one-signal
    text files (the Stanford layout) and rosbag2 bag folders, each sorted by name."""
    files = sorted(f for f in folder.iterdir() if f.is_file() and not f.name.startswith("."))
    logs = [f for f in files if f.suffix.lower() in MAPPED_SUFFIXES or is_canonical(f)]
    return [*logs, *sorted(d for d in folder.iterdir()
                           if d.is_dir() and (is_stanford_dir(d) or is_rosbag2_dir(d)))]


def _subfolder_hint(folder: Path) -> str:
    """``; its subfolder(s) X hold logs: pass one`` where subfolders of ``folder`` hold
    readable logs (as ``sideslip simulate --out`` writes them), else ""."""
    found = []
    for d in sorted(x for x in folder.iterdir() if x.is_dir() and not x.name.startswith(".")):
        if any(f.is_file() and (f.suffix.lower() in MAPPED_SUFFIXES or is_canonical(f))
               for f in d.iterdir()):
            found.append(str(d))
    if not found:
        return ""
    return (f"; the logs are in its subfolder{'s' if len(found) > 1 else ''} "
            f"{', '.join(found[:5])}{' …' if len(found) > 5 else ''}: pass "
            f"{'one of them' if len(found) > 1 else 'it'} instead")


def load(path: str | Path, *, rate_hz: float = OBSERVER_RATE_HZ, mapping: str | Path | None = None,
         vehicle: str | None = None, interpolate_nan_s: float = 0.0,
         calibrate: bool = True) -> list[Recording]:
    """:func:`read`, then resample every recording to ``rate_hz`` (anti-aliased); the
    calibration (``calibrate``, as :func:`read`) is applied after resampling."""
    recs = [resample_recording(r, rate_hz) for r in
            _read(path, mapping, vehicle, interpolate_nan_s)]
    return calibrated(recs) if calibrate else recs


__all__ = ["OBSERVER_RATE_HZ", "calibrated", "detect_format", "load", "log_paths", "read", "read_canonical",
           "read_me227", "read_stanford", "write_canonical"]
