"""The report rules of tests/report_rules.py on reports of the real logs (the race car at the
limit and the ME227 passenger car, read from ../shared/data: skipped where absent), checked in
headless Chromium where one is installed, and the rules shown to fail on a report that breaks
them.

The reports are the benchmark's on those logs, written as ``sideslip benchmark --data LOG``
writes them, with fewer fits to keep the suite short: the kinematic observer and the hybrid MLP
(quick training preset, two seeds, so that every value has its seed range). The full reports
(every observer, three seeds, and the paper preset's) are checked by
``python benchmarks/check_reports.py DIR...``.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from tests.conftest import shared_path
from tests.report_rules import check_report, checking_save, chromium

from sideslip.commands.benchmarking import benchmark_recordings
from sideslip.evaluation.benchmark import BenchmarkConfig, run_benchmark
from sideslip.report import figures
from sideslip.report.document import write_report

pytestmark = pytest.mark.slow


def _report(tmp: Path, log: str) -> tuple[Path, list[str], list[tuple[str, object, object]]]:
    recs, veh, info, _ = benchmark_recordings("paper", str(shared_path(log)), None, None, 0, None)
    cfg = BenchmarkConfig(preset="quick", observers=("kinematic", "hybrid-mlp"), n_seeds=2)
    res = run_benchmark(recs, veh, cfg, data_info=info)
    seen: list[str] = []
    overlaps: list[tuple[str, object, object]] = []
    out = tmp / log
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(figures, "_save", checking_save(figures._save, seen, overlaps))
        write_report(res, out)
    return out, seen, overlaps


@pytest.fixture(scope="module", params=["stanford-250lm", "me227-2021"])
def real_report(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
                ) -> tuple[Path, list[str], list[tuple[str, object, object]]]:
    return _report(tmp_path_factory.mktemp("real"), request.param)


def test_the_report_of_a_real_log_keeps_every_rule(real_report):
    out, seen, overlaps = real_report
    assert len(list(out.glob("*.png"))) >= 7
    assert len(seen) >= 5 and not overlaps, (seen, overlaps)  # legends outside every axes
    assert check_report(out, chromium()) == []


def test_the_rules_fail_on_a_report_that_breaks_them(real_report, tmp_path):
    out, _, _ = real_report
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    page = (bad / "report.html").read_text(encoding="utf-8")
    page = page.replace("−", "-").replace("Fig. 5", "Figure five")
    page = page.replace("front axle l_f", "front axle")
    (bad / "report.html").write_text(page, encoding="utf-8")
    broken = "\n".join(check_report(bad))
    assert "a hyphen as minus" in broken
    assert "Fig. 5: neither drawn nor named" in broken
    assert "no l_f / l_r rows" in broken
    next(bad.glob("fig9_*.png")).write_bytes(next(bad.glob("fig3_*.png")).read_bytes())
    assert "names no figure" in "\n".join(check_report(bad))  # fig9_ shows Fig. 3
