"""Reader for the one-signal-per-text-file logs of MBDS/sideslip-angle-vehicle-estimation.

Each ``<signal>.txt`` holds one value per line on a common time base ``t.txt``. Which file
becomes which channel, in which unit, is the table below; anything else in the folder is
listed in the notes, not silently used.

In-car channels use the *raw* accelerations and yaw rate (the ``Filt`` files are filtered
offline, and offline filters may look ahead in time). There are no wheel speeds in this
export: ``speed_mps`` is the INS longitudinal velocity ``vx`` — a reference-sensor quantity,
recorded in the metadata as ``speed_source``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ..errors import ReaderError
from ..signals.recording import Recording, RecordingMeta
from ..units import to_si
from .common import build_recordings

#: file -> (channel, unit in the file, sign)
COLUMNS: dict[str, tuple[str, str, float]] = {
    "axCG.txt": ("ax_mps2", "m/s^2", 1.0),
    "ayCG.txt": ("ay_mps2", "m/s^2", 1.0),
    "yawRate.txt": ("yaw_rate_radps", "rad/s", 1.0),
    "delta.txt": ("steer_angle_rad", "rad", 1.0),
    "vx.txt": ("vx_ref_mps", "m/s", 1.0),
    "vy.txt": ("vy_ref_mps", "m/s", 1.0),
    "beta_true.txt": ("beta_ref_rad", "rad", 1.0),
}
#: Files known and deliberately not used (with the reason).
IGNORED: dict[str, str] = {
    "axCGFilt.txt": "offline-filtered duplicate of axCG",
    "ayCGFilt.txt": "offline-filtered duplicate of ayCG",
    "yawRateFilt.txt": "offline-filtered duplicate of yawRate, in deg/s (not rad/s)",
    "yawAngAcc.txt": "yaw acceleration, not an observer input",
    "yawAngAccFilt.txt": "yaw acceleration, not an observer input",
    "deltaFL.txt": "per-wheel steering angle (delta is their mean)",
    "deltaFR.txt": "per-wheel steering angle (delta is their mean)",
    "LICENSE": "licence text",
}


def is_stanford_dir(path: Path) -> bool:
    return path.is_dir() and (path / "t.txt").is_file() and (path / "beta_true.txt").is_file()


def _load_column(p: Path) -> np.ndarray:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", UserWarning)  # numpy warns on an empty file
            v = np.loadtxt(p, dtype=np.float64, ndmin=1)
    except UserWarning:
        raise ReaderError(f"{p}: the file holds no values (empty?)") from None
    except ValueError as e:
        raise ReaderError(f"{p}: not one number per line: {e}") from None
    if v.ndim != 1:
        raise ReaderError(f"{p}: expected one value per line, got shape {v.shape}")
    return v


def read_stanford(path: str | Path, *, vehicle: str = "revs-250lm",
                  interpolate_nan_s: float = 0.0) -> list[Recording]:
    """Read a folder of one-signal text files (``t.txt`` + signals) into recordings."""
    d = Path(path)
    if not is_stanford_dir(d):
        raise ReaderError(f"{d}: not a folder of one-signal text files (needs t.txt and "
                          "beta_true.txt)")
    t = _load_column(d / "t.txt")
    chans: dict[str, np.ndarray] = {}
    for fname, (ch, unit, sign) in COLUMNS.items():
        p = d / fname
        if not p.is_file():
            continue
        v = _load_column(p)
        if v.size != t.size:
            raise ReaderError(f"{p}: {v.size} values but t.txt has {t.size} (truncated file?)")
        chans[ch] = sign * to_si(v, unit)
    notes = []
    if "vx_ref_mps" in chans:
        chans["speed_mps"] = chans["vx_ref_mps"].copy()
        notes.append("speed_mps is the INS vx (reference sensor): this export has no wheel "
                     "speeds")
    unknown = sorted(p.name for p in d.iterdir()
                     if p.name not in COLUMNS and p.name not in IGNORED and p.name != "t.txt")
    if unknown:
        notes.append(f"files not used (unknown): {', '.join(unknown)}")
    meta = RecordingMeta(name=d.name, source=str(d), vehicle=vehicle,
                         speed_source="reference vx (INS)" if "speed_mps" in chans else "",
                         notes=tuple(notes))
    return build_recordings(t, chans, meta, interpolate_nan_s=interpolate_nan_s)
