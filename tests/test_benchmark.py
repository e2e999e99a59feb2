"""End to end: ``sideslip benchmark --preset quick`` writes the whole report."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from sideslip.cli import main
from sideslip.evaluation import BENCHMARK_SEEDS
from sideslip.evaluation.seeds import default_seeds
from sideslip.observers import observer_names

OBSERVERS = observer_names()
#: The keys of every scenario object of results.json.
SCORES = {"mae_mrad", "rmse_mrad", "p95_mrad", "max_mrad", "bias_mrad", "n", "coverage_1sigma",
          "coverage_2sigma", "nll", "n_sigma", "coverage_1sigma_se", "coverage_2sigma_se",
          "n_blocks"}


@pytest.mark.slow
def test_quick_benchmark_writes_report(tmp_path):
    out = tmp_path / "report"
    res = CliRunner().invoke(main, ["benchmark", "--data-preset", "quick", "--out", str(out),
                                    "--cache", str(tmp_path / "cache"), "--n-seeds", "1"])
    assert res.exit_code == 0, res.output
    for f in ("report.md", "report.html", "results.json", "fig3_friction_circle.png",
              "fig4_beta_histogram.png", "fig6_normal_rise.png", "fig7_dynamic_errors.png",
              "fig8_dynamic_peak.png", "fig9_kinematic_vs_hybrid.png", "mae_per_ay_bin.png"):
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    js = json.loads((out / "results.json").read_text())
    assert set(js["observers"]) == set(OBSERVERS)
    for name in OBSERVERS:
        for scen in ("overall", "normal", "dynamic"):
            s = js["observers"][name][scen]
            assert set(s) == SCORES, (name, scen)
            assert s["n"] > 0 and s["mae_mrad"] > 0, (name, scen)
            assert s["p95_mrad"] <= s["max_mrad"], (name, scen)
        assert js["observers"][name]["n_seeds"] == 1
    assert js["maneuvers"]["normal"]["max_ay_g"] < 0.5 < js["maneuvers"]["dynamic"]["max_ay_g"]
    assert js["bins"]["hybrid-mlp"] and js["per_mu"]["hybrid-mlp"]
    assert set(SCORES) <= set(js["bins"]["hybrid-mlp"][0])
    assert {"fit_s", "estimate_s"} <= set(js["timings"]["hybrid-mlp"])
    assert set(js["reliability"]) == set(OBSERVERS)
    assert js["noise_floor"]["sigma_mrad"] is not None
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "Table II" in html and "P95" in html
    # the kinematic observer is worse in dynamic than in normal driving (the paper's premise)
    kin = js["observers"]["kinematic"]
    assert kin["dynamic_all"]["mae_mrad"] > kin["normal_all"]["mae_mrad"]
    for col in ("P95", "cov 1σ", "cov 2σ", "MAE ≤ floor", "reference noise floor"):
        assert col in res.output


@pytest.mark.slow
def test_quick_benchmark_over_two_seeds(tmp_path):
    out = tmp_path / "report"
    res = CliRunner().invoke(main, ["benchmark", "--data-preset", "quick", "--out", str(out),
                                    "--cache", str(tmp_path / "cache"), "--n-seeds", "2",
                                    "--observers", "kinematic,hybrid-mlp"])
    assert res.exit_code == 0, res.output
    assert "learned observers: 2 training seeds each" in res.output
    js = json.loads((out / "results.json").read_text())
    assert js["seeds"]["n_seeds"] == 2 and js["seeds"]["values"] == [0, 1]
    mlp, kin = js["observers"]["hybrid-mlp"], js["observers"]["kinematic"]
    assert mlp["n_seeds"] == 2 and mlp["seed_values"] == [0, 1] and mlp["median_seed"] in (0, 1)
    assert kin["deterministic"] and kin["n_seeds"] == 1 and kin["seed_values"] is None
    for scen in ("overall", "normal", "dynamic", "normal_all", "dynamic_all"):
        s = mlp[scen]
        assert [x["seed"] for x in s["seeds"]] == [0, 1], scen
        assert s["mae_mrad"] == pytest.approx(np.median([x["mae_mrad"] for x in s["seeds"]]))
        lo, hi = s["range"]["p95_mrad"]
        assert lo <= s["p95_mrad"] <= hi
        assert "seeds" not in kin[scen] and "range" not in kin[scen]
    assert all(len(b["seeds"]) == 2 for b in js["bins"]["hybrid-mlp"])
    assert all("seeds" not in b for b in js["bins"]["kinematic"])
    # the figures draw the median seed's estimates: its overall MAE is the lower median
    seeds = mlp["overall"]["seeds"]
    assert seeds[mlp["median_seed"]]["mae_mrad"] == min(x["mae_mrad"] for x in seeds)
    lo, hi = mlp["overall"]["range"]["mae_mrad"]
    assert f"[{lo:.2f}–{hi:.2f}]" in res.output
    assert "median over the seeds" in (out / "report.md").read_text()


def test_the_benchmark_trains_three_seeds_unless_told_and_evaluate_one():
    def default(command: str) -> object:
        return next(p.default for p in main.commands[command].params if p.name == "n_seeds")

    # benchmark: 3 for the paper preset and for logs, 1 for the quick preset (a first look)
    assert default("benchmark") is None
    assert default_seeds("paper") == default_seeds("quick", "logs/") == BENCHMARK_SEEDS == 3
    assert default_seeds("quick") == 1
    assert default("evaluate") == 1


@pytest.mark.slow
def test_quick_benchmark_on_unseen_drives(tmp_path):
    out = tmp_path / "report"
    res = CliRunner().invoke(main, ["benchmark", "--data-preset", "quick", "--out", str(out),
                                    "--cache", str(tmp_path / "cache"), "--n-seeds", "1",
                                    "--observers", "kinematic", "--split-by", "files"])
    assert res.exit_code == 0, res.output
    js = json.loads((out / "results.json").read_text())
    assert "whole drives held out" in js["data"]["trained_on"]
    held = res.output.split("unseen drives: ")[1].split("\n")[0]
    assert held.startswith("2 of 12 recordings held out whole")
    assert js["observers"]["kinematic"]["overall"]["n"] > 0
    assert "scored all of the held-out drives" in res.output
