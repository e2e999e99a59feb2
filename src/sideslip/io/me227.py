"""Reader for the Stanford ME227 (2021) MATLAB struct logs (``group*_2021-05-15_aa.mat``).

MATLAB v5 files with structs ``t_10ms``, ``OxTSData``, ``vehicleData``, ``calc``,
``params``. The table below says which field becomes which channel.

Choices, documented:
* ``ay_mps2`` is ``calc.ayCGFilt_mps2``, computed on the car in real time, because the raw
  ``OxTSData.ayCG_mps2`` is dominated by noise (sample-to-sample std ≈ 5 m/s², spikes to
  1.7 g at 13 m/s). Pass ``raw_ay=True`` for the raw channel.
* The log is at 100 Hz with dropped samples (gaps of 20-70 ms): the grid is made uniform and
  short dropouts are filled by linear interpolation; the notes say how many samples.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ReaderError
from ..signals.recording import Recording, RecordingMeta
from ..units import to_si
from .common import build_recordings

#: "struct.field" -> (channel, unit, sign)
COLUMNS: dict[str, tuple[str, str, float]] = {
    "OxTSData.axCG_mps2": ("ax_mps2", "m/s^2", 1.0),
    "calc.ayCGFilt_mps2": ("ay_mps2", "m/s^2", 1.0),
    "OxTSData.yawRate_radps": ("yaw_rate_radps", "rad/s", 1.0),
    "vehicleData.LFwheelSpeed_mps": ("wheel_speed_fl_mps", "m/s", 1.0),
    "vehicleData.RFwheelSpeed_mps": ("wheel_speed_fr_mps", "m/s", 1.0),
    "vehicleData.LRwheelSpeed_mps": ("wheel_speed_rl_mps", "m/s", 1.0),
    "vehicleData.RRwheelSpeed_mps": ("wheel_speed_rr_mps", "m/s", 1.0),
    "vehicleData.roadWheelAngle_rad": ("steer_angle_rad", "rad", 1.0),
    "OxTSData.vxCG_mps": ("vx_ref_mps", "m/s", 1.0),
    "OxTSData.vyCG_mps": ("vy_ref_mps", "m/s", 1.0),
    "OxTSData.sideSlip_rad": ("beta_ref_rad", "rad", 1.0),
}
RAW_AY = "OxTSData.ayCG_mps2"


def _loadmat(path: Path) -> dict[str, Any]:
    import scipy.io

    try:
        return scipy.io.loadmat(str(path), squeeze_me=True, struct_as_record=False)
    except (ValueError, TypeError, OSError, NotImplementedError, EOFError) as e:
        raise ReaderError(f"{path}: cannot read as a MATLAB file (empty, truncated, or v7.3/HDF5?)"
                          f": {e}") from None
    except Exception as e:  # scipy raises assorted errors on corrupt files
        raise ReaderError(f"{path}: cannot read as a MATLAB file: {type(e).__name__}: {e}") from None


def is_me227_mat(path: Path) -> bool:
    if path.suffix.lower() != ".mat" or not path.is_file():
        return False
    try:
        import scipy.io

        names = {n for n, _, _ in scipy.io.whosmat(str(path))}
    except Exception:
        return False
    return {"t_10ms", "OxTSData", "vehicleData"} <= names


def _field(m: dict[str, Any], dotted: str, path: Path) -> np.ndarray:
    obj: Any = m
    for part in dotted.split("."):
        try:
            obj = obj[part] if isinstance(obj, dict) else getattr(obj, part)
        except (KeyError, AttributeError):
            raise ReaderError(f"{path}: field {dotted} is missing (an ME227 log has it)") from None
    try:
        return np.atleast_1d(np.asarray(obj, dtype=np.float64))
    except (TypeError, ValueError):
        raise ReaderError(f"{path}: field {dotted} is not numeric ({type(obj).__name__})") \
            from None


def vehicle_params_from_mat(path: str | Path) -> dict[str, float]:
    """The ``params.vehicle`` struct of a log as a plain dict (to check the preset)."""
    m = _loadmat(Path(path))
    try:
        pv = m["params"].vehicle
    except (KeyError, AttributeError):
        raise ReaderError(f"{path}: no params.vehicle struct (an ME227 log has one)") from None
    return {f: getattr(pv, f) for f in pv._fieldnames}


def read_me227(path: str | Path, *, vehicle: str = "me227-2021", raw_ay: bool = False,
               interpolate_nan_s: float = 0.0) -> list[Recording]:
    """Read one ME227 .mat log into recordings (usually one; more if it has long gaps)."""
    p = Path(path)
    m = _loadmat(p)
    if "t_10ms" not in m:
        raise ReaderError(f"{p}: no t_10ms: not an ME227 log")
    t = _field(m, "t_10ms", p)
    chans: dict[str, np.ndarray] = {}
    cols = dict(COLUMNS)
    if raw_ay:
        cols.pop("calc.ayCGFilt_mps2")
        cols[RAW_AY] = ("ay_mps2", "m/s^2", 1.0)
    for field, (ch, unit, sign) in cols.items():
        v = _field(m, field, p)
        if v.size != t.size:
            raise ReaderError(f"{p}: {field} has {v.size} samples, t_10ms {t.size}")
        chans[ch] = sign * to_si(v, unit)
    note = ("ay_mps2 from OxTSData.ayCG_mps2 (raw)" if raw_ay else
            "ay_mps2 from calc.ayCGFilt_mps2 (filtered on the car; the raw OxTS ay is noisy)")
    meta = RecordingMeta(name=p.stem, source=str(p), vehicle=vehicle, notes=(note,))
    return build_recordings(t, chans, meta, interpolate_nan_s=interpolate_nan_s)
