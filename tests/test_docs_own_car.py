"""The site's "Your own car in five commands" (docs/own-car.md) runs as written, then the
deployment page's "From a raw log to β̂, one sample at a time" (docs/deployment.md) in the same
folder: their code blocks are run in order in a temporary folder (a TOML block is written to
the file its first comment names; the mapping block is examples/my_car.toml, included by the
page). The streamed ONNX file reproduces ``sideslip estimate`` on a drive with an identified
steering offset, and nothing in the streaming script touches a channel."""

import ast
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from click.testing import CliRunner
from tests.docs_blocks import ROOT, bash_commands, blocks, snippet_files

from sideslip.cli import main
from sideslip.vehicle import get_vehicle

OWN_CAR = ("own-car.md", "Your own car in five commands")
STREAM = ("deployment.md", "From a raw log to β̂, one sample at a time")


def test_the_section_has_the_five_commands():
    verbs = [c[1] for c in bash_commands(*OWN_CAR) if c[0] == "sideslip"]
    assert verbs[:6] == ["simulate", "info", "identify", "train", "estimate", "evaluate"]
    assert any(lang == "toml" for lang, _ in blocks(*OWN_CAR))
    # the mapping shown is the example file, and the deployment page shows the whole script
    assert ROOT / "examples" / "my_car.toml" in snippet_files("own-car.md")
    assert ROOT / "examples" / "stream_onnx.py" in snippet_files("deployment.md")


def _env() -> dict[str, str]:
    """The environment of a script the page runs: this package (the one under test) first on
    its path, wherever the script runs from."""
    import sideslip

    here = str(Path(sideslip.__file__).resolve().parents[1])
    return {**os.environ, "PYTHONPATH": os.pathsep.join(
        [here, *filter(None, [os.environ.get("PYTHONPATH")])])}


def _run_blocks(page_title: tuple[str, str], folder, outputs: list[str]) -> None:
    """Write the section's TOML blocks, then run its command lines in order in ``folder``."""
    for lang, block in blocks(*page_title):
        if lang == "toml":
            name = block.splitlines()[0].lstrip("# ").strip()
            assert name.endswith(".toml"), "a TOML block starts with '# FILE.toml'"
            (folder / name).write_text(block)
        else:  # a python block is the script shown whole, which a bash line runs
            assert lang in ("bash", "python"), lang
    for argv in bash_commands(*page_title):
        line = " ".join(argv)
        if argv[0] == "sideslip":
            res = CliRunner().invoke(main, argv[1:])
            assert res.exit_code == 0, f"{line}\n{res.output}"
            outputs.append(res.output)
        elif argv[0] == "cp":
            shutil.copy(folder / argv[1], folder / argv[2])
        else:
            assert argv[0] == "python", line
            done = subprocess.run([sys.executable, *argv[1:]], capture_output=True, text=True,
                                  cwd=folder, env=_env())
            assert done.returncode == 0, f"{line}\n{done.stdout}{done.stderr}"
            outputs.append(done.stdout)


def test_own_car_and_streaming_run_as_written(tmp_path, monkeypatch):
    (tmp_path / "examples").mkdir()
    for name in ("own_car_log.py", "my_car.toml", "stream_onnx.py"):
        shutil.copy(ROOT / "examples" / name, tmp_path / "examples")
    monkeypatch.chdir(tmp_path)
    outputs: list[str] = []
    _run_blocks(OWN_CAR, tmp_path, outputs)
    # every step did what the page says
    info, identify, train, estimate, evaluate = outputs[2:7]
    assert "observers that can run on this log: kinematic, ekf-dbm" in info
    assert "steer_offset_rad" in identify and re.search(r"wrote\s+car\.toml", identify)
    car = get_vehicle(str(tmp_path / "car.toml"))
    assert abs(car.steer_offset_rad) > math.radians(0.5)  # the log's 12° at the steering wheel
    assert re.search(r"inputs\s+ay_mps2, yaw_rate_radps, speed_mps, steer_angle_rad", train)
    beta = pd.read_csv(tmp_path / "beta.csv")
    n_day2 = sum(len(pd.read_csv(f)) for f in (tmp_path / "drives" / "day2").glob("*.csv"))
    assert len(beta) == n_day2 and beta["beta_hat_rad"].notna().all()
    assert re.search(r"wrote\s+beta\.csv", estimate)
    assert "trained on all of drives/day1" in evaluate and "scored all of drives/day2" in evaluate

    # 6. deployment: export, then stream the raw log through the ONNX file sample by sample
    _run_blocks(STREAM, tmp_path, outputs)
    streamed = pd.read_csv(tmp_path / "beta_stream.csv")
    assert len(streamed) == len(beta)
    assert (streamed["recording"] == beta["recording"]).all()
    np.testing.assert_array_equal(streamed["t_s"], beta["t_s"])
    assert np.abs(streamed["beta_hat_rad"] - beta["beta_hat_rad"]).max() < 1e-6
    assert (streamed["valid"] == beta["valid"]).all()
    # the script subtracts nothing: the reader applied the vehicle file's offset ...
    code = ast.parse((ROOT / "examples" / "stream_onnx.py").read_text())
    for node in ast.walk(code):  # docstrings out: they may say what the reader does
        if isinstance(node, ast.Module | ast.FunctionDef) and ast.get_docstring(node):
            node.body = node.body[1:]
    assert not re.search(r"steer|offset|calibrat", ast.unparse(code))
    # ... and without it (the angle as logged) the same file is off by the offset's effect
    import sideslip.io
    from sideslip.export import OnnxStepper

    stepper = OnnxStepper(tmp_path / "my_car.onnx")
    raw = []
    for rec in sideslip.io.load(tmp_path / "drives" / "day2", mapping="my_car.toml",
                                vehicle="car.toml", calibrate=False):
        stepper.reset()
        raw += [stepper.step(s) for s in rec.samples()]
    assert np.abs(np.asarray(raw) - beta["beta_hat_rad"].to_numpy()).max() > 1e-2
    # the file says which: its input's doc and the metadata name the offset the reader applies
    import onnx
    import pytest

    from sideslip.errors import ArtifactError
    from sideslip.export.metadata import read_metadata

    meta = read_metadata(tmp_path / "my_car.onnx")
    assert meta["calibration"]["steer_offset_rad"] == car.steer_offset_rad
    assert meta["calibration"]["inputs_are"] == "calibrated"
    (doc,) = [i.doc_string for i in onnx.load(str(tmp_path / "my_car.onnx")).graph.input
              if i.name == "measurements"]
    assert repr(car.steer_offset_rad) in doc and "sideslip.io.read" in doc
    with pytest.raises(ArtifactError, match="steering zero offset.*vehicle file"):
        stepper.run_batch(rec)  # the last drive, read as logged
