"""The one model-provenance policy (sideslip.evaluation.provenance) of the single and fleet
commands: a model is never scored on its own training drives with --split all, and is scored
on the test split of the split it was trained with."""

from __future__ import annotations

from pathlib import Path

import pytest

from sideslip.errors import ConfigError
from sideslip.evaluation.provenance import Provenance, check_nothing_fitted, overlaps
from sideslip.evaluation.split import SplitConfig


@pytest.fixture
def logs(tmp_path: Path) -> Path:
    (tmp_path / "logs" / "day1").mkdir(parents=True)
    for name in ("a.parquet", "b.parquet"):
        (tmp_path / "logs" / "day1" / name).write_bytes(b"")
    (tmp_path / "other").mkdir()
    return tmp_path / "logs"


def test_paths_overlap_when_equal_or_one_holds_the_other(logs: Path) -> None:
    day1 = logs / "day1"
    assert overlaps(logs, logs) and overlaps(logs, day1 / "a.parquet")
    assert overlaps(day1 / "a.parquet", logs)  # a training drive inside a scored folder
    assert not overlaps(day1 / "a.parquet", day1 / "b.parquet")
    assert not overlaps(logs, logs.parent / "other")
    assert overlaps(str(day1), day1 / ".." / "day1")  # resolved


def test_scoring_every_sample_of_its_training_drives_is_refused(logs: Path) -> None:
    prov = Provenance.of({"data": str(logs / "day1"), "split": None})
    for scored in ([logs], [logs / "day1"], [logs / "day1" / "b.parquet"],
                   [logs.parent / "other", logs / "day1" / "a.parquet"]):
        with pytest.raises(ConfigError, match=r"m\.sideslip was trained on the train split of "
                                              r".*day1: --split all would score its training"):
            prov.check_scored("m.sideslip", "all", scored)
        prov.check_scored("m.sideslip", "test", scored)  # its test split it never saw
    prov.check_scored("m.sideslip", "all", [logs.parent / "other"])
    # a model that does not say what trained it cannot be checked
    Provenance.of({}).check_scored("m.sideslip", "all", [logs])


def test_the_stored_split_is_restored() -> None:
    stored = SplitConfig(method="files", block_s=12.0, seed=3)
    default = SplitConfig()
    assert Provenance.of({"data": "x", "split": stored.to_dict()}).split_or(default) == stored
    assert Provenance.of({"data": "x"}).split_or(default) is default


def test_split_all_fits_nothing() -> None:
    check_nothing_fitted("ekf-dbm", False, "all")
    check_nothing_fitted("hybrid-mlp", True, "test")
    with pytest.raises(ConfigError, match=r"nothing may be fitted on them, and hybrid-mlp "
                                          r"learns from data.*--model FILE"):
        check_nothing_fitted("hybrid-mlp", True, "all")
