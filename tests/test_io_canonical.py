"""Canonical Parquet: an exact round trip of time base, channels and metadata; loud on the rest."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import sideslip.io as sio
from sideslip.errors import ReaderError, SideslipError, TimeBaseError
from sideslip.io.canonical import is_canonical, read_canonical, write_canonical
from sideslip.signals import OBSERVER_RATE_HZ, check_rate
from sideslip.signals.recording import Recording, RecordingMeta


def recording(n: int = 400, mu: float = 0.8) -> Recording:
    t = 12.5 + np.arange(n) / 100.0
    rng = np.random.default_rng(0)
    chans = {
        "ax_mps2": rng.standard_normal(n), "ay_mps2": 3.0 + rng.standard_normal(n),
        "yaw_rate_radps": 0.2 + 0.01 * rng.standard_normal(n),
        "steer_angle_rad": np.full(n, 0.05), "speed_mps": np.full(n, 15.0),
        "beta_ref_rad": 1e-3 * rng.standard_normal(n),
    }
    meta = RecordingMeta(name="drive#2", source="/data/drive.csv", vehicle="stadtpilot-a6",
                         rate_hz=100.0, scenario="iso4138-circle", mu=mu, segment=2,
                         speed_source="ESC vehicle speed",
                         notes=("filled 3 missing sample(s) (≤ 100 ms)", "β in rad"),
                         extra=(("driver", "A"), ("weather", "dry")))
    return Recording(t, chans, meta)


@pytest.mark.parametrize("mu", [0.8, float("nan")])
def test_round_trip_is_exact(tmp_path: Path, mu: float) -> None:
    rec = recording(mu=mu)
    p = write_canonical(rec, tmp_path / "sub" / "r.parquet")
    assert is_canonical(p)
    back = read_canonical(p)
    assert back.equals(rec)
    assert back.meta.notes == rec.meta.notes and back.meta.extra == rec.meta.extra
    assert back.names == rec.names
    for n in rec.names:
        assert back[n].tobytes() == rec[n].tobytes()  # bit for bit
    # and through the dispatcher, alone and as a folder
    assert sio.read(p)[0].equals(rec)
    assert sio.detect_format(p) == "canonical"


def test_read_keeps_the_native_rate_and_the_observers_rate_check_names_the_fix(
        tmp_path: Path) -> None:
    p = write_canonical(recording(), tmp_path / "r.parquet")
    native = sio.read(p)[0]
    assert native.meta.rate_hz == 100.0 and len(native) == 400
    with pytest.raises(TimeBaseError) as e:
        check_rate(native)
    msg = str(e.value)
    assert "drive#2" in msg and "100 Hz" in msg and f"{OBSERVER_RATE_HZ:g} Hz" in msg
    assert "sideslip.io.load(path, rate_hz=50)" in msg and "resample_recording(" in msg
    loaded = sio.load(p)[0]
    assert loaded.meta.rate_hz == OBSERVER_RATE_HZ == 50.0 and len(loaded) == 200
    check_rate(loaded)  # passes


def test_folder_of_canonical_files(tmp_path: Path) -> None:
    a, b = recording(), recording(n=200)
    write_canonical(a, tmp_path / "a.parquet")
    write_canonical(b, tmp_path / "b.parquet")
    recs = sio.read(tmp_path)
    assert len(recs) == 2 and recs[0].equals(a) and recs[1].equals(b)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(values=arrays(np.float64, st.integers(2, 60),
                     elements=st.floats(allow_nan=True, allow_infinity=True, width=64)))
def test_round_trip_any_floats(tmp_path: Path, values: np.ndarray) -> None:
    """Whatever float64 a channel holds (NaN, ±inf, subnormals, -0.0) comes back bit for bit."""
    t = np.arange(values.size) * 0.02
    rec = Recording(t, {"ay_mps2": values}, RecordingMeta(name="h", rate_hz=50.0))
    back = read_canonical(write_canonical(rec, tmp_path / "h.parquet"))
    assert back["ay_mps2"].tobytes() == values.tobytes()
    assert back.equals(rec)


def test_plain_parquet_is_not_canonical(tmp_path: Path) -> None:
    p = tmp_path / "plain.parquet"
    pq.write_table(pa.table({"t_s": [0.0, 0.1], "ay_mps2": [0.0, 1.0]}), p)
    assert not is_canonical(p)
    with pytest.raises(ReaderError, match="not a sideslip canonical recording.*mapping"):
        read_canonical(p)
    with pytest.raises(ReaderError, match="mapping"):
        sio.read(p)  # a plain Parquet needs a mapping file


def _with_metadata(tmp_path: Path, cols: dict, meta: dict[bytes, bytes]) -> Path:
    table = pa.table({k: pa.array(v, type=pa.float64()) for k, v in cols.items()})
    p = tmp_path / "x.parquet"
    pq.write_table(table.replace_schema_metadata(meta), p)
    return p


def test_unknown_column_and_missing_time(tmp_path: Path) -> None:
    md = {b"sideslip.format": b"sideslip-recording-1",
          b"sideslip.meta": json.dumps(RecordingMeta().to_dict() | {"mu": None}).encode()}
    p = _with_metadata(tmp_path, {"t_s": [0.0, 0.02], "lat_acc": [1.0, 2.0]}, md)
    with pytest.raises(ReaderError, match=r"unknown columns \['lat_acc'\]"):
        read_canonical(p)
    p = _with_metadata(tmp_path, {"ay_mps2": [1.0, 2.0]}, md)
    with pytest.raises(ReaderError, match="no t_s column"):
        read_canonical(p)


def test_tampered_metadata(tmp_path: Path) -> None:
    p = _with_metadata(tmp_path, {"t_s": [0.0, 0.02]},
                       {b"sideslip.format": b"sideslip-recording-1", b"sideslip.meta": b"{not json"})
    with pytest.raises(ReaderError, match="recording metadata unreadable"):
        read_canonical(p)


def test_metadata_of_the_wrong_shape(tmp_path: Path) -> None:
    p = _with_metadata(tmp_path, {"t_s": [0.0, 0.02]},
                       {b"sideslip.format": b"sideslip-recording-1", b"sideslip.meta": b"[1, 2]"})
    with pytest.raises(ReaderError, match="recording metadata unreadable"):
        read_canonical(p)


def test_text_column_in_canonical_file(tmp_path: Path) -> None:
    md = {b"sideslip.format": b"sideslip-recording-1",
          b"sideslip.meta": json.dumps(RecordingMeta().to_dict() | {"mu": None}).encode()}
    table = pa.table({"t_s": pa.array([0.0, 0.02]), "ay_mps2": pa.array(["a", "b"])})
    p = tmp_path / "s.parquet"
    pq.write_table(table.replace_schema_metadata(md), p)
    with pytest.raises(ReaderError, match="not float64"):
        read_canonical(p)


def test_decreasing_time_in_canonical_file(tmp_path: Path) -> None:
    md = {b"sideslip.format": b"sideslip-recording-1",
          b"sideslip.meta": json.dumps(RecordingMeta().to_dict() | {"mu": None}).encode()}
    p = _with_metadata(tmp_path, {"t_s": [0.0, 0.02, 0.01], "ay_mps2": [0.0, 0.0, 0.0]}, md)
    with pytest.raises(SideslipError, match="decreasing timestamps"):
        read_canonical(p)


@pytest.mark.parametrize("fraction", [0.0, 0.1, 0.5, 0.9, 0.999])
def test_truncated_canonical_file(tmp_path: Path, fraction: float) -> None:
    p = write_canonical(recording(), tmp_path / "r.parquet")
    data = p.read_bytes()
    cut = tmp_path / "cut.parquet"
    cut.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(SideslipError):
        read_canonical(cut)
    with pytest.raises(SideslipError):
        sio.read(cut)


def test_garbage_canonical_file(tmp_path: Path) -> None:
    p = tmp_path / "g.parquet"
    p.write_bytes(b"PAR1" + np.random.default_rng(1).integers(0, 256, 3000, dtype=np.uint8)
                  .tobytes() + b"PAR1")
    assert not is_canonical(p)
    with pytest.raises(ReaderError, match="cannot read as Parquet"):
        read_canonical(p)
