"""The data-set builder: size, labels, channels, determinism, caching, and the paper's premise
that the kinematic observer's error grows with |ay| on the simulated data."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sideslip.evaluation import run_protocol
from sideslip.observers import KinematicObserver
from sideslip.signals import PAPER_INPUTS, REFERENCE, validate
from sideslip.sim import DATASET_PRESETS, build_dataset, load_or_build, plan_scenarios, write_dataset
from sideslip.sim.dataset import read_dataset
from sideslip.units import G_MPS2
from sideslip.vehicle import get_vehicle

PAPER_SAMPLES = 1.03e6


@pytest.fixture(scope="module")
def quick():
    return build_dataset("quick", seed=0)


def test_quick_size_and_composition(quick):
    n = sum(len(r) for r in quick)
    assert 40_000 <= n <= 0.05 * PAPER_SAMPLES
    labels = {r.meta.scenario for r in quick}
    assert "city" in labels and len(labels - {"city"}) >= 5
    for r in quick:
        assert r.meta.vehicle == "stadtpilot-a6" and r.meta.rate_hz == 50.0
        assert r.meta.mu in (1.0, 0.7, 0.3)
        assert r.duration_s >= 30.0  # at least one evaluation block
        assert set(PAPER_INPUTS) | set(REFERENCE) <= set(r.names)
        np.testing.assert_allclose(np.diff(r.t_s), 0.02, atol=1e-9)
        validate(r)


def test_quick_has_normal_and_dynamic_driving(quick):
    ay = np.concatenate([np.abs(r["ay_mps2"]) for r in quick]) / G_MPS2
    assert np.mean(ay < 0.3) > 0.6
    assert ay.max() > 0.8
    beta = np.concatenate([r["beta_ref_rad"][r["vx_ref_mps"] > 3] for r in quick])
    assert math.degrees(np.max(np.abs(beta))) > 8.0


def test_paper_plan_matches_the_paper_size():
    """The paper preset plans 1.03 M samples (5.7 h at 50 Hz), mostly city."""
    plan = plan_scenarios("paper", 0)
    total = sum(s.duration_s for s in plan)
    assert total * 50 == pytest.approx(PAPER_SAMPLES, rel=0.005)
    city = sum(s.duration_s for s in plan if s.label == "city")
    assert 0.7 < city / total < 0.9
    assert all(60.0 <= s.duration_s <= 400.0 for s in plan if s.label == "city")
    assert DATASET_PRESETS["quick"].total_s * 50 <= 0.05 * PAPER_SAMPLES


def test_determinism_by_seed(quick):
    again = build_dataset("quick", seed=0)
    assert len(again) == len(quick)
    assert all(a.equals(b) for a, b in zip(quick, again, strict=True))
    other = build_dataset("quick", seed=1)
    assert not all(a.equals(b) for a, b in zip(quick, other, strict=False))


def test_write_and_cache_round_trip(quick, tmp_path):
    out = write_dataset(quick, tmp_path / "ds")
    assert (out / "manifest.json").is_file()
    back = read_dataset(out)
    assert all(a.equals(b) for a, b in zip(quick, back, strict=True))
    cached1 = load_or_build("quick", 0, tmp_path / "cache")
    cached2 = load_or_build("quick", 0, tmp_path / "cache")  # read from the cache
    assert all(a.equals(b) for a, b in zip(cached1, cached2, strict=True))
    assert all(a.equals(b) for a, b in zip(quick, cached2, strict=True))


def test_kinematic_observer_error_grows_with_lateral_acceleration(quick):
    """The paper's premise: eq. 1 is fine at low |ay| and wrong at high |ay|."""
    res = run_protocol(KinematicObserver(get_vehicle("stadtpilot-a6")), quick)
    bins = {round(b["ay_lo_g"], 1): b["stats"] for b in res.bins if b["stats"].n > 0}
    high = [st.mae_mrad for lo, st in bins.items() if lo >= 0.5]
    assert high, "the quick set must have test samples above 0.5 g"
    assert min(high) > 2.0 * bins[0.0].mae_mrad
    assert res.scenarios["dynamic"].mae_mrad > res.scenarios["normal"].mae_mrad


def test_simulate_repeat_writes_a_fleet_of_seeds_into_one_folder(tmp_path, quick):
    """``sideslip simulate --repeat 2``: the data sets of seeds 0 and 1 in one folder that
    ``sideslip.read`` reads as one fleet; seed 0's part is the single data set, bit for bit."""
    from click.testing import CliRunner

    from sideslip import io as sio
    from sideslip.cli import main

    res = CliRunner().invoke(main, ["simulate", "--data-preset", "quick", "--data-seed", "0",
                                    "--repeat", "2", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    folder = tmp_path / "quick-seed0-x2"
    assert (folder / "s000_manifest.json").is_file() and (folder / "s001_manifest.json").is_file()
    fleet = sio.read(folder)
    one = build_dataset("quick", seed=1)
    assert len(fleet) == len(quick) + len(one)
    assert sum(len(r) for r in fleet) == sum(len(r) for r in quick) + sum(len(r) for r in one)
    for a, b in zip(fleet[:len(quick)], quick, strict=True):  # files in name order: seed 0 first
        np.testing.assert_array_equal(a["beta_ref_rad"], b["beta_ref_rad"])
    # the two seeds are different drives
    assert not np.array_equal(fleet[0]["ay_mps2"][:100], fleet[len(quick)]["ay_mps2"][:100])
