"""Mapped readers (CSV, Parquet, flat .mat, MDF4) on small generated logs.

The fixture is a physically consistent drive: 4 s straight, a 2 s transition, then a steady
left turn of radius R at constant speed v: r = v/R, ay = v·r (steady state), road-wheel angle
δ = L/R (kinematic, low lateral acceleration), β = atan(lr·tanδ/L). Every "bad" log differs
from it by exactly one injected fault, so a test fails only if that fault is missed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import sideslip.io as sio
from sideslip.errors import (
    MappingError,
    NonFiniteError,
    ReaderError,
    SideslipError,
    TimeBaseError,
    UnitError,
)
from sideslip.io.mapping import ColumnMapping, ColumnSpec, TimeSpec
from sideslip.io.tabular import read_mapped
from sideslip.units import G_MPS2
from sideslip.vehicle.presets import STADTPILOT_A6

VEH = STADTPILOT_A6
V_MPS = 15.0
RADIUS_M = 50.0


def turn(rate_hz: float = 100.0, duration_s: float = 20.0) -> dict[str, np.ndarray]:
    """SI truth of the drive (see the module docstring)."""
    t = np.arange(int(round(duration_s * rate_hz))) / rate_hz
    s = np.clip((t - 4.0) / 2.0, 0.0, 1.0)
    s = s * s * (3.0 - 2.0 * s)  # smooth step into the turn
    r = V_MPS / RADIUS_M * s
    L = VEH.wheelbase_m
    delta = L / RADIUS_M * s
    half = VEH.track_rear_m / 2.0
    beta = np.arctan(VEH.lr_m * np.tan(delta) / L)
    return {
        "t_s": t,
        "ax_mps2": 0.05 * np.sin(0.5 * t),
        "ay_mps2": V_MPS * r,
        "yaw_rate_radps": r,
        "steer_angle_rad": delta,
        "speed_mps": np.full_like(t, V_MPS),
        "wheel_speed_fl_mps": V_MPS - r * half,
        "wheel_speed_fr_mps": V_MPS + r * half,
        "wheel_speed_rl_mps": V_MPS - r * half,
        "wheel_speed_rr_mps": V_MPS + r * half,
        "beta_ref_rad": beta,
    }


def raw_table(truth: dict[str, np.ndarray]) -> pd.DataFrame:
    """The drive as a logger would write it: g, deg/s, steering-wheel degrees, km/h."""
    return pd.DataFrame({
        "Time": truth["t_s"],
        "LongAcc": truth["ax_mps2"],
        "LatAcc": truth["ay_mps2"] / G_MPS2,
        "YawRate": np.degrees(truth["yaw_rate_radps"]),
        "SteeringWheelAngle": np.degrees(truth["steer_angle_rad"]) * VEH.steering_ratio,
        "VehSpd": truth["speed_mps"] * 3.6,
        "SideSlip": np.degrees(truth["beta_ref_rad"]),
    })


MAPPING_TOML = """
[log]
vehicle = "stadtpilot-a6"
time = { column = "Time", unit = "s" }

[channels.ax_mps2]
column = "LongAcc"
unit = "m/s^2"

[channels.ay_mps2]
column = "LatAcc"
unit = "g"

[channels.yaw_rate_radps]
column = "YawRate"
unit = "deg/s"

[channels.steer_angle_rad]
column = "SteeringWheelAngle"
unit = "deg"
steering_wheel = true

[channels.speed_mps]
column = "VehSpd"
unit = "km/h"
source = "ESC vehicle speed"

[channels.beta_ref_rad]
column = "SideSlip"
unit = "deg"
"""


def write_mapping(tmp_path: Path, text: str = MAPPING_TOML, name: str = "map.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def edit(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new)


def write_csv(tmp_path: Path, df: pd.DataFrame, name: str = "log.csv") -> Path:
    p = tmp_path / name
    df.to_csv(p, index=False)
    return p


def assert_matches_truth(rec, truth: dict[str, np.ndarray], names=None) -> None:
    for n in names or rec.names:
        np.testing.assert_allclose(rec[n], truth[n][: len(rec)], rtol=1e-9, atol=1e-12,
                                   err_msg=n)


# --------------------------------------------------------------------------- good logs
def test_csv_units_converted_to_si(tmp_path: Path) -> None:
    truth = turn()
    recs = read_mapped(write_csv(tmp_path, raw_table(truth)), write_mapping(tmp_path))
    assert len(recs) == 1
    rec = recs[0]
    assert rec.meta.rate_hz == 100.0 and len(rec) == truth["t_s"].size
    # g -> m/s², deg/s -> rad/s, km/h -> m/s, steering-wheel deg -> road-wheel rad via 15.8
    assert_matches_truth(rec, truth)
    assert rec["ay_mps2"].max() == pytest.approx(V_MPS**2 / RADIUS_M, rel=1e-9)
    assert rec["speed_mps"][0] == pytest.approx(15.0, rel=1e-12)
    assert rec["steer_angle_rad"].max() == pytest.approx(VEH.wheelbase_m / RADIUS_M, rel=1e-9)
    assert rec.meta.speed_source == "ESC vehicle speed"
    assert rec.meta.vehicle == "stadtpilot-a6"
    assert rec.meta.source == str(tmp_path / "log.csv")
    assert any("steering-wheel angle / 15.8" in n for n in rec.meta.notes)


def test_sign_flip_and_scale_offset(tmp_path: Path) -> None:
    """A logger with y to the right and clockwise yaw, a CAN-scaled speed with an offset."""
    truth = turn()
    df = raw_table(truth)
    df["LatAcc"] = -df["LatAcc"]
    df["YawRate"] = -df["YawRate"]
    df["SteeringWheelAngle"] = -df["SteeringWheelAngle"]
    df["VehSpd"] = (df["VehSpd"] - 2.0) / 0.01  # raw counts: km/h = raw·0.01 + 2
    text = MAPPING_TOML
    text = edit(text, 'unit = "g"', 'unit = "g"\nsign = -1')
    text = edit(text, 'unit = "deg/s"', 'unit = "deg/s"\nsign = -1')
    text = edit(text, "steering_wheel = true", "steering_wheel = true\nsign = -1")
    text = edit(text, 'unit = "km/h"', 'unit = "km/h"\nscale = 0.01\noffset = 2.0')
    rec = read_mapped(write_csv(tmp_path, df), write_mapping(tmp_path, text))[0]
    assert_matches_truth(rec, truth)


def test_time_in_ms_with_offset_and_explicit_ratio(tmp_path: Path) -> None:
    truth = turn()
    df = raw_table(truth)
    df["Time"] = df["Time"] * 1e3 + 5000.0  # ms since some start, offset below
    df["SteeringWheelAngle"] = df["SteeringWheelAngle"] / VEH.steering_ratio * 12.0
    text = edit(MAPPING_TOML, 'unit = "s" }', 'unit = "ms", offset = -5000.0 }')
    text = edit(text, "steering_wheel = true", "steering_wheel = true\nsteering_ratio = 12.0")
    rec = read_mapped(write_csv(tmp_path, df), write_mapping(tmp_path, text))[0]
    np.testing.assert_allclose(rec.t_s, truth["t_s"], atol=1e-9)
    assert_matches_truth(rec, truth, ["steer_angle_rad", "ay_mps2"])


def test_csv_semicolon_decimal_comma(tmp_path: Path) -> None:
    truth = turn()
    p = tmp_path / "de.csv"
    raw_table(truth).to_csv(p, index=False, sep=";", decimal=",")
    text = edit(MAPPING_TOML, "[log]", '[log]\ndelimiter = ";"\ndecimal = ","')
    rec = read_mapped(p, write_mapping(tmp_path, text))[0]
    assert_matches_truth(rec, truth)


def test_parquet(tmp_path: Path) -> None:
    truth = turn()
    p = tmp_path / "log.parquet"
    raw_table(truth).to_parquet(p)
    rec = read_mapped(p, write_mapping(tmp_path))[0]
    assert_matches_truth(rec, truth)


def test_parquet_timestamp_column(tmp_path: Path) -> None:
    truth = turn()
    df = raw_table(truth)
    df["Time"] = pd.Timestamp("2024-05-01 12:00:00") + pd.to_timedelta(df["Time"], unit="s")
    p = tmp_path / "ts.parquet"
    df.to_parquet(p)
    rec = read_mapped(p, write_mapping(tmp_path))[0]
    np.testing.assert_allclose(rec.t_s, truth["t_s"], atol=1e-9)


def test_flat_mat_and_struct_field(tmp_path: Path) -> None:
    import scipy.io

    truth = turn()
    df = raw_table(truth)
    data = {c: df[c].to_numpy() for c in df.columns if c != "YawRate"}
    data["imu"] = {"YawRate": df["YawRate"].to_numpy()}  # a struct field
    p = tmp_path / "log.mat"
    scipy.io.savemat(p, data)
    text = edit(MAPPING_TOML, 'column = "YawRate"', 'column = "imu.YawRate"')
    rec = read_mapped(p, write_mapping(tmp_path, text))[0]
    assert_matches_truth(rec, truth)


def test_mat_v73_without_h5py_says_what_to_do(tmp_path: Path) -> None:
    try:
        import h5py  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("h5py is installed: the v7.3 path is tested in test_mat_v73_with_h5py")
    p = tmp_path / "v73.mat"
    p.write_bytes(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: x HDF5 schema 1.00 ."
                  .ljust(128, b" ") + b"\x89HDF\r\n\x1a\n" + bytes(400))
    with pytest.raises(ReaderError, match=r"h5py.*-v7"):
        read_mapped(p, write_mapping(tmp_path))


def test_mat_v73_with_h5py(tmp_path: Path) -> None:
    h5py = pytest.importorskip("h5py")
    truth = turn()
    df = raw_table(truth)
    p = tmp_path / "v73.mat"
    with h5py.File(p, "w", userblock_size=512) as f:
        for c in df.columns:
            f[c] = df[c].to_numpy()[None, :]  # MATLAB writes column vectors as 1×n
        f["imu/YawRate"] = df["YawRate"].to_numpy()[None, :]  # a struct is a group
    with p.open("r+b") as fh:  # the text header MATLAB puts in the user block
        fh.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: test HDF5 schema 1.00 .")
    text = edit(MAPPING_TOML, 'column = "YawRate"', 'column = "imu.YawRate"')
    rec = read_mapped(p, write_mapping(tmp_path, text))[0]
    assert_matches_truth(rec, truth)
    with pytest.raises(MappingError, match=r"'imu\.Yaw' is not in the log.*'imu\.YawRate'"):
        read_mapped(p, write_mapping(tmp_path, edit(text, "imu.YawRate", "imu.Yaw"), "b.toml"))


def test_dispatcher_reads_mapped_csv(tmp_path: Path) -> None:
    truth = turn()
    p = write_csv(tmp_path, raw_table(truth))
    with pytest.raises(ReaderError, match="mapping"):
        sio.read(p)
    recs = sio.load(p, mapping=write_mapping(tmp_path))
    assert recs[0].meta.rate_hz == 50.0
    assert recs[0]["ay_mps2"][-1] == pytest.approx(V_MPS**2 / RADIUS_M, rel=1e-3)


def test_folder_of_csv_logs_with_one_mapping(tmp_path: Path) -> None:
    d = tmp_path / "logs"
    d.mkdir()
    truth = turn()
    write_csv(d, raw_table(truth), "a.csv")
    write_csv(d, raw_table(truth).iloc[:1500], "b.csv")
    recs = sio.read(d, mapping=write_mapping(tmp_path))
    assert [(r.meta.name, len(r)) for r in recs] == [("a", 2000), ("b", 1500)]


def test_rate_hz_resamples_anti_aliased(tmp_path: Path) -> None:
    truth = turn(rate_hz=200.0)
    text = edit(MAPPING_TOML, "[log]", "[log]\nrate_hz = 50.0")
    rec = read_mapped(write_csv(tmp_path, raw_table(truth)), write_mapping(tmp_path, text))[0]
    assert rec.meta.rate_hz == 50.0
    assert np.allclose(np.diff(rec.t_s), 0.02)
    assert rec["ay_mps2"][-50] == pytest.approx(V_MPS**2 / RADIUS_M, rel=1e-3)


def test_mapping_object_instead_of_file(tmp_path: Path) -> None:
    truth = turn()
    df = raw_table(truth)
    m = ColumnMapping(
        channels={
            "ay_mps2": ColumnSpec("LatAcc", "g"),
            "yaw_rate_radps": ColumnSpec("YawRate", "deg/s"),
            "speed_mps": ColumnSpec("VehSpd", "km/h"),
        },
        time=TimeSpec("Time"), vehicle="stadtpilot-a6")
    rec = read_mapped(write_csv(tmp_path, df), m)[0]
    assert rec.meta.speed_source == "column 'VehSpd'"
    assert_matches_truth(rec, truth)


# --------------------------------------------------------------------------- MDF4
def write_mdf(path: Path, truth_fast: dict, truth_slow: dict, units: dict | None = None) -> Path:
    from asammdf import MDF, Signal

    units = units or {}
    df_fast, df_slow = raw_table(truth_fast), raw_table(truth_slow)
    mdf = MDF(version="4.10")
    fast_cols = ["LatAcc", "YawRate", "LongAcc"]
    slow_cols = ["SteeringWheelAngle", "VehSpd", "SideSlip"]
    unit_of = {"LatAcc": "g", "YawRate": "deg/s", "LongAcc": "m/s^2",
               "SteeringWheelAngle": "deg", "VehSpd": "km/h", "SideSlip": "deg", **units}
    mdf.append([Signal(df_fast[c].to_numpy(), truth_fast["t_s"], name=c, unit=unit_of[c])
                for c in fast_cols])
    mdf.append([Signal(df_slow[c].to_numpy(), truth_slow["t_s"], name=c, unit=unit_of[c])
                for c in slow_cols])
    mdf.save(path, overwrite=True)
    mdf.close()
    return path


def test_mdf_two_rates_aligned(tmp_path: Path) -> None:
    pytest.importorskip("asammdf")
    fast, slow = turn(rate_hz=200.0), turn(rate_hz=50.0)
    p = write_mdf(tmp_path / "log.mf4", fast, slow)
    recs = read_mapped(p, write_mapping(tmp_path))
    assert len(recs) == 1
    rec = recs[0]
    assert rec.meta.rate_hz == 200.0  # the fastest mapped signal's rate
    assert np.allclose(np.diff(rec.t_s), 1 / 200.0)
    ref = turn(rate_hz=200.0)
    ref = {k: np.interp(rec.t_s, ref["t_s"], v) for k, v in ref.items()}
    for n in ("ay_mps2", "yaw_rate_radps", "steer_angle_rad", "speed_mps", "beta_ref_rad"):
        # slow channels are interpolated; the drive is smooth, so errors stay tiny
        np.testing.assert_allclose(rec[n], ref[n], atol=2e-3 * np.abs(ref[n]).max() + 1e-12,
                                   err_msg=n)
    assert any("linearly interpolated up to 200 Hz" in n for n in rec.meta.notes)
    assert rec.meta.speed_source == "ESC vehicle speed"

    text = edit(MAPPING_TOML, "[log]", "[log]\nrate_hz = 100.0")
    rec100 = read_mapped(p, write_mapping(tmp_path, text, "m100.toml"))[0]
    assert rec100.meta.rate_hz == 100.0
    assert any("low-pass" in n for n in rec100.meta.notes)  # the 200 Hz signals, anti-aliased


def test_mdf_unit_disagreeing_with_mapping(tmp_path: Path) -> None:
    pytest.importorskip("asammdf")
    p = write_mdf(tmp_path / "u.mf4", turn(200.0), turn(50.0), units={"VehSpd": "m/s"})
    with pytest.raises(UnitError, match=r"speed_mps.*'VehSpd'.*'m/s'.*'km/h'"):
        read_mapped(p, write_mapping(tmp_path))


def test_mdf_missing_channel_lists_close_names(tmp_path: Path) -> None:
    pytest.importorskip("asammdf")
    p = write_mdf(tmp_path / "m.mf4", turn(200.0), turn(50.0))
    text = edit(MAPPING_TOML, 'column = "LatAcc"', 'column = "LatAccel"')
    with pytest.raises(MappingError, match=r"m\.mf4.*'LatAccel'.*Close names.*'LatAcc'"):
        read_mapped(p, write_mapping(tmp_path, text))


def test_mdf_gap_splits_into_segments(tmp_path: Path) -> None:
    pytest.importorskip("asammdf")
    fast, slow = turn(200.0), turn(50.0)
    keep = (fast["t_s"] < 9.0) | (fast["t_s"] > 10.0)  # 1 s without the fast signals
    fast = {k: v[keep] for k, v in fast.items()}
    recs = read_mapped(write_mdf(tmp_path / "g.mf4", fast, slow), write_mapping(tmp_path))
    assert len(recs) == 2
    assert recs[0].t_s[-1] < 9.0 < 10.0 < recs[1].t_s[0]
    assert any("segment 1 of 2" in n for n in recs[1].meta.notes)


def test_mdf_nan_run_and_repair(tmp_path: Path) -> None:
    pytest.importorskip("asammdf")
    fast, slow = turn(200.0), turn(50.0)
    fast = dict(fast)
    fast["ay_mps2"] = fast["ay_mps2"].copy()
    fast["ay_mps2"][1400:1404] = np.nan  # t = 7.000-7.015 s
    p = write_mdf(tmp_path / "n.mf4", fast, slow)
    with pytest.raises(NonFiniteError, match=r"ay_mps2 has 4 NaN/inf.*t=7\.000-7\.015 s.*LatAcc"):
        read_mapped(p, write_mapping(tmp_path))
    rec = read_mapped(p, write_mapping(tmp_path), interpolate_nan_s=0.05)[0]
    assert any("ay_mps2: interpolated 4 NaN/inf sample(s)" in n for n in rec.meta.notes)
    assert np.all(np.isfinite(rec["ay_mps2"]))


def test_mdf_duplicate_timestamps(tmp_path: Path) -> None:
    pytest.importorskip("asammdf")
    slow = turn(50.0)
    slow["t_s"] = slow["t_s"].copy()
    slow["t_s"][200] = slow["t_s"][199]
    p = write_mdf(tmp_path / "d.mf4", turn(200.0), slow)
    with pytest.raises(TimeBaseError, match=r"MDF channel '\w+' \(for \w+\) has duplicate time "
                                            r"stamps t=3\.98 s"):
        read_mapped(p, write_mapping(tmp_path))


def test_mdf_name_in_two_groups_needs_group(tmp_path: Path) -> None:
    pytest.importorskip("asammdf")
    from asammdf import MDF, Signal

    truth = turn(100.0)
    df = raw_table(truth)
    mdf = MDF(version="4.10")
    mdf.append([Signal(df[c].to_numpy(), truth["t_s"], name=c, unit=u) for c, u in
                [("LatAcc", "g"), ("YawRate", "deg/s"), ("VehSpd", "km/h"), ("LongAcc", "m/s^2"),
                 ("SteeringWheelAngle", "deg"), ("SideSlip", "deg")]])
    mdf.append([Signal(np.zeros(10), np.arange(10) / 10.0, name="LatAcc", unit="g")])
    p = tmp_path / "two.mf4"
    mdf.save(p, overwrite=True)
    mdf.close()
    with pytest.raises(MappingError, match=r"'LatAcc' \(for ay_mps2\) occurs in data groups "
                                           r"\[0, 1\]; set group = N"):
        read_mapped(p, write_mapping(tmp_path))
    text = edit(MAPPING_TOML, 'column = "LatAcc"', 'column = "LatAcc"\ngroup = 0')
    rec = read_mapped(p, write_mapping(tmp_path, text, "g.toml"))[0]
    assert_matches_truth(rec, truth, ["ay_mps2"])


# --------------------------------------------------------------------------- unit / sign errors
def test_steering_degrees_declared_as_rad(tmp_path: Path) -> None:
    truth = turn()
    df = raw_table(truth)
    df["RoadWheelAngle"] = np.degrees(truth["steer_angle_rad"])
    text = edit(MAPPING_TOML, 'column = "SteeringWheelAngle"\nunit = "deg"\nsteering_wheel = true',
                'column = "RoadWheelAngle"\nunit = "rad"')
    with pytest.raises(UnitError, match=r"steer_angle_rad reaches 3\.1.*degrees.*RoadWheelAngle"):
        read_mapped(write_csv(tmp_path, df), write_mapping(tmp_path, text))


def test_steering_wheel_angle_mapped_as_road_wheel(tmp_path: Path) -> None:
    """0.86 rad passes the range check; the kinematic cross-check catches the ratio."""
    text = edit(MAPPING_TOML, "steering_wheel = true\n", "")
    with pytest.raises(UnitError, match=r"steer_angle_rad is 15\.\d × the kinematic angle.*"
                                        r"set steering_wheel = true.*SteeringWheelAngle"):
        read_mapped(write_csv(tmp_path, raw_table(turn())), write_mapping(tmp_path, text))


def test_road_wheel_angle_declared_steering_wheel(tmp_path: Path) -> None:
    truth = turn()
    df = raw_table(truth)
    df["SteeringWheelAngle"] = np.degrees(truth["steer_angle_rad"])  # a road-wheel angle
    with pytest.raises(UnitError, match=r"0\.063\d × the kinematic.*road-wheel angle declared"):
        read_mapped(write_csv(tmp_path, df), write_mapping(tmp_path))


def test_kmh_declared_as_mps(tmp_path: Path) -> None:
    text = edit(MAPPING_TOML, 'unit = "km/h"', 'unit = "m/s"')
    with pytest.raises(UnitError, match=r"slope 0\.27.*km/h.*speed_mps <- column 'VehSpd'"):
        read_mapped(write_csv(tmp_path, raw_table(turn())), write_mapping(tmp_path, text))


def test_g_declared_as_mps2(tmp_path: Path) -> None:
    text = edit(MAPPING_TOML, 'unit = "g"', 'unit = "m/s^2"')
    with pytest.raises(UnitError, match=r"slope 0\.10.*ay_mps2 is in g.*LatAcc"):
        read_mapped(write_csv(tmp_path, raw_table(turn())), write_mapping(tmp_path, text))


def test_flipped_ay_sign(tmp_path: Path) -> None:
    df = raw_table(turn())
    df["LatAcc"] = -df["LatAcc"]
    with pytest.raises(UnitError, match=r"slope -1.*the sign of ay_mps2 is flipped.*LatAcc"):
        read_mapped(write_csv(tmp_path, df), write_mapping(tmp_path))


def test_flipped_steering_sign(tmp_path: Path) -> None:
    df = raw_table(turn())
    df["SteeringWheelAngle"] = -df["SteeringWheelAngle"]
    with pytest.raises(UnitError, match=r"steer_angle_rad.*sign = -1"):
        read_mapped(write_csv(tmp_path, df), write_mapping(tmp_path))


def test_wheel_speed_in_kmh_among_mps(tmp_path: Path) -> None:
    truth = turn()
    df = raw_table(truth).drop(columns=["VehSpd"])
    for w in ("fl", "fr", "rl", "rr"):
        df[f"Wheel{w.upper()}"] = truth[f"wheel_speed_{w}_mps"]
    df["WheelRR"] *= 3.6
    text = edit(MAPPING_TOML, '[channels.speed_mps]\ncolumn = "VehSpd"\nunit = "km/h"\n'
                'source = "ESC vehicle speed"',
                "\n".join(f'[channels.wheel_speed_{w}_mps]\ncolumn = "Wheel{w.upper()}"\n'
                          'unit = "m/s"' for w in ("fl", "fr", "rl", "rr")))
    with pytest.raises(UnitError, match=r"wheel_speed_rr_mps has median 54.*WheelRR"):
        read_mapped(write_csv(tmp_path, df), write_mapping(tmp_path, text))


# --------------------------------------------------------------------------- time errors
def test_duplicate_timestamps(tmp_path: Path) -> None:
    df = raw_table(turn())
    df.loc[300, "Time"] = df.loc[299, "Time"]
    with pytest.raises(TimeBaseError, match=r"'Time'.*duplicate.*t=2\.99 s.*rows 299-300"):
        read_mapped(write_csv(tmp_path, df), write_mapping(tmp_path))


def test_decreasing_timestamps(tmp_path: Path) -> None:
    df = raw_table(turn())
    df.loc[500, "Time"] = 4.5
    with pytest.raises(TimeBaseError, match=r"'Time'.*decreasing.*rows 499-500"):
        read_mapped(write_csv(tmp_path, df), write_mapping(tmp_path))


def test_nan_time_stamp(tmp_path: Path) -> None:
    df = raw_table(turn())
    df.loc[10, "Time"] = np.nan
    with pytest.raises(TimeBaseError, match=r"'Time' holds nan at row 10"):
        read_mapped(write_csv(tmp_path, df), write_mapping(tmp_path))


def test_nan_run_raises_naming_channel_and_span(tmp_path: Path) -> None:
    df = raw_table(turn())
    df.loc[700:704, "LatAcc"] = np.nan  # t = 7.00-7.04 s
    with pytest.raises(NonFiniteError, match=r"ay_mps2 has 5 NaN/inf.*t=7\.000-7\.040 s.*"
                                             r"interpolate_nan_s.*LatAcc"):
        read_mapped(write_csv(tmp_path, df), write_mapping(tmp_path))


def test_nan_run_repaired_on_request_and_reported(tmp_path: Path) -> None:
    truth = turn()
    df = raw_table(truth)
    df.loc[700:704, "LatAcc"] = np.nan
    rec = read_mapped(write_csv(tmp_path, df), write_mapping(tmp_path), interpolate_nan_s=0.1)[0]
    assert any("ay_mps2: interpolated 5 NaN/inf sample(s)" in n for n in rec.meta.notes)
    # steady turn: the filled samples equal the truth
    np.testing.assert_allclose(rec["ay_mps2"][700:705], truth["ay_mps2"][700:705], rtol=1e-9)
    # a run longer than the limit is still an error
    df.loc[700:760, "LatAcc"] = np.nan
    with pytest.raises(ReaderError, match=r"ay_mps2: NaN/inf run at t=7\.000-7\.600 s"):
        read_mapped(write_csv(tmp_path, df, "b.csv"), write_mapping(tmp_path),
                    interpolate_nan_s=0.1)


def test_inf_value_is_non_finite(tmp_path: Path) -> None:
    df = raw_table(turn())
    df.loc[800, "YawRate"] = np.inf
    with pytest.raises(NonFiniteError, match=r"yaw_rate_radps has 1 NaN/inf.*t=8\.000"):
        read_mapped(write_csv(tmp_path, df), write_mapping(tmp_path))


def test_short_gap_filled_and_reported(tmp_path: Path) -> None:
    truth = turn()
    df = raw_table(truth).drop(index=range(1000, 1004))  # 50 ms dropout
    rec = read_mapped(write_csv(tmp_path, df), write_mapping(tmp_path))[0]
    assert len(rec) == truth["t_s"].size
    assert any("filled 4 missing sample(s) in 1 short gap(s)" in n for n in rec.meta.notes)
    np.testing.assert_allclose(rec["ay_mps2"], truth["ay_mps2"], rtol=1e-9)


def test_long_gap_splits_into_segments(tmp_path: Path) -> None:
    truth = turn()
    df = raw_table(truth).drop(index=range(1000, 1200))  # 2 s without data
    recs = read_mapped(write_csv(tmp_path, df), write_mapping(tmp_path))
    assert len(recs) == 2
    assert recs[0].t_s[-1] == pytest.approx(9.99) and recs[1].t_s[0] == pytest.approx(12.0)
    assert [r.meta.segment for r in recs] == [0, 1]
    assert all("split at gaps longer than 100 ms" in r.meta.notes[-1] for r in recs)
    assert len(recs[0]) + len(recs[1]) == len(df)


# --------------------------------------------------------------------------- bad files
def test_missing_column_names_file_and_close_columns(tmp_path: Path) -> None:
    text = edit(MAPPING_TOML, 'column = "LatAcc"', 'column = "LatAccel"')
    with pytest.raises(MappingError, match=r"log\.csv: the ay_mps2 column 'LatAccel' is not in the "
                                           r"log\. Close names in the file: 'LatAcc'"):
        read_mapped(write_csv(tmp_path, raw_table(turn())), write_mapping(tmp_path, text))


def test_missing_time_column(tmp_path: Path) -> None:
    df = raw_table(turn()).rename(columns={"Time": "time_s"})
    with pytest.raises(MappingError, match=r"time column 'Time' is not in the log"):
        read_mapped(write_csv(tmp_path, df), write_mapping(tmp_path))


def test_text_in_numeric_column_names_row(tmp_path: Path) -> None:
    df = raw_table(turn()).astype(object)
    df.loc[42, "YawRate"] = "0.1.2"
    with pytest.raises(ReaderError, match=r"'YawRate' holds '0\.1\.2' at row 42"):
        read_mapped(write_csv(tmp_path, df), write_mapping(tmp_path))


def test_units_row_under_header(tmp_path: Path) -> None:
    p = tmp_path / "units.csv"
    df = raw_table(turn())
    units = ",".join(["s", "m/s2", "g", "deg/s", "deg", "km/h", "deg"])
    p.write_text(",".join(df.columns) + "\n" + units + "\n" + df.to_csv(index=False, header=False))
    with pytest.raises(ReaderError, match=r"holds 's' at row 0.*units row"):
        read_mapped(p, write_mapping(tmp_path))


@pytest.mark.parametrize("suffix", [".csv", ".parquet", ".mat", ".mf4"])
def test_empty_file(tmp_path: Path, suffix: str) -> None:
    p = tmp_path / f"empty{suffix}"
    p.write_bytes(b"")
    with pytest.raises(ReaderError, match="empty"):
        read_mapped(p, write_mapping(tmp_path))


def test_header_only_csv(tmp_path: Path) -> None:
    p = tmp_path / "h.csv"
    p.write_text(",".join(raw_table(turn()).columns) + "\n")
    with pytest.raises(ReaderError, match="no data rows"):
        read_mapped(p, write_mapping(tmp_path))


def test_header_only_parquet(tmp_path: Path) -> None:
    p = tmp_path / "h.parquet"
    raw_table(turn()).iloc[:0].to_parquet(p)
    with pytest.raises(ReaderError, match="no data rows"):
        read_mapped(p, write_mapping(tmp_path))


def test_single_row(tmp_path: Path) -> None:
    with pytest.raises(ReaderError, match="at least 2 samples"):
        read_mapped(write_csv(tmp_path, raw_table(turn()).iloc[:1]), write_mapping(tmp_path))


def _good_file(tmp_path: Path, suffix: str) -> Path:
    import scipy.io

    truth = turn()
    df = raw_table(truth)
    p = tmp_path / f"good{suffix}"
    if suffix == ".csv":
        df.to_csv(p, index=False)
    elif suffix == ".parquet":
        df.to_parquet(p)
    elif suffix == ".mat":
        scipy.io.savemat(p, {c: df[c].to_numpy() for c in df.columns})
    else:
        pytest.importorskip("asammdf")
        write_mdf(p, truth, turn(rate_hz=50.0))
    return p


@pytest.mark.parametrize("suffix", [".csv", ".parquet", ".mat", ".mf4"])
@pytest.mark.parametrize("fraction", [0.02, 0.3, 0.6, 0.97])
def test_truncated_file_raises_only_package_errors(tmp_path: Path, suffix: str,
                                                   fraction: float) -> None:
    good = _good_file(tmp_path, suffix)
    data = good.read_bytes()
    bad = tmp_path / f"cut{suffix}"
    bad.write_bytes(data[: int(len(data) * fraction)])
    mapping = write_mapping(tmp_path)
    with pytest.raises(SideslipError, match="truncated"):
        read_mapped(bad, mapping)


@pytest.mark.parametrize("suffix", [".csv", ".parquet", ".mat", ".mf4"])
def test_garbage_bytes_raise_only_package_errors(tmp_path: Path, suffix: str) -> None:
    rng = np.random.default_rng(3)
    p = tmp_path / f"garbage{suffix}"
    p.write_bytes(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes())
    with pytest.raises(SideslipError):
        read_mapped(p, write_mapping(tmp_path))


@pytest.mark.parametrize("suffix", [".csv", ".parquet", ".mat", ".mf4"])
def test_corrupted_middle_raises_only_package_errors(tmp_path: Path, suffix: str) -> None:
    good = _good_file(tmp_path, suffix)
    data = bytearray(good.read_bytes())
    rng = np.random.default_rng(5)
    idx = rng.integers(0, len(data), max(8, len(data) // 200))
    for i in idx:
        data[i] = (data[i] + 1 + int(rng.integers(0, 254))) % 256
    bad = tmp_path / f"flip{suffix}"
    bad.write_bytes(bytes(data))
    try:
        read_mapped(bad, write_mapping(tmp_path))
    except SideslipError:
        pass


def test_unknown_suffix(tmp_path: Path) -> None:
    p = tmp_path / "log.xlsx"
    p.write_bytes(b"PK\x03\x04")
    with pytest.raises(ReaderError, match=r"suffix '\.xlsx'"):
        read_mapped(p, write_mapping(tmp_path))


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ReaderError, match="no such file"):
        read_mapped(tmp_path / "nope.csv", write_mapping(tmp_path))


def test_mdf_without_asammdf_is_clear(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins

    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "asammdf" or name.startswith("asammdf."):
            raise ImportError("no asammdf")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    p = tmp_path / "x.mf4"
    p.write_bytes(b"MDF     4.10    ")
    with pytest.raises(ReaderError, match=r"asammdf.*sideslip\[logs\]"):
        read_mapped(p, write_mapping(tmp_path))
