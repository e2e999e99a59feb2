"""Every command line of README.md and the site's pages (docs/*.md) runs in a test: the ones
of the sections other tests run as written are named in :data:`SECTIONS_ELSEWHERE` and
:data:`LINES_ELSEWHERE`; this module runs every other one, in page order, in a scratch folder
laid out as the pages assume (tests/docs_layout.py, shared with benchmarks/docs_commands.py,
which runs them all as written), and checks that each exits 0 and writes what it says
(:data:`tests.docs_layout.WRITES`). A line too heavy for the suite runs with the reduction
written next to it in :data:`RUN_HERE`, with its reason: options appended (click takes an
option's last value, so they override the line's own) or words swapped, which shrink the
work and leave what the line does as it is. A line added to a page that no test runs fails
:func:`test_every_command_line_is_run_by_a_test`."""

from __future__ import annotations

import json
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner
from tests.conftest import DASK_SCHEDULER_ARGS, DASK_WORKER_ARGS, shared_path
from tests.docs_blocks import ROOT, bash_commands
from tests.docs_layout import (
    N_FLEET,
    N_GLOB,
    PRINTS,
    WRITES,
    clear_outputs,
    for_host,
    lay_out,
    line_text,
    missing_outputs,
    needs_shared,
)

import sideslip.io as sio
from sideslip.cli import main
from sideslip.vehicle import get_vehicle

PAGES = ["README.md", *sorted(p.name for p in (ROOT / "docs").glob("*.md"))]

#: Sections whose command lines other tests run as written, in order, in a folder of their own.
SECTIONS_ELSEWHERE: dict[tuple[str, str], str] = {
    ("own-car.md", "Your own car in five commands"): "tests/test_docs_own_car.py",
    ("deployment.md", "From a raw log to β̂, one sample at a time"):
        "tests/test_docs_own_car.py",
    ("logs.md", "CAN logs with a DBC"): "tests/test_docs_bus_logs.py",
    ("logs.md", "ROS 2 bags"): "tests/test_docs_bus_logs.py",
    ("logs.md", "Live on the bus"): "tests/test_live.py",
}
#: Single lines another test or CI runs (``FILE::TEST``, or ``.ci/run``), and how.
LINES_ELSEWHERE: dict[str, tuple[str, str]] = {
    "python -m pip install -e .[all]": (
        "tests/test_docs.py::test_the_readme_set_up_commands_are_the_ones_ci_runs",
        "the first step of .ci/run (which that test holds to the README's line)"),
    "python -m pytest -q": (
        "tests/test_docs.py::test_the_readme_set_up_commands_are_the_ones_ci_runs",
        "the test step of .ci/run"),
    "mkdocs build --strict": (
        "tests/test_docs.py::test_the_readme_set_up_commands_are_the_ones_ci_runs",
        "the site step of .ci/run"),
    "pip install -e .[fleet]": (
        "tests/test_docs_commands.py::test_every_command_line_is_run_by_a_test",
        "not run (a test installs nothing): the fleet extra is part of `all`, which .ci/run "
        "installs (checked there)"),
    "sideslip benchmark --data-preset quick": (
        "tests/test_benchmark.py::test_quick_benchmark_writes_report",
        "as written, with --out and --cache in the test's folder"),
    "sideslip benchmark": (
        "tests/test_benchmark.py::test_quick_benchmark_writes_report",
        "REDUCED with --data-preset quick (the paper preset's 1.03 M samples take 12-14 min on "
        "2 cores; benchmarks/docs_commands.py runs it as written): then it is the line above"),
}

#: How many ME227 logs (of 49, sorted by name) the scratch ../shared/data/me227-2021 links:
#: the EKF's fit, the MLP's training, the grid search and the report of its lines scale with
#: the logs, ~1 h of driving (the EKF-DBM fit alone: 3 min on 2 cores). Enough for
#: --split-by files (one held out).
ME227_FILES = 4
#: The scheduler of the session's cluster in a swapped line (tests/conftest.py::dask_scheduler).
SCHEDULER = "{scheduler}"


@dataclass(frozen=True)
class Run:
    """How this module runs a line: ``append``: options added at the end (they win over the
    line's own); ``swap``: (words of the line, words instead); ``writes``: what it writes
    then, where not :data:`~tests.docs_layout.WRITES`'s; ``why``: the reason (empty: the
    line runs as written)."""

    why: str = ""
    append: tuple[str, ...] = ()
    swap: tuple[tuple[str, str], ...] = ()
    writes: tuple[str, ...] | None = None

    def argv(self, line: str, scheduler: str = "") -> list[str]:
        text = f" {line} "
        for old, new in self.swap:
            assert f" {old} " in text, f"{line!r} has no {old!r} to swap"
            text = text.replace(f" {old} ", f" {new} ")
        return [w.replace(SCHEDULER, scheduler) for w in (*text.split(), *self.append)]


QUICK = ("--train-preset", "quick")
KINEMATIC = ("--observers", "kinematic")
SHARED_CLUSTER = ("the session's Dask cluster (tests/conftest.py::dask_scheduler, started with "
                  "the page's dask lines below): the same Dask path without starting two more "
                  "worker processes (~20 s each on 2 cores)")
TRAINING = "the paper preset trains 30+ epochs (minutes); quick: a few"
REPORT = ("every observer trains 3 seeds (the hybrid TCN and GRU for minutes each); the "
          "kinematic one makes the same report, figures and results.json")

#: Every line this module runs, page by page, and how (the ME227 lines: on ME227_FILES logs).
RUN_HERE: dict[str, Run] = {
    # README.md and docs/benchmark.md (the same lines)
    "sideslip benchmark --data ../shared/data/stanford-250lm": Run(REPORT, KINEMATIC),
    "sideslip benchmark --data ../shared/data/me227-2021 --split-by files": Run(
        REPORT, KINEMATIC),
    "sideslip benchmark --data my_logs/ --mapping my.toml --vehicle my-car.toml": Run(
        REPORT, KINEMATIC),
    # docs/commands.md
    "sideslip info ../shared/data/stanford-250lm": Run(),
    "sideslip evaluate --observer kinematic ../shared/data/stanford-250lm --json r.json": Run(),
    "sideslip evaluate --observer ekf-dbm ../shared/data/me227-2021": Run(
        "the EKF's noise tuning (3 starts × up to 600 Nelder-Mead evaluations) takes minutes; "
        "one start of 10 evaluations fits and scores the same way",
        ("--set", "fit_max_evals=10", "--set", "fit_starts=1")),
    "sideslip train --observer hybrid-mlp ../shared/data/me227-2021 --out mlp.sideslip": Run(
        TRAINING, QUICK),
    "sideslip evaluate --model mlp.sideslip ../shared/data/me227-2021": Run(),
    "sideslip evaluate --observer hybrid-mlp --train day1/ day2/ --mapping my.toml": Run(
        TRAINING, QUICK),
    "sideslip train --observer hybrid-mlp my_log/ --mapping my.toml --inputs "
    "ay_mps2,yaw_rate_radps,speed_mps,steer_angle_rad --out m.sideslip": Run(TRAINING, QUICK),
    "sideslip identify my_log/ --mapping my.toml --vehicle my-car.toml --out car.toml": Run(),
    "sideslip estimate --model mlp.sideslip my_drive.parquet --out beta.parquet": Run(),
    "sideslip export --model mlp.sideslip --format onnx --out mlp.onnx": Run(),
    "sideslip benchmark --train day1/ --data day2/ --mapping my.toml": Run(REPORT, KINEMATIC),
    "sideslip tune ../shared/data/me227-2021 --grid "
    "stage1=16-32-64-128,32-64-128;stage2=32-16,16": Run(
        "4 grid points × a paper-preset training; one point, quick, searches the same way",
        (*QUICK, "--n-trials", "1")),
    "sideslip simulate --data-preset paper --out data/": Run(
        "the paper set (1.03 M samples) takes minutes to simulate; quick: 45 k",
        ("--data-preset", "quick"), writes=("data/quick-seed0/",)),
    "sideslip simulate --data-preset paper --repeat 10 --out data/": Run(
        "10 paper sets; two quick ones write the same K× folder",
        ("--data-preset", "quick", "--repeat", "2"), writes=("data/quick-seed0-x2/",)),
    "sideslip plot-dataset data/paper-seed0 --out plots/": Run(
        "the set the reduced simulate line above wrote", swap=(("data/paper-seed0",
                                                                 "data/quick-seed0"),)),
    # docs/fleet.md
    "sideslip estimate --model M fleet/ --out estimates/": Run(),
    "sideslip estimate --observer ekf-dbm logs/2026-*.parquet --out estimates/": Run(),
    "sideslip evaluate --model M fleet/ --per-drive drives.csv": Run(),
    "sideslip train --observer hybrid-mlp fleet/ --stream --out M": Run(TRAINING, QUICK),
    "sideslip estimate --model M fleet/ --out estimates/ --workers 2": Run(
        SHARED_CLUSTER, swap=(("--workers 2", f"--scheduler {SCHEDULER}"),)),
    "dask scheduler --port 8786 &": Run(
        "run by tests/conftest.py::dask_scheduler (once per session, also for "
        "tests/test_fleet*.py): a free port (8786 may be taken by another run), this host, no "
        "dashboard", swap=(("8786", "0"), ("&", "")),
        append=("--no-dashboard", "--host", "127.0.0.1")),
    "dask worker tcp://HOST:8786 --nworkers 2 --nthreads 1 &": Run(
        "run by tests/conftest.py::dask_scheduler: at the scheduler's address, one worker "
        "process (a second costs ~20 s of start), no dashboard",
        ("--nworkers", "1", "--no-dashboard"), swap=(("tcp://HOST:8786", SCHEDULER),
                                                      ("&", ""))),
    "sideslip estimate --model M fleet/ --out estimates/ --scheduler tcp://HOST:8786": Run(
        "the session's cluster's address", swap=(("tcp://HOST:8786", SCHEDULER),)),
    "sideslip evaluate --model M fleet/ --per-drive drives.parquet --scheduler "
    "tcp://HOST:8786": Run("the session's cluster's address",
                           swap=(("tcp://HOST:8786", SCHEDULER),)),
    "sideslip train --observer hybrid-mlp fleet/ --out M --workers 2": Run(
        f"{TRAINING}; {SHARED_CLUSTER}", QUICK,
        swap=(("--workers 2", f"--scheduler {SCHEDULER}"),)),
    # docs/logs.md, "Bring your own log"
    "sideslip info my_log.csv --mapping my_mapping.toml": Run(),
    "sideslip evaluate --observer kinematic my_log.csv --mapping my_mapping.toml --vehicle "
    "my-car.toml": Run(),
}


def _page_lines(page: str) -> list[str]:
    return [line_text(argv) for argv in bash_commands(page)]


def _elsewhere(page: str) -> set[str]:
    return {line_text(argv) for (p, title), _ in SECTIONS_ELSEWHERE.items() if p == page
            for argv in bash_commands(p, title)}


def test_every_command_line_is_run_by_a_test():
    everywhere = set()
    for page in PAGES:
        lines = _page_lines(page)
        everywhere |= set(lines)
        unrun = [ln for ln in lines if ln not in _elsewhere(page) and ln not in LINES_ELSEWHERE
                 and ln not in RUN_HERE]
        assert not unrun, (f"{page}: no test runs {unrun}: add each to RUN_HERE of "
                           "tests/test_docs_commands.py (with its reduction and reason, if any) "
                           "and what it writes to WRITES of tests/docs_layout.py")
    # no entry for a line no page has any more
    assert not (set(RUN_HERE) | set(LINES_ELSEWHERE)) - everywhere, sorted(
        (set(RUN_HERE) | set(LINES_ELSEWHERE)) - everywhere)
    # the tests named exist and hold the section they run
    for (page, title), test in SECTIONS_ELSEWHERE.items():
        assert title in (ROOT / test).read_text(), f"{test} does not run {page}: {title!r}"
    for line, (test, _) in LINES_ELSEWHERE.items():
        file, name = test.split("::")
        source = (ROOT / file).read_text()
        m = re.search(rf"^def {name}\(.*?(?=^def |^@|\Z)", source, re.MULTILINE | re.DOTALL)
        assert m, test
        if line.startswith("sideslip "):  # the test runs the line's words
            assert ", ".join(f'"{w}"' for w in line.split()[1:]) in m.group(0), (line, test)
    # what each sideslip line of this module writes is declared (or that it only prints)
    for line in RUN_HERE:
        assert not line.startswith("sideslip") or line in WRITES or line in PRINTS, line
    # the fleet extra the page installs is part of `all`, which .ci/run installs
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]
    assert "fleet" in extras and any("fleet" in e for e in extras["all"])


def test_each_reduction_is_declared_with_its_reason():
    for line, run in RUN_HERE.items():
        assert bool(run.why) == bool(run.append or run.swap), (
            f"{line!r}: a reduction needs its reason, a reason its reduction")
        run.argv(line, "tcp://127.0.0.1:1")  # every swapped word is in the line


@pytest.fixture(scope="module")
def layout(tmp_path_factory):
    return lay_out(tmp_path_factory.mktemp("pages"), me227_files=ME227_FILES)


def _run(line: str, cwd: Path, scheduler: str = "") -> str:
    """Run ``line`` as :data:`RUN_HERE` says, in ``cwd``; its output."""
    run = RUN_HERE[line]
    writes = run.writes if run.writes is not None else WRITES.get(line, ())
    clear_outputs(cwd, writes)
    argv = for_host(run.argv(line, scheduler))
    assert argv[0] == "sideslip", line
    res = CliRunner().invoke(main, argv[1:])
    assert res.exit_code == 0, f"{line}\nran as {' '.join(argv)}\n{res.output}"
    missing = missing_outputs(cwd, writes)
    assert not missing, f"{line}: did not write {missing}\n{res.output}"
    return res.output


def _run_page(page: str, cwd: Path, *, shared: bool, skip: tuple[str, ...] = ()
              ) -> dict[str, str]:
    """Run the lines of ``page`` that this module runs and that read (``shared``) or do not
    read ../shared/data; their outputs by line."""
    lines = [ln for argv in bash_commands(page)
             if (ln := line_text(argv)) in RUN_HERE and needs_shared(argv) == shared
             and ln not in skip]
    return {ln: _run(ln, cwd) for ln in lines}


@pytest.mark.slow
@pytest.mark.parametrize("shared", [False, True], ids=["own-logs", "shared-data"])
def test_the_benchmark_page_and_readme_run(layout, monkeypatch, shared):
    if shared:
        shared_path()
    monkeypatch.chdir(layout.cwd)
    benchmark = [ln for ln in _page_lines("benchmark.md") if ln in RUN_HERE]
    assert [ln for ln in _page_lines("README.md") if ln in RUN_HERE] == benchmark
    out = _run_page("benchmark.md", layout.cwd, shared=shared)
    assert out
    for line in out:
        report = layout.cwd / WRITES[line][-1]
        assert set(json.loads(report.read_text())["observers"]) == {"kinematic"}


@pytest.mark.slow
def test_the_commands_page_runs_on_own_logs(layout, monkeypatch):
    monkeypatch.chdir(layout.cwd)
    out = _run_page("commands.md", layout.cwd, shared=False)
    assert len(out) == 7
    car = get_vehicle(str(layout.cwd / "car.toml"))
    assert abs(car.steer_offset_rad) > 0.005  # own_car_log's 12° at the steering wheel
    assert len(list((layout.cwd / "data" / "quick-seed0-x2").glob("s00[01]_*.parquet"))) > 2
    assert len(list((layout.cwd / "plots").glob("*.png"))) >= 2  # friction circle, β histogram


@pytest.mark.slow
def test_the_commands_page_runs_on_the_shared_logs(layout, monkeypatch):
    shared_path()
    monkeypatch.chdir(layout.cwd)
    out = _run_page("commands.md", layout.cwd, shared=True)
    assert len(out) == 8
    assert "observer kinematic on ../shared/data/stanford-250lm" in "".join(out.values())
    beta = pd.read_parquet(layout.cwd / "beta.parquet")
    (drive,) = sio.load(layout.cwd / "my_drive.parquet")  # at the observers' 50 Hz
    assert len(beta) == len(drive)
    assert beta["beta_hat_rad"].notna().any()


def _on_dask(line: str) -> bool:
    """Whether this module runs the fleet page's ``line`` on the session's Dask cluster."""
    return line.startswith("dask ") or any(SCHEDULER in new for _, new in RUN_HERE[line].swap)


def _run_fleet_lines(cwd: Path, *, dask: bool, scheduler: str = "") -> None:
    for argv in bash_commands("fleet.md"):
        line = line_text(argv)
        if argv[0] != "sideslip" or _on_dask(line) != dask:
            continue
        _run(line, cwd, scheduler)
        if "--out estimates/" in line:
            summary = json.loads((cwd / "estimates" / "summary.json").read_text())
            n = N_GLOB if "logs/" in line else N_FLEET
            assert [d["status"] for d in summary["drives"]] == ["done"] * n, summary
            assert len(list((cwd / "estimates").glob("*.parquet"))) == n
        if "--per-drive" in line:
            path = cwd / argv[argv.index("--per-drive") + 1]
            table = pd.read_csv(path) if path.suffix == ".csv" else pd.read_parquet(path)
            assert len(table) == N_FLEET and (table["status"] == "scored").all(), table


@pytest.mark.slow
def test_the_fleet_page_runs_in_process(layout, monkeypatch):
    monkeypatch.chdir(layout.cwd)
    _run_fleet_lines(layout.cwd, dask=False)


@pytest.mark.slow
def test_the_fleet_page_runs_on_dask(layout, monkeypatch, dask_scheduler):
    monkeypatch.chdir(layout.cwd)
    # the page's cluster lines are the ones the session's cluster was started with
    for argv in bash_commands("fleet.md"):
        if argv[0] == "dask":
            got = RUN_HERE[line_text(argv)].argv(line_text(argv), dask_scheduler)
            want = (["dask", *DASK_SCHEDULER_ARGS] if argv[1] == "scheduler" else
                    ["dask", "worker", dask_scheduler, *DASK_WORKER_ARGS])
            assert got[:2] == want[:2] and _options(got) == _options(want), (got, want)
    _run_fleet_lines(layout.cwd, dask=True, scheduler=dask_scheduler)


def _options(argv: list[str]) -> tuple[list[str], dict[str, str | None]]:
    """Positional words and options of ``argv`` after the command, each option's last value
    (as click reads them; a flag has None)."""
    pos, opts, i = [], {}, 2
    while i < len(argv):
        a = argv[i]
        if a.startswith("--") and i + 1 < len(argv) and not argv[i + 1].startswith("--"):
            opts[a], i = argv[i + 1], i + 2
        elif a.startswith("--"):
            opts[a], i = None, i + 1
        else:
            pos.append(a)
            i += 1
    return pos, opts


def test_the_logs_page_runs_on_its_own_mapping(layout, monkeypatch):
    monkeypatch.chdir(layout.cwd)
    info, evaluate = _run_page("logs.md", layout.cwd, shared=False).values()
    assert "observers that can run on this log: kinematic, ekf-dbm" in info
    assert "observer kinematic on my_log.csv" in evaluate
