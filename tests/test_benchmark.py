"""End to end: ``sideslip benchmark --preset quick`` writes the whole report."""

import json

import pytest
from click.testing import CliRunner

from sideslip.cli import main
from sideslip.observers import observer_names

OBSERVERS = observer_names()


@pytest.mark.slow
def test_quick_benchmark_writes_report(tmp_path):
    out = tmp_path / "report"
    res = CliRunner().invoke(main, ["benchmark", "--preset", "quick", "--out", str(out),
                                    "--cache", str(tmp_path / "cache")])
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
            assert set(s) == {"mae_mrad", "rmse_mrad", "max_mrad", "n"}
            assert s["n"] > 0 and s["mae_mrad"] > 0, (name, scen)
    assert js["maneuvers"]["normal"]["max_ay_g"] < 0.5 < js["maneuvers"]["dynamic"]["max_ay_g"]
    assert js["bins"]["hybrid-mlp"] and js["per_mu"]["hybrid-mlp"]
    assert {"fit_s", "estimate_s"} <= set(js["timings"]["hybrid-mlp"])
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "Table II" in html
    # the kinematic observer is worse in dynamic than in normal driving (the paper's premise)
    kin = js["observers"]["kinematic"]
    assert kin["dynamic_all"]["mae_mrad"] > kin["normal_all"]["mae_mrad"]
