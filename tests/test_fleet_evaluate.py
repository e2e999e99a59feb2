"""``sideslip evaluate`` drive by drive: the pooled result equals the one-run evaluate's."""

import json
import re
import shutil
from pathlib import Path

import pyarrow.csv as pcsv
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from tests.conftest import turning_recording

from sideslip.cli import main
from sideslip.commands.fleet_evaluate import DRIVE_COLUMNS
from sideslip.io import write_canonical

#: Keys of the fleet's JSON beside evaluate's.
FLEET_KEYS = ("drives", "drive_counts", "per_drive_table")


def _fleet(folder: Path, seeds: range) -> list[Path]:
    """Simulated drives of different lengths, speeds and steering amplitudes (normal and
    dynamic blocks) as canonical Parquet files in ``folder``."""
    return [write_canonical(turning_recording(n=2000 + 250 * (i % 4), seed=i, name=f"r{i}",
                                              v_mps=8 + 2 * (i % 4),
                                              amplitude_rad=0.02 + 0.02 * (i % 4)),
                            folder / f"r{i}.parquet") for i in seeds]


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> tuple[Path, Path]:
    """A quick hybrid MLP trained on a fleet of four drives (5 s blocks), and that fleet."""
    root = tmp_path_factory.mktemp("fleet_eval")
    logs, model = root / "logs", root / "mlp.sideslip"
    _fleet(logs, range(4))
    out = CliRunner().invoke(main, ["train", "--observer", "hybrid-mlp", "--train-preset", "quick",
                                    "--block-s", "5", str(logs), "--out", str(model)])
    assert out.exit_code == 0, out.output
    return model, logs


def _evaluate(*args: str, code: int = 0) -> str:
    out = CliRunner().invoke(main, ["evaluate", *args])
    assert out.exit_code == code, out.output
    return out.output


def _scores(path: Path) -> dict:
    """The JSON of an evaluation without its timings and the fleet's own keys."""
    d = json.loads(path.read_text())
    return {k: v for k, v in d.items() if k not in ("timings", *FLEET_KEYS)}


def _in_process(tmp_path: Path, *args: str) -> dict:
    _evaluate(*args, "--json", str(tmp_path / "in_process.json"))
    want = _scores(tmp_path / "in_process.json")
    c, s = want["counts"], want["scenarios"]
    assert c["n_scored"] > 0 and s["normal"]["n"] > 0 and s["dynamic"]["n"] > 0
    assert want["noise_floor"]["sigma_mrad"] is not None and want["bins"]
    return want


def test_pooled_fleet_result_equals_evaluate_and_the_rows_add_up(tmp_path, trained):
    model, logs = trained
    want = _in_process(tmp_path, "--model", str(model), str(logs))
    assert want["reliability"] is not None and want["counts"]["n_guard"] > 0
    output = _evaluate("--model", str(model), str(logs), "--per-drive", str(tmp_path / "t.csv"),
                       "--json", str(tmp_path / "fleet.json"))
    assert _scores(tmp_path / "fleet.json") == want
    assert f"scored {want['counts']['n_scored']} samples" in output
    rows = pcsv.read_csv(tmp_path / "t.csv").to_pylist()
    assert [r["drive"] for r in rows] == ["r0", "r1", "r2", "r3"]
    assert list(rows[0]) == list(DRIVE_COLUMNS)
    assert sum(r["n"] for r in rows) == want["scenarios"]["overall"]["n"]
    assert sum(r["n_dynamic"] for r in rows) == want["scenarios"]["dynamic"]["n"]
    assert sum(r["n_guard"] for r in rows) == want["counts"]["n_guard"]
    assert sum(r["n_blocks"] for r in rows) == want["scenarios"]["overall"]["n_blocks"]
    assert sum(r["n_samples"] for r in rows) == 2000 + 2250 + 2500 + 2750
    doc = json.loads((tmp_path / "fleet.json").read_text())
    assert doc["drive_counts"] == {"scored": 4, "failed": 0}
    assert [r["n"] for r in doc["drives"]] == [r["n"] for r in rows]


def test_a_drives_row_is_that_drive_evaluated_alone(tmp_path, trained):
    model, _ = trained
    other = tmp_path / "other"
    drives = _fleet(other, range(4, 7))  # not trained on: every sample may be scored
    _evaluate("--model", str(model), "--split", "all", str(other), "--per-drive",
              str(tmp_path / "t.parquet"))
    rows = {r["drive"]: r for r in pq.read_table(tmp_path / "t.parquet").to_pylist()}
    for p in drives:
        _evaluate("--model", str(model), "--split", "all", str(p), "--json",
                  str(tmp_path / "one.json"))
        alone = json.loads((tmp_path / "one.json").read_text())
        o = alone["scenarios"]["overall"]
        assert o["n"] == alone["counts"]["n_scored"] > 0
        got = rows[p.stem]
        assert got["status"] == "scored" and got["reason"] is None
        for k in ("n", "mae_mrad", "rmse_mrad", "p95_mrad", "max_mrad", "bias_mrad",
                  "coverage_1sigma", "coverage_2sigma", "nll", "n_sigma", "n_blocks"):
            assert got[k] == o[k], k
        assert got["noise_sigma_mrad"] == alone["noise_floor"]["sigma_mrad"]
        assert got["mae_normal_mrad"] == alone["scenarios"]["normal"]["mae_mrad"]
    # its training data scored in full would count training samples: refused
    output = _evaluate("--model", str(model), "--split", "all", str(trained[1]),
                       "--per-drive", str(tmp_path / "x.csv"), code=1)
    assert "training samples" in output
    # one of its drives on its own too, and in the single command alike
    one = sorted(p for p in Path(trained[1]).rglob("*") if p.is_file())[0]
    output = _evaluate("--model", str(model), "--split", "all", str(one), code=1)
    assert "training samples" in output


def test_a_bad_drive_is_reported_and_the_others_scored(tmp_path):
    logs, good = tmp_path / "logs", tmp_path / "good"
    for p in _fleet(logs, range(1, 4)):
        good.mkdir(exist_ok=True)
        shutil.copy(p, good / p.name)
    (logs / "broken.parquet").write_bytes(b"PAR1 not a parquet file")
    physics = ("--observer", "ekf-dbm", "--split", "all")
    want = _in_process(tmp_path, *physics, str(good))
    output = _evaluate(*physics, str(logs), "--per-drive", str(tmp_path / "t.csv"), "--json",
                       str(tmp_path / "fleet.json"), code=1)
    assert re.search(r"failed: \S*broken\.parquet: \w+", output)
    got = _scores(tmp_path / "fleet.json")
    assert {**got, "data": want["data"]} == want  # the good drives, as evaluate scores them
    assert want["trained_on"].startswith("nothing")
    doc = json.loads((tmp_path / "fleet.json").read_text())
    assert doc["drive_counts"] == {"scored": 3, "failed": 1}
    bad = [r for r in doc["drives"] if r["status"] == "failed"]
    assert [r["drive"] for r in bad] == ["broken"] and "broken.parquet" in bad[0]["reason"]
    rows = pcsv.read_csv(tmp_path / "t.csv").to_pylist()
    assert [r["status"] for r in rows] == ["failed", "scored", "scored", "scored"]


def test_what_a_fleet_refuses_and_one_log_as_before(tmp_path, trained):
    model, logs = trained
    _fleet(tmp_path / "logs", range(2))
    fleet = str(tmp_path / "logs")
    # fitting on the fleet's train split is `sideslip train`'s
    assert "--split all" in _evaluate("--observer", "ekf-dbm", fleet, "--per-drive",
                                      str(tmp_path / "t.csv"), code=1)
    assert "--model" in _evaluate("--observer", "hybrid-mlp", "--split", "all", fleet,
                                  "--per-drive", str(tmp_path / "t.csv"), code=1)
    assert ".csv or .parquet" in _evaluate("--model", str(model), fleet, "--per-drive",
                                           str(tmp_path / "t.txt"), code=1)
    assert "does not exist" in _evaluate("--model", str(model), str(tmp_path / "nope"), code=2)
    assert "more than once" in _evaluate("--model", str(model), str(logs / "r0.parquet"),
                                         str(logs / "r*.parquet"), code=1)
    # several LOGS, or a glob, without --per-drive: pooled over them
    _evaluate("--model", str(model), str(logs / "r0.parquet"), str(logs / "r1.parquet"),
              "--json", str(tmp_path / "two.json"))
    _evaluate("--model", str(model), str(logs / "r[01].parquet"), "--json",
              str(tmp_path / "glob.json"))
    two, glob = _scores(tmp_path / "two.json"), _scores(tmp_path / "glob.json")
    assert {**two, "data": ""} == {**glob, "data": ""}
    assert two["counts"]["n_part"] > 0


@pytest.mark.slow
def test_two_local_workers_give_the_in_process_result(tmp_path, trained):
    pytest.importorskip("dask.distributed", reason="the fleet extra (dask) is not installed")
    model, logs = trained
    want = _in_process(tmp_path, "--model", str(model), str(logs))
    (tmp_path / "wd").mkdir()
    _evaluate("--model", str(model), str(logs), "--workers", "2", "--per-drive",
              str(tmp_path / "t.csv"), "--json", str(tmp_path / "fleet.json"), "--work-dir",
              str(tmp_path / "wd"))
    assert _scores(tmp_path / "fleet.json") == want
    assert not list((tmp_path / "wd").iterdir())  # the drives' scored samples are removed
    assert len(pcsv.read_csv(tmp_path / "t.csv").to_pylist()) == 4


@pytest.mark.slow
def test_scheduler_and_worker_started_with_dasks_own_commands(tmp_path, trained,
                                                              dask_scheduler):
    model, logs = trained
    _evaluate("--model", str(model), str(logs), "--scheduler", dask_scheduler, "--per-drive",
              str(tmp_path / "t.csv"), "--json", str(tmp_path / "fleet.json"))
    assert _scores(tmp_path / "fleet.json") == _in_process(tmp_path, "--model", str(model),
                                                            str(logs))


def test_an_unreadable_drive_stops_the_test_split_of_a_model(tmp_path, trained):
    model, logs = trained
    bad = tmp_path / "logs"
    shutil.copytree(logs, bad)
    (bad / "r1.parquet").write_bytes(b"PAR1 not a parquet file")
    out = _evaluate("--model", str(model), str(bad), "--per-drive", str(tmp_path / "t.csv"),
                    code=1)
    assert "r1.parquet" in out and "test split" in out
