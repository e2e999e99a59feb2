"""Results over training seeds: medians, ranges and each seed's scores of known values."""

import json

import numpy as np
import pytest
from click.testing import CliRunner
from tests.conftest import turning_recording

from sideslip.cli import main
from sideslip.errors import ConfigError
from sideslip.evaluation import (
    SeededEvaluation,
    observer_seeds,
    over_seeds,
    score,
    seeded_config,
    split_recordings,
)
from sideslip.io import write_canonical
from sideslip.observers import Estimate


def test_median_and_range_of_known_values():
    objs = [{"mae_mrad": 1.0, "n": 10, "nll": None},
            {"mae_mrad": 3.0, "n": 10, "nll": -4.0},
            {"mae_mrad": 2.0, "n": 10, "nll": -6.0}]
    d = over_seeds(objs, (0, 1, 2))
    assert d["mae_mrad"] == 2.0 and d["range"]["mae_mrad"] == [1.0, 3.0]
    assert d["n"] == 10 and isinstance(d["n"], int)
    assert d["nll"] == pytest.approx(-5.0) and d["range"]["nll"] == [-6.0, -4.0]  # seeds with it
    assert [s["seed"] for s in d["seeds"]] == [0, 1, 2]
    assert [s["mae_mrad"] for s in d["seeds"]] == [1.0, 3.0, 2.0]
    even = over_seeds([{"p95_mrad": 1.0}, {"p95_mrad": 4.0}], (0, 1))
    assert even["p95_mrad"] == pytest.approx(2.5)
    nothing = over_seeds([{"nll": None}, {"nll": None}], (0, 1))
    assert nothing["nll"] is None and nothing["range"]["nll"] is None
    # one object: unchanged, no per-seed list
    assert over_seeds([{"mae_mrad": 1.5}], None) == {"mae_mrad": 1.5}
    with pytest.raises(ValueError):
        over_seeds(objs, (0, 1))


def test_seeds_of_learned_and_physics_observers():
    assert observer_seeds("hybrid-mlp", 3) == (0, 1, 2)
    assert observer_seeds("hybrid-gru", 1) == (0,)
    assert observer_seeds("kinematic", 3) is None and observer_seeds("ekf-dbm", 5) is None
    with pytest.raises(ConfigError, match="at least 1"):
        observer_seeds("hybrid-mlp", 0)
    assert seeded_config("hybrid-mlp", "quick", None, 4) == {"preset": "quick", "seed": 4}
    assert seeded_config("kinematic", "quick", None, None) == {}


def _recs() -> list:
    return [turning_recording(n=3000, v_mps=v, amplitude_rad=a, seed=i, name=f"r{i}")
            for i, (v, a) in enumerate([(10, 0.02), (20, 0.06)] * 3)]


def _offset_run(recs, split, offset_mrad: float):
    """β̂ = β_ref + offset, σ = 2 mrad: MAE = offset; coverage 1σ = 1 if offset < 2 else 0."""
    ests = [Estimate(r.t_s, r["beta_ref_rad"] + offset_mrad * 1e-3, np.full(len(r), 2e-3))
            for r in recs]
    return score("offset", split, ests, timings={"fit_s": 1.0, "estimate_s": 0.5,
                                                 "estimate_samples_per_s": 100.0})


def test_seeded_evaluation_of_known_offsets():
    recs = _recs()
    sp = split_recordings(recs)
    runs = tuple(_offset_run(recs, sp, k) for k in (1.0, 3.0, 1.5))
    res = SeededEvaluation("offset", (0, 1, 2), runs)
    ov = res.scenario("overall")
    assert ov["mae_mrad"] == pytest.approx(1.5)
    assert ov["range"]["mae_mrad"] == pytest.approx([1.0, 3.0])
    assert ov["coverage_1sigma"] == 1.0 and ov["range"]["coverage_1sigma"] == [0.0, 1.0]
    assert [s["seed"] for s in ov["seeds"]] == [0, 1, 2] and len(ov["seeds"]) == 3
    assert res.median_index == 2 and res.seed_info()["median_seed"] == 2
    assert all(b["mae_mrad"] == pytest.approx(1.5) and len(b["seeds"]) == 3 for b in res.bins())
    assert all(s["mae_mrad"] == pytest.approx(1.5) for s in res.segments())
    seg = runs[0].segments[0]
    assert res.segment(seg)["range"]["mae_mrad"] == pytest.approx([1.0, 3.0])
    assert res.segment(None)["n"] == 0
    assert res.timings()["fit_s"] == pytest.approx(3.0)
    assert len(res.timings()["per_seed"]) == 3
    rel = res.reliability()
    assert rel is not None and len(rel["seeds"]) == 3 and len(rel["range"]) == len(rel["nominal"])
    d = res.to_dict()
    assert d["n_seeds"] == 3 and d["seed_values"] == [0, 1, 2] and not d["deterministic"]
    assert d["scenarios"]["overall"]["mae_mrad"] == pytest.approx(1.5)
    json.dumps(d, allow_nan=False)
    with pytest.raises(ValueError):
        SeededEvaluation("offset", (0, 1), runs)


def test_a_deterministic_observer_has_no_per_seed_list():
    recs = _recs()
    res = SeededEvaluation("physics", None, (_offset_run(recs, split_recordings(recs), 1.0),))
    ov = res.scenario("overall")
    assert "seeds" not in ov and "range" not in ov and ov["mae_mrad"] == pytest.approx(1.0)
    assert res.seed_info() == {"n_seeds": 1, "seed_values": None, "deterministic": True,
                               "median_seed": None}
    assert "seeds" not in res.bins()[0]


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory):
    d = tmp_path_factory.mktemp("seeds") / "data"
    for r in [turning_recording(n=3000, seed=i, name=f"r{i}", v_mps=8 + 2 * i)
              for i in range(6)]:
        write_canonical(r, d / f"{r.meta.name}.parquet")
    return d


def test_evaluate_over_two_seeds_prints_median_and_range(logs, tmp_path):
    j = tmp_path / "mlp.json"
    out = CliRunner().invoke(main, ["evaluate", "--observer", "hybrid-mlp", "--train-preset", "quick",
                                    "--n-seeds", "2", str(logs), "--json", str(j)])
    assert out.exit_code == 0, out.output
    res = json.loads(j.read_text())
    assert res["n_seeds"] == 2 and res["seed_values"] == [0, 1]
    for scen in ("overall", "normal", "dynamic"):
        s = res["scenarios"][scen]
        assert [x["seed"] for x in s["seeds"]] == [0, 1]
        if s["n"] == 0:
            assert s["mae_mrad"] is None and s["range"]["mae_mrad"] is None
            continue
        lo, hi = s["range"]["mae_mrad"]
        assert lo <= s["mae_mrad"] <= hi
        assert s["mae_mrad"] == pytest.approx(np.median([x["mae_mrad"] for x in s["seeds"]]))
    # the two seeds train different networks
    a, b = res["scenarios"]["overall"]["seeds"]
    assert a["mae_mrad"] != b["mae_mrad"]
    assert res["scenarios"]["overall"]["n"] > 0
    assert "training seeds 0, 1" in out.output
    lo, hi = res["scenarios"]["overall"]["range"]["mae_mrad"]
    assert f"[{lo:.2f}–{hi:.2f}]" in out.output


def test_evaluate_seeds_with_a_physics_observer_or_a_model(logs, tmp_path):
    j = tmp_path / "kin.json"
    out = CliRunner().invoke(main, ["evaluate", "--observer", "kinematic", "--n-seeds", "3",
                                    str(logs), "--json", str(j)])
    assert out.exit_code == 0, out.output
    assert "kinematic is deterministic" in out.output
    res = json.loads(j.read_text())
    assert res["deterministic"] and res["n_seeds"] == 1
    assert "seeds" not in res["scenarios"]["overall"]
    out = CliRunner().invoke(main, ["evaluate", "--model", str(j), "--n-seeds", "2", str(logs)])
    assert out.exit_code == 1 and "--n-seeds 2" in out.output and "trained already" in out.output
