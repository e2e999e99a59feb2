"""The site's CAN and ROS 2 mappings (docs/logs.md) run as written: their TOML
blocks are written to the file their first comment names, their commands run in order on a
simulated drive written as that log (tests/bus_logs.py), and each mapping means what the
example file in examples/ with every key explained means."""

from __future__ import annotations

import re
import shlex
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner
from tests.bus_logs import DBC_PATH, EXAMPLES, write_can_log, write_mcap
from tests.docs_blocks import blocks

from sideslip.cli import main
from sideslip.io.mapping import load_mapping

#: The page that shows the mappings.
PAGE = "logs.md"


def section_blocks(title: str) -> list[tuple[str, str]]:
    """(language, text) of the fenced code blocks of the site page's subsection ``title``."""
    return blocks(PAGE, title)


def run_section(title: str, folder: Path) -> list[str]:
    """Write the section's TOML blocks, run its commands in ``folder``; their outputs."""
    outputs = []
    for lang, block in section_blocks(title):
        if lang == "toml":
            name = block.splitlines()[0].lstrip("# ").strip()
            assert name.endswith(".toml"), "a TOML block starts with '# FILE.toml'"
            (folder / name).write_text(block)
            continue
        if lang == "text":  # a schema shown, not run
            continue
        assert lang == "bash"
        for line in block.splitlines():
            argv = shlex.split(line, comments=True)
            if argv:
                assert argv[0] == "sideslip", line
                res = CliRunner().invoke(main, argv[1:])
                assert res.exit_code == 0, f"{line}\n{res.output}"
                outputs.append(res.output)
    return outputs


def _same_mapping(a: Path, b: Path) -> None:
    ma, mb = load_mapping(a), load_mapping(b)
    assert ma.channels == mb.channels and ma.vehicle == mb.vehicle
    assert Path(ma.dbc).name == Path(mb.dbc).name


@pytest.mark.parametrize(("title", "log", "mapping", "example"), [
    ("CAN logs with a DBC", "drive.log", "car.toml", EXAMPLES / "can" / "car.toml"),
    ("ROS 2 bags", "drive.mcap", "robot.toml", EXAMPLES / "ros2" / "robot.toml"),
])
def test_the_site_mapping_runs_as_written(tmp_path, monkeypatch, title, log, mapping,
                                            example):
    monkeypatch.chdir(tmp_path)
    if log.endswith(".log"):
        shutil.copy(DBC_PATH, tmp_path / "car.dbc")
        write_can_log(tmp_path / log, dbc=tmp_path / "car.dbc")
    else:
        write_mcap(tmp_path / log)
    info, evaluate, estimate = run_section(title, tmp_path)
    assert "signal rates as logged: ax_mps2 50 Hz" in info
    assert "observers that can run on this log: kinematic, ekf-dbm" in info
    assert "observer kinematic on" in evaluate and "overall" in evaluate
    assert re.search(r"wrote\s+beta\.mcap", estimate)
    assert (tmp_path / "beta.mcap").stat().st_size > 0
    # the page's mapping is the example's (which explains every key)
    _same_mapping(tmp_path / mapping, example)


def test_the_site_estimate_schema_is_the_one_written():
    from sideslip.io.estimates import ESTIMATE_MSG, ESTIMATE_TYPE

    (lang, text), = [b for b in section_blocks("ROS 2 bags") if b[0] == "text"]
    assert text.splitlines()[0] == f"# {ESTIMATE_TYPE}"
    shown = [ln.split("#")[0].split() for ln in text.splitlines()[1:]]
    written = [ln.split() for ln in ESTIMATE_MSG.split("=" * 20)[0].splitlines()
               if ln.strip() and not ln.startswith("#")]
    assert shown == written
