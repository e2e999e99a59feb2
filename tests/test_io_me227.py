"""The ME227 MATLAB struct reader, on small generated .mat files with the same struct layout.

The drive: a steady left turn (v = 8 m/s, R = 15 m: r = v/R, ay = v²/R, δ = L/R) logged at
100 Hz with a few dropped samples (20-50 ms gaps, as in the real logs), nested structs
``OxTSData``, ``vehicleData``, ``calc`` and ``params.vehicle`` written with scipy.io.savemat.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.io

import sideslip.io as sio
from sideslip.errors import ReaderError, SideslipError
from sideslip.io.me227 import is_me227_mat, read_me227, vehicle_params_from_mat
from sideslip.vehicle.presets import ME227_2021

V_MPS, RADIUS_M = 8.0, 15.0
PARAMS = {"m": 1776.2, "a": 1.194, "b": 1.437, "L": 2.631, "Izz": 3587.0, "hcg": 0.55,
          "trackFront": 1.54, "trackRear": 1.52, "Cf": 127130.0, "Cr": 171260.0, "muF": 1.03,
          "Re": 0.318, "steerRatioMod": 12.33, "tireModel": "Bridgestone Potenza S001"}


def make_mat(path: Path, n: int = 1500, drop: tuple[int, ...] = (400, 401, 700, 900, 901, 902, 903),
             seed: int = 1) -> dict[str, np.ndarray]:
    """Write an ME227-style log; return the SI truth on the full 100 Hz grid."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 100.0
    s = np.clip((t - 3.0) / 2.0, 0.0, 1.0)
    s = s * s * (3 - 2 * s)
    L, lr, half = ME227_2021.wheelbase_m, ME227_2021.lr_m, ME227_2021.track_rear_m / 2
    r = V_MPS / RADIUS_M * s
    ay = V_MPS * r
    delta = L / RADIUS_M * s
    beta = np.arctan(lr * np.tan(delta) / L)
    truth = {"t": t, "ay": ay, "r": r, "delta": delta, "beta": beta,
             "wl": V_MPS - r * half, "wr": V_MPS + r * half}
    keep = np.setdiff1d(np.arange(n), drop)
    k = {name: v[keep] for name, v in truth.items()}
    data = {
        "t_10ms": k["t"],
        "OxTSData": {"axCG_mps2": np.zeros(keep.size), "ayCG_mps2":
                     k["ay"] + 3.0 * rng.standard_normal(keep.size),  # raw: noisy
                     "yawRate_radps": k["r"], "vxCG_mps": V_MPS * np.cos(k["beta"]),
                     "vyCG_mps": V_MPS * np.sin(k["beta"]), "sideSlip_rad": k["beta"],
                     "rollAngle_rad": np.zeros(keep.size)},
        "vehicleData": {"LFwheelSpeed_mps": k["wl"], "RFwheelSpeed_mps": k["wr"],
                        "LRwheelSpeed_mps": k["wl"], "RRwheelSpeed_mps": k["wr"],
                        "roadWheelAngle_rad": k["delta"],
                        "pinionAngle_rad": k["delta"] * ME227_2021.steering_ratio},
        "calc": {"axCGFilt_mps2": np.zeros(keep.size), "ayCGFilt_mps2": k["ay"]},
        "params": {"vehicle": PARAMS},
        "info": {"group": 1.0},
    }
    scipy.io.savemat(path, data)
    return truth


def test_reads_channels_four_wheel_speeds_and_fills_dropouts(tmp_path: Path) -> None:
    truth = make_mat(tmp_path / "group1controller_2021-05-15_aa.mat")
    recs = read_me227(tmp_path / "group1controller_2021-05-15_aa.mat")
    assert len(recs) == 1
    rec = recs[0]
    assert rec.has_wheel_speeds and rec.meta.vehicle == "me227-2021"
    assert rec.meta.rate_hz == 100.0
    assert len(rec) == truth["t"].size  # uniform grid, the 7 dropped samples filled
    assert any("filled 7 missing sample(s) in 3 short gap(s)" in n for n in rec.meta.notes)
    # steady-state signals: the filled samples equal the truth
    for ch, key in [("ay_mps2", "ay"), ("yaw_rate_radps", "r"), ("steer_angle_rad", "delta"),
                    ("wheel_speed_rl_mps", "wl"), ("wheel_speed_rr_mps", "wr"),
                    ("beta_ref_rad", "beta")]:
        np.testing.assert_allclose(rec[ch][1000:], truth[key][1000:], rtol=1e-9, err_msg=ch)
    assert rec["ay_mps2"].max() == pytest.approx(V_MPS**2 / RADIUS_M, rel=1e-9)


def test_raw_ay_option(tmp_path: Path) -> None:
    truth = make_mat(tmp_path / "a.mat")
    filtered = read_me227(tmp_path / "a.mat")[0]["ay_mps2"]
    raw = read_me227(tmp_path / "a.mat", raw_ay=True)[0]["ay_mps2"]
    assert np.std(filtered - truth["ay"]) < 1e-5  # only the interpolated dropouts differ
    assert np.std(raw - truth["ay"]) == pytest.approx(3.0, rel=0.15)


def test_vehicle_params_from_mat(tmp_path: Path) -> None:
    make_mat(tmp_path / "a.mat")
    pv = vehicle_params_from_mat(tmp_path / "a.mat")
    assert pv["m"] == pytest.approx(1776.2) and pv["a"] == pytest.approx(1.194)
    assert pv["tireModel"] == "Bridgestone Potenza S001"


def test_vehicle_params_missing(tmp_path: Path) -> None:
    scipy.io.savemat(tmp_path / "n.mat", {"t_10ms": np.arange(3.0), "params": {"road": 1.0}})
    with pytest.raises(ReaderError, match=r"n\.mat: no params\.vehicle struct"):
        vehicle_params_from_mat(tmp_path / "n.mat")
    scipy.io.savemat(tmp_path / "m.mat", {"t_10ms": np.arange(3.0)})
    with pytest.raises(ReaderError, match="no params.vehicle"):
        vehicle_params_from_mat(tmp_path / "m.mat")


def test_dispatcher_file_and_folder(tmp_path: Path) -> None:
    make_mat(tmp_path / "group1controller_2021-05-15_aa.mat")
    make_mat(tmp_path / "group2lookahead_2021-05-15_aa.mat", seed=2)
    assert is_me227_mat(tmp_path / "group1controller_2021-05-15_aa.mat")
    assert sio.detect_format(tmp_path / "group1controller_2021-05-15_aa.mat") == "me227"
    recs = sio.read(tmp_path)
    assert [r.meta.name for r in recs] == ["group1controller_2021-05-15_aa",
                                           "group2lookahead_2021-05-15_aa"]
    assert all(r.has_wheel_speeds for r in recs)


def test_long_gap_splits_into_segments(tmp_path: Path) -> None:
    make_mat(tmp_path / "a.mat", drop=tuple(range(800, 850)))  # 0.5 s without data
    recs = read_me227(tmp_path / "a.mat")
    assert len(recs) == 2
    assert recs[0].t_s[-1] == pytest.approx(7.99) and recs[1].t_s[0] == pytest.approx(8.5)
    assert recs[1].meta.segment == 1


def test_missing_field(tmp_path: Path) -> None:
    make_mat(tmp_path / "a.mat")
    m = scipy.io.loadmat(tmp_path / "a.mat", simplify_cells=True)
    m = {k: v for k, v in m.items() if not k.startswith("__")}
    del m["vehicleData"]["RRwheelSpeed_mps"]
    scipy.io.savemat(tmp_path / "b.mat", m)
    with pytest.raises(ReaderError, match=r"b\.mat: field vehicleData\.RRwheelSpeed_mps is "
                                          r"missing"):
        read_me227(tmp_path / "b.mat")


def test_field_not_numeric(tmp_path: Path) -> None:
    make_mat(tmp_path / "a.mat")
    m = scipy.io.loadmat(tmp_path / "a.mat", simplify_cells=True)
    m = {k: v for k, v in m.items() if not k.startswith("__")}
    m["OxTSData"]["sideSlip_rad"] = "not logged"
    scipy.io.savemat(tmp_path / "b.mat", m)
    with pytest.raises(ReaderError, match=r"field OxTSData\.sideSlip_rad is not numeric"):
        read_me227(tmp_path / "b.mat")


def test_field_length_mismatch(tmp_path: Path) -> None:
    make_mat(tmp_path / "a.mat")
    m = scipy.io.loadmat(tmp_path / "a.mat", simplify_cells=True)
    m = {k: v for k, v in m.items() if not k.startswith("__")}
    m["OxTSData"]["yawRate_radps"] = m["OxTSData"]["yawRate_radps"][:-10]
    scipy.io.savemat(tmp_path / "b.mat", m)
    with pytest.raises(ReaderError, match=r"OxTSData\.yawRate_radps has \d+ samples, t_10ms"):
        read_me227(tmp_path / "b.mat")


@pytest.mark.parametrize("fraction", [0.0, 0.01, 0.5, 0.99])
def test_truncated_mat_raises_only_package_errors(tmp_path: Path, fraction: float) -> None:
    make_mat(tmp_path / "a.mat")
    data = (tmp_path / "a.mat").read_bytes()
    (tmp_path / "cut.mat").write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(SideslipError):
        read_me227(tmp_path / "cut.mat")
    with pytest.raises(SideslipError):
        sio.read(tmp_path / "cut.mat")


def test_garbage_mat(tmp_path: Path) -> None:
    p = tmp_path / "g.mat"
    p.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    assert not is_me227_mat(p)
    with pytest.raises(ReaderError, match="cannot read as a MATLAB file"):
        read_me227(p)
