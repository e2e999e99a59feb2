"""Your own car through the command line: simulated drives rewritten as a foreign logger writes
them (other names, degrees, km/h, a flipped yaw rate, a steering-wheel angle with a zero
offset, no ax), then info, identify, train/evaluate on some drives and score others, and the
checks that nothing is fitted on scored samples."""

import importlib.util
import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from sideslip.cli import main
from sideslip.commands import read_logs
from sideslip.observers import load_observer

ROOT = Path(__file__).resolve().parents[1]
LOG = """
[log]
vehicle = "stadtpilot-a6"
time = { column = "Time", unit = "s" }
"""
CHANNELS = {
    "ay": '[channels.ay_mps2]\ncolumn = "AccLat"\nunit = "m/s^2"\n',
    "yaw": '[channels.yaw_rate_radps]\ncolumn = "YawRateCW"\nunit = "deg/s"\nsign = -1\n',
    "steer": ('[channels.steer_angle_rad]\ncolumn = "SteerWheelAngle"\nunit = "deg"\n'
              "steering_wheel = true\n"),
    "speed": '[channels.speed_mps]\ncolumn = "VehSpeed"\nunit = "km/h"\n',
    "beta": '[channels.beta_ref_rad]\ncolumn = "SlipAngle"\nunit = "deg"\n',
}


def _mapping(*keys: str) -> str:
    return LOG + "\n".join(CHANNELS[k] for k in keys)


def _example():
    spec = importlib.util.spec_from_file_location("own_car_log", ROOT / "examples" / "own_car_log.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def drives(tmp_path_factory):
    """(folder, simulate's output): drives/day1, drives/day2 and two mapping files."""
    d = tmp_path_factory.mktemp("own-car")
    out = CliRunner().invoke(main, ["simulate", "--data-preset", "quick", "--data-seed", "7",
                                    "--out", str(d / "data")])
    assert out.exit_code == 0, out.output
    _example().rewrite(d / "data" / "quick-seed7", d / "drives")
    (d / "car_map.toml").write_text(_mapping(*CHANNELS))
    (d / "no_ref.toml").write_text(_mapping("ay", "steer", "speed"))
    return d, out.output


def _run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_info_names_the_subfolder_that_simulate_wrote(drives):
    d, sim_output = drives
    written = d / "data" / "quick-seed7"
    assert re.search(rf"wrote\s+{re.escape(str(written))}/", sim_output), sim_output
    out = _run("info", d / "data")
    assert out.exit_code == 1
    assert "holds no readable log" in out.output and str(written) in out.output


def test_info_says_which_observers_can_run_and_what_the_others_lack(drives):
    d, _ = drives
    out = _run("info", d / "drives" / "day1", "--mapping", d / "car_map.toml")
    assert out.exit_code == 0, out.output
    assert ("observers that can run on this log: kinematic, ekf-dbm, hybrid-gru, hybrid-mlp, "
            "hybrid-mlp-stage1") in out.output
    # without yaw rate and reference: the EKF lacks the yaw rate, learned ones a reference
    out = _run("info", d / "drives" / "day2", "--mapping", d / "no_ref.toml")
    assert out.exit_code == 0, out.output
    assert "observers that can run on this log: kinematic\n" in out.output
    assert "observer ekf-dbm cannot run on this log: it lacks yaw_rate_radps\n" in out.output
    assert ("observer hybrid-mlp cannot run on this log: it lacks yaw_rate_radps" not in
            out.output)
    assert ("observer hybrid-mlp cannot run on this log: it lacks beta_ref_rad (a reference, "
            "to train on)") in out.output


def test_split_all_fits_nothing(drives, tmp_path):
    d, _ = drives
    day1, mp = d / "drives" / "day1", d / "car_map.toml"
    j = tmp_path / "ekf.json"
    out = _run("evaluate", "--observer", "ekf-dbm", "--split", "all", day1, "--mapping", mp,
               "--json", j)
    assert out.exit_code == 0, out.output
    assert "preset parameters" in out.output
    res = json.loads(j.read_text())
    assert res["observer_info"]["fit"] == {} and "preset parameters" in res["trained_on"]
    n_rows = sum(len(pd.read_csv(f)) for f in day1.glob("*.csv"))
    assert res["counts"]["n_scored"] + res["counts"]["n_low_speed_excluded"] == n_rows
    out = _run("evaluate", "--observer", "hybrid-mlp", "--split", "all", day1, "--mapping", mp)
    assert out.exit_code == 1 and "nothing may be fitted" in out.output


def test_train_on_some_drives_score_others(drives, tmp_path):
    d, _ = drives
    day1, day2, mp = d / "drives" / "day1", d / "drives" / "day2", d / "car_map.toml"
    j = tmp_path / "r.json"
    out = _run("evaluate", "--observer", "hybrid-mlp", "--train-preset", "quick", "--train", day1,
               "--train-mapping", mp, day2, "--mapping", mp, "--json", j,
               "--inputs", "ay_mps2,yaw_rate_radps,speed_mps,steer_angle_rad")
    assert out.exit_code == 0, out.output
    assert f"trained on all of {day1}: " in out.output
    assert f"scored all of {day2}" in out.output
    assert "inputs: ay_mps2, yaw_rate_radps, speed_mps, steer_angle_rad" in out.output
    res = json.loads(j.read_text())
    n_day2 = sum(len(pd.read_csv(f)) for f in day2.glob("*.csv"))
    n_day1 = sum(len(pd.read_csv(f)) for f in day1.glob("*.csv"))
    assert res["counts"]["n_scored"] + res["counts"]["n_low_speed_excluded"] == n_day2
    assert res["counts"]["n_guard"] == 0
    assert {s["recording"] for s in res["segments"]} == {f.stem for f in day2.glob("*.csv")}
    # the model saw day1 only: its training and validation samples come from day1's rows
    info = res["observer_info"]
    assert info["n_train"] + info["n_validation"] <= n_day1
    # --inputs is for learned observers; --train needs --observer
    out = _run("evaluate", "--observer", "kinematic", "--inputs", "ay_mps2", day2, "--mapping",
               mp)
    assert out.exit_code == 1 and "--inputs" in out.output


def test_train_with_inputs_prints_and_stores_them(drives, tmp_path):
    d, _ = drives
    model = tmp_path / "m.sideslip"
    out = _run("train", "--observer", "hybrid-mlp", "--train-preset", "quick", d / "drives" / "day1",
               "--mapping", d / "car_map.toml", "--out", model,
               "--inputs", "yaw_rate_radps,speed_mps,steer_angle_rad")
    assert out.exit_code == 0, out.output
    assert re.search(r"inputs\s+yaw_rate_radps, speed_mps, steer_angle_rad", out.output)
    assert set(load_observer(model).input_channels()) == {"yaw_rate_radps", "speed_mps",
                                                          "steer_angle_rad"}
    # --split all would score the samples it was trained on; another day's drives it may
    out = _run("evaluate", "--model", model, "--split", "all", d / "drives" / "day1",
               "--mapping", d / "car_map.toml")
    assert out.exit_code == 1 and "would score its training samples" in out.output
    # so would one of day1's drives on its own (the policy of the fleet command too)
    one = sorted(p for p in (d / "drives" / "day1").iterdir() if p.is_file())[0]
    out = _run("evaluate", "--model", model, "--split", "all", one, "--mapping",
               d / "car_map.toml")
    assert out.exit_code == 1 and "would score its training samples" in out.output
    out = _run("evaluate", "--model", model, "--split", "all", d / "drives" / "day2",
               "--mapping", d / "car_map.toml")
    assert out.exit_code == 0, out.output


def test_identify_writes_the_vehicle_and_its_offset_is_applied(drives, tmp_path):
    d, _ = drives
    day1, mp = d / "drives" / "day1", d / "car_map.toml"
    car = tmp_path / "car.toml"
    out = _run("identify", day1, "--mapping", mp, "--out", car)
    assert out.exit_code == 0, out.output
    assert re.search(rf"wrote\s+{re.escape(str(car))}", out.output) and "steer_offset_rad" in out.output
    from sideslip.vehicle import get_vehicle

    v = get_vehicle(str(car))
    true_offset_rad = math.radians(_example().STEER_WHEEL_OFFSET_DEG) / v.steering_ratio
    assert abs(v.steer_offset_rad - true_offset_rad) < math.radians(0.2)
    # the commands hand the observers δ − δ₀ when the vehicle carries an offset
    raw = read_logs(day1, str(mp), None)
    fixed = read_logs(day1, str(mp), str(car))
    # ... also where the mapping names the vehicle file
    (tmp_path / "car_map.toml").write_text(_mapping(*CHANNELS).replace('"stadtpilot-a6"',
                                                                       '"car.toml"'))
    by_mapping = read_logs(day1, str(tmp_path / "car_map.toml"), None)
    for a, b, c in zip(raw, fixed, by_mapping, strict=True):
        np.testing.assert_allclose(a["steer_angle_rad"] - b["steer_angle_rad"],
                                   v.steer_offset_rad, atol=1e-12)
        np.testing.assert_allclose(c["steer_angle_rad"], b["steer_angle_rad"], atol=1e-12)


@pytest.mark.slow
def test_benchmark_trains_on_some_drives_and_scores_others(drives, tmp_path):
    d, _ = drives
    day1, day2, mp = d / "drives" / "day1", d / "drives" / "day2", d / "car_map.toml"
    rep = tmp_path / "report"
    out = _run("benchmark", "--data-preset", "quick", "--data", day2, "--mapping", mp,
               "--train", day1, "--observers", "kinematic,ekf-dbm,hybrid-mlp", "--out", rep)
    assert out.exit_code == 0, out.output
    assert f"trained on all of {day1}" in out.output and f"scored all of {day2}" in out.output
    assert "[hybrid-mlp] inputs: ay_mps2, yaw_rate_radps, speed_mps, steer_angle_rad" in out.output
    js = json.loads((rep / "results.json").read_text())
    n_day2 = sum(len(pd.read_csv(f)) for f in day2.glob("*.csv"))
    assert js["data"]["split"]["counts"]["test"] == n_day2
    assert js["data"]["trained_on"].startswith(f"all of {day1}")
    assert f"Trained on all of {day1}" in (rep / "report.md").read_text()
