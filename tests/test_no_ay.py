"""Logs without ay (a race-car log with ax, yaw rate, steering, wheel speeds and an INS's vx/vy,
issue 25 item 4): the protocol classifies the scenarios by |v·r| and says so, an observer that
needs ay says it by name, and ``info`` and ``evaluate`` agree about what can run."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from click.testing import CliRunner
from tests.bus_logs import drive
from tests.conftest import turning_recording

from sideslip.cli import main
from sideslip.io import write_canonical
from sideslip.signals.derived import (
    AY_BASIS,
    VR_BASIS,
    lateral_acceleration,
    lateral_basis,
    smoothed_abs_ay,
    vehicle_speed,
)

CAN_RUN = re.compile(r"observers that can run on this log: (.*)")
CANNOT = re.compile(r"(observer (\S+) cannot run on this log: it lacks .*)")


def _run(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("noay")
    write_canonical(drive().without("ay_mps2"), d / "noay.parquet")
    write_canonical(drive(), d / "ay.parquet")
    return d


def test_without_ay_the_lateral_acceleration_is_v_times_r():
    rec = turning_recording(n=1000)
    assert lateral_basis(rec) == AY_BASIS
    np.testing.assert_array_equal(lateral_acceleration(rec), rec["ay_mps2"])
    no_ay = rec.without("ay_mps2")
    assert lateral_basis(no_ay) == VR_BASIS
    np.testing.assert_allclose(lateral_acceleration(no_ay),
                               vehicle_speed(rec) * rec["yaw_rate_radps"], rtol=1e-15)
    # the turning drive is kinematic: ay = v·r, so both bases classify it alike
    np.testing.assert_allclose(smoothed_abs_ay(no_ay), smoothed_abs_ay(rec), atol=0.05)
    assert lateral_basis(no_ay.without("yaw_rate_radps")) is None


def test_info_and_evaluate_agree_on_a_log_without_ay(logs, tmp_path):
    log = logs / "noay.parquet"
    info = _run("info", log)
    assert info.exit_code == 0, info.output
    can = CAN_RUN.search(info.output).group(1).split(", ")
    cannot = {m.group(2): m.group(1) for m in CANNOT.finditer(info.output)}
    assert "kinematic" in can and "hybrid-mlp" in can
    assert cannot["ekf-dbm"] == "observer ekf-dbm cannot run on this log: it lacks ay_mps2"
    # every observer info refuses, evaluate refuses with info's own line
    for name, line in cannot.items():
        out = _run("evaluate", "--observer", name, log, "--block-s", "4")
        assert out.exit_code == 1 and out.output.strip() == f"error: {line}", out.output
    # the physics one info accepts evaluates, on every sample and on a split
    for part in ("all", "test"):
        j = tmp_path / f"{part}.json"
        out = _run("evaluate", "--observer", "kinematic", "--split", part, log, "--block-s", "4",
                   "--json", j)
        assert out.exit_code == 0, out.output
        assert "scenarios and |ay| bins classified by |v·r|" in out.output
        doc = json.loads(j.read_text())
        assert doc["scenario_basis"] == VR_BASIS and doc["counts"]["n_scored"] >= 100


def test_a_log_with_ay_is_classified_by_ay(logs, tmp_path):
    j = tmp_path / "r.json"
    out = _run("evaluate", "--observer", "kinematic", "--split", "all", logs / "ay.parquet",
               "--json", j)
    assert out.exit_code == 0, out.output
    assert "classified by" not in out.output
    assert json.loads(j.read_text())["scenario_basis"] == AY_BASIS


def test_the_hybrid_mlp_info_accepts_trains_and_scores_without_ay(logs, tmp_path):
    j = tmp_path / "mlp.json"
    out = _run("evaluate", "--observer", "hybrid-mlp", "--train-preset", "quick",
               logs / "noay.parquet", "--block-s", "4", "--json", j)
    assert out.exit_code == 0, out.output
    doc = json.loads(j.read_text())
    assert doc["scenario_basis"] == VR_BASIS
    assert "ay_mps2" not in doc["observer_info"]["channels"]
