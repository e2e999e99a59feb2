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


def test_errors_are_one_line_without_traceback(tmp_path):
    bad = tmp_path / "x.csv"
    bad.write_text("a,b\n1,2\n")
    out = CliRunner().invoke(main, ["info", str(bad)])
    assert out.exit_code == 2
    assert out.output.startswith("error: ") and "Traceback" not in out.output
    assert "mapping file" in out.output
    out = CliRunner().invoke(main, ["evaluate", "--observer", "nope", str(bad)])
    assert out.exit_code == 2 and "error:" in out.output


def test_info_on_race_log():
    p = shared_path("stanford-250lm")
    out = CliRunner().invoke(main, ["info", str(p)])
    assert out.exit_code == 0, out.output
    assert "550.0 s" in out.output and "100 Hz" in out.output
    assert "|ay|: max 1.69 g" in out.output
