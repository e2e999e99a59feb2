"""``sideslip estimate --out DIR/``: one file per drive, atomic, resumable, on Dask or not."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from tests.conftest import turning_recording

from sideslip.cli import main
from sideslip.commands import estimate
from sideslip.commands.fleet import PARTIAL_SUFFIX, drive_paths, load_model
from sideslip.io import write_canonical
from sideslip.io.estimates import read_estimates
from sideslip.observers import Monitored, make_observer

OBSERVER = ["--observer", "ekf-dbm"]


def _fleet(folder: Path, n: int, samples: int = 1500) -> list[Path]:
    """``n`` simulated drives as canonical Parquet files in ``folder``."""
    return [write_canonical(turning_recording(n=samples, seed=i, name=f"r{i}", v_mps=8 + i),
                            folder / f"r{i}.parquet") for i in range(n)]


def _run(*args: str) -> tuple[int, str]:
    out = CliRunner().invoke(main, ["estimate", *OBSERVER, *args])
    return out.exit_code, out.output


def _summary(folder: Path) -> dict[str, dict]:
    return {d["drive"]: d for d in json.loads((folder / "summary.json").read_text())["drives"]}


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.parquet"))}


def test_drives_equal_the_single_drive_estimate_and_a_bad_drive_is_reported(tmp_path):
    logs = tmp_path / "logs"
    drives = _fleet(logs, 3)
    (logs / "broken.parquet").write_bytes(b"PAR1 not a parquet file")
    code, output = _run(str(logs), "--out", str(tmp_path / "out") + "/")
    assert code == 1, output  # a failed drive makes the exit status non-zero …
    summary = _summary(tmp_path / "out")
    assert summary["broken"]["status"] == "failed" and "broken.parquet" in summary["broken"]["reason"]
    assert "broken: FAILED" in output
    assert {k: v["status"] for k, v in summary.items() if k != "broken"} == dict.fromkeys(
        ["r0", "r1", "r2"], "done")  # … and does not stop the others
    assert not (tmp_path / "out" / "broken.parquet").exists()
    for p in drives:
        single = tmp_path / f"single-{p.name}"
        estimate(p, out_path=single, observer_name="ekf-dbm")
        assert (tmp_path / "out" / p.name).read_bytes() == single.read_bytes()
        got = read_estimates(tmp_path / "out" / p.name)
        rec = turning_recording(n=1500, seed=int(p.stem[1:]), name=p.stem, v_mps=8 + int(p.stem[1:]))
        want = Monitored(make_observer("ekf-dbm", "stadtpilot-a6")).estimate(rec)
        np.testing.assert_array_equal(got["beta_hat_rad"].to_numpy(), want.beta_rad)
        assert summary[p.stem]["n_samples"] == len(got) == 1500


def test_inputs_expand_to_drives_and_one_log_to_a_file_stays_as_before(tmp_path):
    logs = tmp_path / "logs"
    drives = _fleet(logs, 3)
    (logs / "notes.txt").write_text("not a log")
    assert drive_paths([logs]) == drives
    assert drive_paths([str(logs / "r[02].parquet")]) == [drives[0], drives[2]]
    code, output = _run(str(drives[0]), str(drives[1]), "--out", str(tmp_path / "two"))
    assert code == 0, output
    assert sorted(_files(tmp_path / "two")) == ["r0.parquet", "r1.parquet"]
    code, output = _run(str(logs), "--out", str(tmp_path / "all.parquet"))  # one file
    assert code == 0 and "3 recording(s), 4500 samples" in output
    assert sorted(set(read_estimates(tmp_path / "all.parquet")["recording"])) == ["r0", "r1", "r2"]
    code, output = _run(str(logs), "--out", str(tmp_path / "x.parquet"), "--workers", "2")
    assert code == 1 and "--out DIR/" in output


def test_resume_skips_done_drives_and_overwrite_redoes_them(tmp_path):
    logs, out = tmp_path / "logs", tmp_path / "out"
    _fleet(logs, 3)
    assert _run(str(logs), "--out", f"{out}/")[0] == 0
    mtimes = {p.name: p.stat().st_mtime_ns for p in out.glob("*.parquet")}
    (out / "r1.parquet").unlink()
    code, output = _run(str(logs), "--out", f"{out}/")
    assert code == 0 and "2 done before (skipped)" in output
    assert {k: v["status"] for k, v in _summary(out).items()} == {
        "r0": "skipped", "r1": "done", "r2": "skipped"}
    assert _summary(out)["r0"]["n_samples"] == 1500
    for name in ("r0.parquet", "r2.parquet"):
        assert (out / name).stat().st_mtime_ns == mtimes[name]
    other = CliRunner().invoke(main, ["estimate", "--observer", "kinematic", str(logs),
                                      "--out", f"{out}/"])
    assert other.exit_code == 1 and "another run" in other.output  # not mixed with ekf-dbm's
    assert _run(str(logs), "--out", f"{out}/", "--overwrite")[0] == 0
    assert all(v["status"] == "done" for v in _summary(out).values())
    for name in ("r0.parquet", "r2.parquet"):
        assert (out / name).stat().st_mtime_ns != mtimes[name]
    (out / "r0.parquet").write_bytes(b"not what the command writes")
    assert _run(str(logs), "--out", f"{out}/")[0] == 0
    assert _summary(out)["r0"]["status"] == "done" and len(read_estimates(out / "r0.parquet")) == 1500


@pytest.mark.slow
def test_two_local_workers_write_the_same_files_as_in_process(tmp_path):
    pytest.importorskip("dask.distributed", reason="the fleet extra (dask) is not installed")
    logs = tmp_path / "logs"
    _fleet(logs, 4)
    assert _run(str(logs), "--out", f"{tmp_path / 'here'}/")[0] == 0
    code, output = _run(str(logs), "--out", f"{tmp_path / 'dask'}/", "--workers", "2")
    assert code == 0, output
    assert _files(tmp_path / "dask") == _files(tmp_path / "here")
    assert len(_files(tmp_path / "here")) == 4


@pytest.mark.slow
def test_a_trained_model_over_a_fleet_in_process_and_on_two_workers(tmp_path):
    pytest.importorskip("dask.distributed", reason="the fleet extra (dask) is not installed")
    logs, model = tmp_path / "logs", tmp_path / "mlp.sideslip"
    drives = _fleet(logs, 3, samples=2000)
    out = CliRunner().invoke(main, ["train", "--observer", "hybrid-mlp", "--train-preset", "quick",
                                    str(logs), "--out", str(model)])
    assert out.exit_code == 0, out.output
    runner = CliRunner()
    for where, extra in (("here", []), ("dask", ["--workers", "2"])):
        out = runner.invoke(main, ["estimate", "--model", str(model), str(logs), "--out",
                                   f"{tmp_path / where}/", *extra])
        assert out.exit_code == 0, out.output
    assert _files(tmp_path / "dask") == _files(tmp_path / "here")
    for p in drives:
        single = tmp_path / f"single-{p.name}"
        out = runner.invoke(main, ["estimate", "--model", str(model), str(p), "--out", str(single)])
        assert out.exit_code == 0, out.output
        assert (tmp_path / "here" / p.name).read_bytes() == single.read_bytes()
    # a worker reads the artifact once, and again only where the file changed
    assert load_model(model) is load_model(str(model))
    before = load_model(model)
    os.utime(model, ns=(model.stat().st_atime_ns, model.stat().st_mtime_ns + 1_000_000))
    assert load_model(model) is not before


@pytest.mark.slow
def test_killed_run_resumes_to_the_uninterrupted_files(tmp_path):
    logs, out = tmp_path / "logs", tmp_path / "out"
    _fleet(logs, 8, samples=4000)
    assert _run(str(logs), "--out", f"{tmp_path / 'ref'}/")[0] == 0
    cmd = [sys.executable, "-m", "sideslip.cli", "estimate", *OBSERVER, str(logs), "--out", f"{out}/"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not list(out.glob("r*.parquet")) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done_before = sorted(p.name for p in out.glob("r*.parquet"))
    assert 1 <= len(done_before) < 8, "the run was not killed mid-way"
    # a temporary file a killed writer left behind does not count as done
    (out / f".r7.{'0' * 32}{PARTIAL_SUFFIX}").write_bytes(b"half a file")
    rerun = subprocess.run(cmd, capture_output=True, text=True)
    assert rerun.returncode == 0, rerun.stderr
    assert _files(out) == _files(tmp_path / "ref")
    assert not [p for p in out.iterdir() if p.name.endswith(PARTIAL_SUFFIX)]
    statuses = {k: v["status"] for k, v in _summary(out).items()}
    assert sorted(k for k, s in statuses.items() if s == "skipped") == [n[:-8] for n in done_before]
    assert all(s in ("done", "skipped") for s in statuses.values())


@pytest.mark.slow
def test_scheduler_and_worker_started_with_dasks_own_commands(tmp_path, dask_scheduler):
    logs = tmp_path / "logs"
    _fleet(logs, 3)
    code, output = _run(str(logs), "--out", f"{tmp_path / 'remote'}/", "--scheduler",
                        dask_scheduler)
    assert code == 0, output
    assert _run(str(logs), "--out", f"{tmp_path / 'here'}/")[0] == 0
    assert _files(tmp_path / "remote") == _files(tmp_path / "here")
    assert len(_files(tmp_path / "here")) == 3
