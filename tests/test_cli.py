import json

from click.testing import CliRunner
from tests.conftest import shared_path, turning_recording

from sideslip.cli import main
from sideslip.io import write_canonical


def test_info_and_evaluate_on_canonical(tmp_path):
    recs = [turning_recording(n=3000, seed=i, name=f"r{i}") for i in range(5)]
    d = tmp_path / "data"
    for r in recs:
        write_canonical(r, d / f"{r.meta.name}.parquet")
    runner = CliRunner()
    out = runner.invoke(main, ["info", str(d)])
    assert out.exit_code == 0, out.output
    assert "5 recording(s), 299.9 s" in out.output and "wheel speeds: yes" in out.output
    j = tmp_path / "r.json"
    out = runner.invoke(main, ["evaluate", "--observer", "kinematic", str(d), "--json", str(j)])
    assert out.exit_code == 0, out.output
    res = json.loads(j.read_text())
    assert res["observer"] == "kinematic"
    assert set(res["scenarios"]) == {"overall", "normal", "dynamic"}
    assert res["scenarios"]["overall"]["n"] > 0
    # tail errors and σ scores in the JSON and the printed table
    for s in res["scenarios"].values():
        assert {"mae_mrad", "rmse_mrad", "p95_mrad", "max_mrad", "n", "coverage_1sigma",
                "coverage_2sigma", "nll", "n_sigma"} <= set(s)
    ov = res["scenarios"]["overall"]
    assert ov["p95_mrad"] <= ov["max_mrad"]
    if ov["coverage_1sigma"] is not None:
        assert 0 <= ov["coverage_1sigma"] <= ov["coverage_2sigma"] <= 1 and ov["n_sigma"] > 0
    assert {"reliability", "noise_floor", "within_noise_floor", "n_seeds"} <= set(res)
    assert res["deterministic"] and "seeds" not in ov
    header = next(line for line in out.output.splitlines() if line.startswith("scenario"))
    assert header.split() == ["scenario", "MAE", "mrad", "RMSE", "mrad", "P95", "mrad", "max",
                              "mrad", "MAE", "deg", "n", "cov", "1σ", "cov", "2σ", "NLL"]
    overall = next(line for line in out.output.splitlines() if line.startswith("overall"))
    assert f"{ov['p95_mrad']:.2f}" in overall.split()
    assert "reference noise floor: sigma" in out.output


def test_errors_are_one_line_without_traceback(tmp_path):
    bad = tmp_path / "x.csv"
    bad.write_text("a,b\n1,2\n")
    out = CliRunner().invoke(main, ["info", str(bad)])
    assert out.exit_code == 1  # a failed run (2: a usage error)
    assert out.output.startswith("error: ") and "Traceback" not in out.output
    assert "mapping file" in out.output
    out = CliRunner().invoke(main, ["evaluate", "--observer", "nope", str(bad)])
    assert out.exit_code == 2 and "Error: Invalid value for '--observer'" in out.output


def test_info_on_race_log():
    p = shared_path("stanford-250lm")
    out = CliRunner().invoke(main, ["info", str(p)])
    assert out.exit_code == 0, out.output
    assert "550.0 s" in out.output and "100 Hz" in out.output
    assert "|ay|: max 1.69 g" in out.output


def test_train_estimate_file_round_trip_and_export(tmp_path):
    """estimate -> file -> read back gives exactly the β̂ the evaluation sees."""
    import numpy as np
    import onnx

    from sideslip.io.estimates import read_estimates
    from sideslip.observers import Monitored, load_observer

    d = tmp_path / "data"
    recs = [turning_recording(n=3000, seed=i, name=f"r{i}", v_mps=8 + 2 * i) for i in range(6)]
    for r in recs:
        write_canonical(r, d / f"{r.meta.name}.parquet")
    runner = CliRunner()
    model = tmp_path / "mlp.sideslip"
    out = runner.invoke(main, ["train", "--observer", "hybrid-mlp", "--train-preset", "quick", str(d),
                               "--out", str(model)])
    assert out.exit_code == 0, out.output
    obs = load_observer(model)
    assert obs.training_info["split"]["block_s"] == 30.0
    for suffix in ("parquet", "csv"):
        f = tmp_path / f"beta.{suffix}"
        out = runner.invoke(main, ["estimate", "--model", str(model), str(d), "--out", str(f)])
        assert out.exit_code == 0, out.output
        df = read_estimates(f)
        for r in recs:
            got = df[df["recording"] == r.meta.name]
            est = Monitored(obs).estimate(r)
            np.testing.assert_array_equal(got["beta_hat_rad"].to_numpy(), est.beta_rad)
            np.testing.assert_array_equal(got["valid"].to_numpy().astype(bool), est.valid)
    # a log without reference channels can be estimated too
    bare = recs[0].without("beta_ref_rad", "vx_ref_mps", "vy_ref_mps")
    write_canonical(bare, tmp_path / "bare.parquet")
    out = runner.invoke(main, ["estimate", "--model", str(model), str(tmp_path / "bare.parquet"),
                               "--out", str(tmp_path / "bare.csv")])
    assert out.exit_code == 0, out.output
    onnx_path = tmp_path / "mlp.onnx"
    out = runner.invoke(main, ["export", "--model", str(model), "--out", str(onnx_path)])
    assert out.exit_code == 0, out.output
    m = onnx.load(str(onnx_path))
    onnx.checker.check_model(m)
    assert [o.name for o in m.graph.output] == ["beta_rad", "valid", "sigma_rad"]
    lean = tmp_path / "mlp64.onnx"
    out = runner.invoke(main, ["export", "--model", str(model), "--out", str(lean),
                               "--dtype", "float64", "--no-validity", "--no-sigma"])
    assert out.exit_code == 0, out.output
    m = onnx.load(str(lean))
    assert [o.name for o in m.graph.output] == ["beta_rad"]
    assert m.graph.output[0].type.tensor_type.elem_type == onnx.TensorProto.DOUBLE
    out = runner.invoke(main, ["export", "--model", str(model), "--out", str(lean), "--sequence"])
    assert out.exit_code == 1 and "sequence=True exists for the hybrid GRU" in out.output
    out = runner.invoke(main, ["evaluate", "--model", str(model), str(d)])
    assert out.exit_code == 0 and "overall" in out.output


def test_evaluate_with_the_first_seconds_of_labels_only(tmp_path):
    for i in range(3):
        write_canonical(turning_recording(n=1000, seed=i, name=f"d{i}"),
                        tmp_path / "train" / f"d{i}.parquet")
    write_canonical(turning_recording(n=1000, seed=9, name="s"), tmp_path / "s.parquet")
    runner = CliRunner()
    out = runner.invoke(main, ["evaluate", "--observer", "kinematic", "--train",
                               str(tmp_path / "train"), "--labels", "30",
                               str(tmp_path / "s.parquet"), "--json", str(tmp_path / "r.json")])
    assert out.exit_code == 0, out.output
    assert "first 30 s of labelled driving" in out.output and "d0, d1[first 30 s]" in out.output
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["scenarios"]["overall"]["n"] > 0
    refused = runner.invoke(main, ["evaluate", "--observer", "kinematic", "--labels", "30",
                                   str(tmp_path / "s.parquet")])
    assert refused.exit_code != 0 and "--train" in refused.output
    too_many = runner.invoke(main, ["evaluate", "--observer", "kinematic", "--train",
                                    str(tmp_path / "train"), "--labels", "100",
                                    str(tmp_path / "s.parquet")])
    assert too_many.exit_code != 0 and "only 60.0 s of labelled driving" in too_many.output


def test_set_passes_constructor_keywords_and_refuses_unknown_ones(tmp_path):
    d = tmp_path / "data"
    for i in range(2):
        write_canonical(turning_recording(n=1500, seed=i, name=f"r{i}"), d / f"r{i}.parquet")
    runner = CliRunner()
    out = runner.invoke(main, ["train", "--observer", "ekf-dbm", str(d), "--out",
                               str(tmp_path / "m.sideslip"), "--set", "stiffness=scale",
                               "--set", "fit_max_evals=0", "--set", 'noise={"sigma_ay_mps2": 0.2}',
                               "--json", str(tmp_path / "m.json")])
    assert out.exit_code == 0, out.output
    desc = json.loads((tmp_path / "m.json").read_text())["description"]
    assert desc["config"]["stiffness"] == "scale" and desc["config"]["fit_max_evals"] == 0
    assert desc["params"]["sigma_ay_mps2"] == 0.2 and desc["fit"]["tuned"] is False
    bad = runner.invoke(main, ["train", "--observer", "ekf-dbm", str(d), "--out",
                               str(tmp_path / "b.sideslip"), "--set", "stifness=scale"])
    assert bad.exit_code != 0 and "unknown configuration ['stifness']" in bad.output
    assert "known: [" in bad.output and "'stiffness'" in bad.output
    own = runner.invoke(main, ["evaluate", "--observer", "hybrid-mlp", str(d), "--set",
                               "seed=3"])
    assert own.exit_code != 0 and "seed: use --train-seed or --n-seeds" in own.output
    form = runner.invoke(main, ["evaluate", "--observer", "kinematic", str(d), "--set", "x"])
    assert form.exit_code != 0 and "'x' is not KEY=VALUE" in form.output
