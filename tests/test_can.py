"""CAN logs with a DBC: a simulated drive encoded with cantools (tests/bus_logs.py), written as
candump, Vector ASC and BLF by python-can's writers, read back through the mapping.

The values read back must equal the drive's within half a least significant bit of each
signal's encoding (the rounding cantools applies), the direction bit must give the yaw rate's
sign, the multiplexed reference the velocities, and ``sideslip evaluate`` the MAE of the drive's
own Parquet file within what the encoding's resolution can change. Each broken input gives one
line naming what is missing and where, and a non-zero exit."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from tests.bus_logs import (
    MAPPING,
    RESOLUTION,
    T0_S,
    canonical,
    drive,
    write_can_log,
    write_dbc,
    write_mapping,
)

import sideslip.io as sio
from sideslip.cli import main
from sideslip.errors import MappingError, ReaderError
from sideslip.io.canlog import CanLogWarning

pytest.importorskip("can")
pytest.importorskip("cantools")
FORMATS = (".log", ".asc", ".blf")


def _run(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("can")
    write_dbc(d / "car.dbc")
    write_mapping(d)
    out = {fmt: write_can_log(d / f"drive{fmt}", dbc=d / "car.dbc") for fmt in FORMATS}
    out["mapping"] = d / "car.toml"
    out["parquet"] = canonical(drive(), d / "drive.parquet")
    return out


@pytest.mark.parametrize("fmt", FORMATS)
def test_each_format_gives_the_drive_within_the_encoding_resolution(logs, fmt):
    truth = drive()
    (rec,) = sio.read(logs[fmt], mapping=logs["mapping"])
    assert len(rec) == len(truth) and rec.meta.rate_hz == 50.0
    np.testing.assert_allclose(rec.t_s, truth.t_s, atol=1e-6)
    for ch, lsb in RESOLUTION.items():
        err = np.max(np.abs(rec[ch] - truth[ch]))
        assert err <= 0.5 * lsb * (1 + 1e-6), f"{ch}: {err} > half of {lsb}"
    # the yaw rate's magnitude + direction bit: both signs are in the drive
    assert (truth["yaw_rate_radps"] < -0.05).any() and (truth["yaw_rate_radps"] > 0.05).any()
    # β_ref from the multiplexed vx, vy
    moving = truth["vx_ref_mps"] > 3.0
    assert np.max(np.abs(rec["beta_ref_rad"] - truth["beta_ref_rad"])[moving]) < 1e-3 / 3.0
    extra = dict(rec.meta.extra)
    assert int(extra["time_origin_ns"]) == round(T0_S * 1e9)
    assert extra["signal_rates_hz"].split(";")[0] == "ax_mps2=50"
    assert any("CAN signal rates" in n for n in rec.meta.notes)


def test_info_shows_the_signal_rates_and_evaluate_gives_the_parquet_mae(logs, tmp_path):
    out = _run("info", logs[".log"], "--mapping", logs["mapping"])
    assert out.exit_code == 0, out.output
    assert "signal rates as logged: ax_mps2 50 Hz, ay_mps2 50 Hz" in out.output
    assert "observers that can run on this log: kinematic, ekf-dbm" in out.output
    maes = {}
    runs = [("parquet", [logs["parquet"]])] + [
        (fmt, [logs[fmt], "--mapping", logs["mapping"]]) for fmt in FORMATS]
    for name, args in runs:
        j = tmp_path / f"{name.strip('.')}.json"
        res = _run("evaluate", "--observer", "kinematic", "--split", "all", *args, "--json", j)
        assert res.exit_code == 0, res.output
        doc = json.loads(j.read_text())
        maes[name] = doc["scenarios"]["overall"]["mae_mrad"]
        assert doc["counts"]["n_scored"] > 500
    # δ has 0.1°/15.8 resolution (0.06 mrad), vx, vy 1 mm/s: β moves by well under 0.2 mrad
    for fmt in FORMATS:
        assert abs(maes[fmt] - maes["parquet"]) < 0.2, maes


def test_frames_that_do_not_decode_are_counted_and_reported(logs, tmp_path):
    write_dbc(tmp_path / "car.dbc")
    mp = write_mapping(tmp_path)
    short = [(T0_S + 5.0 + 1e-4 * k, 0x101, False, b"\x00\x01\x02") for k in range(3)]
    log = write_can_log(tmp_path / "short.log", extra=short)
    with pytest.warns(CanLogWarning, match=r"3 frame\(s\) of mapped IDs could not be decoded "
                      r"and are left out \(first at t=5\.000 s, ID 0x101"):
        (rec,) = sio.read(log, mapping=mp)
    assert any("could not be decoded" in n for n in rec.meta.notes)
    assert len(rec) == len(drive())


def test_values_at_the_dbc_range_limit_are_flagged_clipped(tmp_path):
    limit = 2.0
    write_dbc(tmp_path / "car.dbc", ay_limit_mps2=limit)
    mp = write_mapping(tmp_path)
    log = write_can_log(tmp_path / "clip.log", dbc=tmp_path / "car.dbc")
    ay = drive()["ay_mps2"]
    n_at = int(np.sum((ay >= limit - 0.001 - 0.0005) | (ay <= -limit + 0.0005)))
    assert n_at > 0
    with pytest.warns(CanLogWarning, match=rf"ay_mps2: {n_at} of 1000 values of IMU_1.AccY at "
                      r"its DBC range limit \[-2, 1.999\] m/s\^2 \(first at t=\d+\.\d+ s\): "
                      "clipped"):
        (rec,) = sio.read(log, mapping=mp)
    assert dict(rec.meta.extra)["dbc_clipped"].startswith(f"ay_mps2={n_at}@")
    assert any("clipped" in n for n in rec.meta.notes)


def _broken_mapping(tmp_path: Path, old: str, new: str) -> Path:
    assert old in MAPPING
    return write_mapping(tmp_path, MAPPING.replace(old, new, 1))


@pytest.mark.parametrize(("old", "new", "expected"), [
    ('signal = "AccY"', 'signal = "AccLat"',
     r"car\.dbc: no signal 'AccLat' \(for ay_mps2\) in any message; close names: AccY"),
    ('message = "IMU_1"\nsignal = "AccX"', 'message = "IMU_2"\nsignal = "AccX"',
     r"car\.dbc: no message 'IMU_2' \(for ax_mps2\); close names: IMU_1"),
    ('signal = "VelX"\nmux = 0', 'signal = "VelX"',
     r"car\.dbc: signal REF\.VelX \(for vx_ref_mps\) is multiplexed: it is sent when RefMux = 0; "
     r"set mux = N in \[channels\.vx_ref_mps\]"),
    ('signal = "VelX"\nmux = 0', 'signal = "VelX"\nmux = 4',
     r"signal REF\.VelX \(for vx_ref_mps\) is sent with RefMux = 0, not 4"),
    ('sign_signal = "YawRateSign"', 'sign_signal = "YawDir"',
     r"message 'IMU_1' has no signal 'YawDir' \(the sign_signal of yaw_rate_radps\)"),
    ('dbc = "car.dbc"\n', '', r"a CAN log needs the DBC file: \[log\]\.dbc"),
    ('dbc = "car.dbc"', 'dbc = "other.dbc"', r"\[log\]\.dbc: no such file .*other\.dbc"),
])
def test_a_mapping_the_dbc_does_not_fit_gives_one_line(logs, tmp_path, old, new, expected):
    (tmp_path / "car.dbc").write_text((logs["mapping"].parent / "car.dbc").read_text())
    mp = _broken_mapping(tmp_path, old, new)
    out = _run("info", logs[".log"], "--mapping", mp)
    assert out.exit_code == 1
    assert re.search(expected, out.output), out.output
    assert len(out.output.strip().splitlines()) == 1, out.output


def _truncate(src: Path, dst: Path, keep: float) -> Path:
    data = src.read_bytes()
    dst.write_bytes(data[:int(len(data) * keep)])
    return dst


@pytest.mark.parametrize(("fmt", "expected"), [
    (".log", r"the last line '.*' is incomplete: the log is truncated"),
    (".asc", r"no 'End TriggerBlock' at its end: the ASC log is truncated"),
    (".blf", r"the BLF header says \d+ bytes, the file has \d+: the log is truncated"),
])
def test_a_truncated_log_gives_one_line_and_no_partial_recording(logs, tmp_path, fmt, expected):
    bad = _truncate(logs[fmt], tmp_path / f"cut{fmt}", 0.6037)
    with pytest.raises(ReaderError, match=expected):
        sio.read(bad, mapping=logs["mapping"])
    out = _run("evaluate", "--observer", "kinematic", "--split", "all", bad, "--mapping",
               logs["mapping"])
    assert out.exit_code == 1 and str(bad) in out.output
    assert len(out.output.strip().splitlines()) == 1, out.output


def test_a_corrupt_candump_line_names_the_line(logs, tmp_path):
    lines = logs[".log"].read_text().splitlines(keepends=True)
    i = next(k for k, ln in enumerate(lines) if " 101#" in ln and k > 300)
    lines[i] = lines[i].replace("101#", "101#zz")
    bad = tmp_path / "corrupt.log"
    bad.write_text("".join(lines))
    with pytest.raises(ReaderError, match=rf"corrupt\.log: line {i + 1} cannot be read as a "
                      "candump frame"):
        sio.read(bad, mapping=logs["mapping"])


def test_a_signal_that_never_arrives_is_named(logs, tmp_path):
    # a log of the bus without the steering message
    lines = [ln for ln in logs[".log"].read_text().splitlines(keepends=True) if " 301#" not in ln]
    bad = tmp_path / "nosteer.log"
    bad.write_text("".join(lines))
    with pytest.raises(ReaderError, match=r"0 frame\(s\) of STEER \(ID 0x301\) carry "
                      r"SteerWheelAngle \(for steer_angle_rad\)"):
        sio.read(bad, mapping=logs["mapping"])


def test_mapping_tables_name_one_source_each(tmp_path):
    from sideslip.io.mapping import parse_mapping

    base = '[log]\ndbc = "car.dbc"\n[channels.ay_mps2]\n'
    with pytest.raises(MappingError, match=r"names column and signal: give only one"):
        parse_mapping(base + 'column = "a"\nsignal = "b"\nunit = "g"\n')
    with pytest.raises(MappingError, match=r"\.topic does not go with signal|names signal and "
                       "topic"):
        parse_mapping(base + 'signal = "b"\ntopic = "/imu"\n')
    with pytest.raises(MappingError, match=r"\.mux does not go with column"):
        parse_mapping(base + 'column = "a"\nunit = "g"\nmux = 1\n')
    with pytest.raises(MappingError, match=r"the channels mix CAN signals and log columns"):
        parse_mapping(base + 'signal = "b"\n[channels.ax_mps2]\ncolumn = "x"\nunit = "g"\n')
    m = parse_mapping(base + 'signal = "AccY"\nunit = "g"\nsign = -1\n', base_dir=tmp_path)
    spec = m.channels["ay_mps2"]
    assert m.kind == "can" and m.dbc == str((tmp_path / "car.dbc").resolve())
    assert spec.unit == "g" and spec.sign == -1.0
    assert math.isclose(float(spec.apply(np.array([1.0]), "ay_mps2")[0]), -9.80665)


def test_a_mapping_unit_overrides_the_dbc_unit(logs, tmp_path):
    (tmp_path / "car.dbc").write_text((logs["mapping"].parent / "car.dbc").read_text())
    # the DBC says m/s^2; a mapping that says the signal is in g gets g (and a note)
    mp = _broken_mapping(tmp_path, 'signal = "AccX"', 'signal = "AccX"\nunit = "g"')
    (rec,) = sio.read(logs[".log"], mapping=mp)
    np.testing.assert_allclose(rec["ax_mps2"], drive()["ax_mps2"] * 9.80665, atol=0.01)
    assert any("unit 'g' of the mapping overrides 'm/s^2'" in n for n in rec.meta.notes)
