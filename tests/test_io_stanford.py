"""The one-signal-per-text-file reader, on a generated folder shaped like stanford-250lm.

The folder holds a steady left turn of a race car (v = 20 m/s, R = 60 m: r = v/R, ay = v²/R,
δ = L/R, β = atan(lr·tanδ/L)), every file of the real export, and its trap: yawRateFilt.txt
is in deg/s while every other file is SI.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import sideslip.io as sio
from sideslip.errors import NonFiniteError, ReaderError, SideslipError
from sideslip.io.stanford import read_stanford
from sideslip.vehicle.presets import REVS_250LM

V_MPS, RADIUS_M, RATE_HZ, N = 20.0, 60.0, 100.0, 1500


def make_folder(d: Path, n: int = N) -> dict[str, np.ndarray]:
    """Write the export into ``d``; return the SI truth by file name."""
    d.mkdir(parents=True, exist_ok=True)
    t = np.arange(n) / RATE_HZ
    s = np.clip((t - 3.0) / 2.0, 0.0, 1.0)
    s = s * s * (3 - 2 * s)
    L, lr = REVS_250LM.wheelbase_m, REVS_250LM.lr_m
    r = V_MPS / RADIUS_M * s
    delta = L / RADIUS_M * s
    beta = np.arctan(lr * np.tan(delta) / L)
    files = {
        "t.txt": t,
        "axCG.txt": 0.1 * np.sin(t), "axCGFilt.txt": 0.1 * np.sin(t),
        "ayCG.txt": V_MPS * r, "ayCGFilt.txt": V_MPS * r,
        "yawRate.txt": r, "yawRateFilt.txt": np.degrees(r),  # the deg/s trap
        "yawAngAcc.txt": np.gradient(r, t), "yawAngAccFilt.txt": np.gradient(r, t),
        "delta.txt": delta, "deltaFL.txt": delta * 1.02, "deltaFR.txt": delta * 0.98,
        "vx.txt": V_MPS * np.cos(beta), "vy.txt": V_MPS * np.sin(beta),
        "beta_true.txt": beta,
    }
    for name, v in files.items():
        np.savetxt(d / name, v, fmt="%.17g")
    (d / "LICENSE").write_text("MIT\n")
    return files


def test_reads_si_channels_and_ignores_deg_per_s_file(tmp_path: Path) -> None:
    truth = make_folder(tmp_path / "run")
    recs = read_stanford(tmp_path / "run")
    assert len(recs) == 1
    rec = recs[0]
    assert rec.meta.rate_hz == 100.0 and len(rec) == N
    assert rec.meta.vehicle == "revs-250lm"
    # the yaw rate is the rad/s file, not the deg/s "Filt" one (57.3× larger)
    # (allclose, not equal: the grid t0 + k/100 differs from t.txt in the last bit)
    np.testing.assert_allclose(rec["yaw_rate_radps"], truth["yawRate.txt"], rtol=1e-12)
    assert rec["yaw_rate_radps"].max() == pytest.approx(V_MPS / RADIUS_M)
    for ch, f in [("ax_mps2", "axCG.txt"), ("ay_mps2", "ayCG.txt"),
                  ("steer_angle_rad", "delta.txt"), ("vx_ref_mps", "vx.txt"),
                  ("vy_ref_mps", "vy.txt"), ("beta_ref_rad", "beta_true.txt")]:
        np.testing.assert_allclose(rec[ch], truth[f], rtol=1e-12, atol=1e-15, err_msg=ch)
    # no wheel speeds in this export: speed from the INS vx, and the metadata says so
    np.testing.assert_allclose(rec["speed_mps"], truth["vx.txt"], rtol=1e-12)
    assert rec.meta.speed_source == "reference vx (INS)"
    assert not any(n.startswith("files not used") for n in rec.meta.notes)


def test_dispatcher_recognises_the_folder(tmp_path: Path) -> None:
    make_folder(tmp_path / "run")
    assert sio.detect_format(tmp_path / "run") == "stanford"
    rec = sio.load(tmp_path / "run")[0]
    assert rec.meta.rate_hz == 50.0 and len(rec) == N // 2


def test_unknown_file_is_reported(tmp_path: Path) -> None:
    make_folder(tmp_path / "run")
    np.savetxt(tmp_path / "run" / "rollRate.txt", np.zeros(N))
    rec = read_stanford(tmp_path / "run")[0]
    assert "files not used (unknown): rollRate.txt" in rec.meta.notes


def test_truncated_signal_file(tmp_path: Path) -> None:
    make_folder(tmp_path / "run")
    p = tmp_path / "run" / "ayCG.txt"
    p.write_text("\n".join(p.read_text().splitlines()[:900]) + "\n")
    with pytest.raises(ReaderError, match=r"ayCG\.txt: 900 values but t\.txt has 1500"):
        read_stanford(tmp_path / "run")


def test_text_in_signal_file(tmp_path: Path) -> None:
    make_folder(tmp_path / "run")
    p = tmp_path / "run" / "delta.txt"
    lines = p.read_text().splitlines()
    lines[10] = "0.1 0.2"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(ReaderError, match=r"delta\.txt"):
        read_stanford(tmp_path / "run")


def test_nan_run_names_channel(tmp_path: Path) -> None:
    make_folder(tmp_path / "run")
    p = tmp_path / "run" / "yawRate.txt"
    lines = p.read_text().splitlines()
    lines[500:503] = ["nan"] * 3
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(NonFiniteError, match=r"yaw_rate_radps has 3 NaN/inf.*t=5\.000-5\.020 s"):
        read_stanford(tmp_path / "run")


@pytest.mark.parametrize("content", [b"", b"\x00\xff\xfe\x81garbage\x00" * 50, b"t\n"])
@pytest.mark.parametrize("which", ["t.txt", "beta_true.txt"])
def test_bad_file_raises_only_package_errors(tmp_path: Path, content: bytes, which: str) -> None:
    make_folder(tmp_path / "run", n=300)
    (tmp_path / "run" / which).write_bytes(content)
    with pytest.raises(SideslipError):
        read_stanford(tmp_path / "run")


def test_empty_signal_file_says_so(tmp_path: Path) -> None:
    make_folder(tmp_path / "run", n=300)
    (tmp_path / "run" / "ayCG.txt").write_text("")
    with pytest.raises(ReaderError, match=r"ayCG\.txt: the file holds no values"):
        read_stanford(tmp_path / "run")


def test_decreasing_time(tmp_path: Path) -> None:
    make_folder(tmp_path / "run", n=300)
    t = np.arange(300) / RATE_HZ
    t[150] = t[148]
    np.savetxt(tmp_path / "run" / "t.txt", t, fmt="%.17g")
    with pytest.raises(SideslipError, match=r"not strictly increasing"):
        read_stanford(tmp_path / "run")
