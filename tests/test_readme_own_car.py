"""The README's "Your own car in five commands" runs as written: its code blocks are parsed
from README.md and run in order in a temporary folder (TOML blocks are written to the file
their first comment names)."""

import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
from click.testing import CliRunner

from sideslip.cli import main
from sideslip.vehicle import get_vehicle

ROOT = Path(__file__).resolve().parents[1]
SECTION = "## Your own car in five commands"


def readme_blocks() -> list[tuple[str, str]]:
    """(language, text) of every fenced code block of the section, in order."""
    text = (ROOT / "README.md").read_text()
    start = text.index(SECTION)
    end = text.find("\n## ", start + len(SECTION))
    body = text[start:end if end > 0 else None]
    blocks, lang, lines = [], None, []
    for line in body.splitlines():
        if line.startswith("```"):
            if lang is None:
                lang, lines = line[3:].strip(), []
            else:
                blocks.append((lang, "\n".join(lines) + "\n"))
                lang = None
        elif lang is not None:
            lines.append(line)
    return blocks


def test_the_section_has_the_five_commands():
    cmds = [shlex.split(ln, comments=True) for lang, b in readme_blocks() if lang == "bash"
            for ln in b.splitlines() if ln.strip()]
    verbs = [c[1] for c in cmds if c and c[0] == "sideslip"]
    assert verbs[:6] == ["simulate", "info", "identify", "train", "estimate", "evaluate"]
    assert any(lang == "toml" for lang, _ in readme_blocks())


def test_readme_own_car_commands_run_as_written(tmp_path, monkeypatch):
    (tmp_path / "examples").mkdir()
    shutil.copy(ROOT / "examples" / "own_car_log.py", tmp_path / "examples")
    monkeypatch.chdir(tmp_path)
    outputs = []
    for lang, block in readme_blocks():
        if lang == "toml":
            name = block.splitlines()[0].lstrip("# ").strip()
            assert name.endswith(".toml"), "a TOML block starts with '# FILE.toml'"
            (tmp_path / name).write_text(block)
            continue
        assert lang == "bash"
        for line in block.splitlines():
            argv = shlex.split(line, comments=True)
            if not argv:
                continue
            if argv[0] == "sideslip":
                res = CliRunner().invoke(main, argv[1:])
                assert res.exit_code == 0, f"{line}\n{res.output}"
                outputs.append(res.output)
            else:
                assert argv[0] == "python", line
                done = subprocess.run([sys.executable, *argv[1:]], capture_output=True,
                                      text=True, cwd=tmp_path)
                assert done.returncode == 0, f"{line}\n{done.stdout}{done.stderr}"
    # every step did what the README says
    info, identify, train, estimate, evaluate = outputs[1:6]
    assert "observers that can run on this log: kinematic, ekf-dbm" in info
    assert "steer_offset_rad" in identify and re.search(r"wrote\s+car\.toml", identify)
    car = get_vehicle(str(tmp_path / "car.toml"))
    assert car.steer_offset_rad != 0.0
    assert re.search(r"inputs\s+ay_mps2, yaw_rate_radps, speed_mps, steer_angle_rad", train)
    beta = pd.read_csv(tmp_path / "beta.csv")
    n_day2 = sum(len(pd.read_csv(f)) for f in (tmp_path / "drives" / "day2").glob("*.csv"))
    assert len(beta) == n_day2 and beta["beta_hat_rad"].notna().all()
    assert re.search(r"wrote\s+beta\.csv", estimate)
    assert "trained on all of drives/day1" in evaluate and "scored all of drives/day2" in evaluate
