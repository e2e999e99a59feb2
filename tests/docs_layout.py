"""The scratch folder the command lines of README.md and the site's pages (docs/*.md) assume,
and how a line is run there: one home for tests/test_docs_commands.py (which runs the lines,
some with a declared reduction) and benchmarks/docs_commands.py (which runs them as written).

The pages are read from the repository root, beside ``../shared/data``; a scratch root
``ROOT`` is laid out as::

    ROOT/shared/data/stanford-250lm   the real logs (a link), where ../shared/data exists
    ROOT/shared/data/me227-2021       the real logs (a link, or a folder of links to a subset)
    ROOT/sideslip/                    where the lines run (``cwd``):
        fleet/                        canonical Parquet drives (tests/conftest.py)
        logs/2026-01-0N.parquet       three of them again, for the page's glob
        M                             a hybrid MLP trained on fleet/ (quick preset)
        day1/, day2/, my_log/         a foreign logger's CSVs (examples/own_car_log.py)
        my_logs/                      day1/ and day2/ together
        my.toml                       their mapping (examples/my_car.toml)
        my-car.toml                   the vehicle file docs/logs.md's Python block writes
        my_log.csv, my_mapping.toml   docs/logs.md's "Bring your own log": its mapping block,
                                      and a drive written in the columns and units it names
        my_drive.parquet              one ME227 drive as canonical Parquet, no reference
                                      channels (for the model trained on ME227)

``HOST`` in a line is this machine (:data:`HOST`). What each line writes, as written, is
:data:`WRITES`."""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from tests.docs_blocks import ROOT as REPO
from tests.docs_blocks import blocks

#: ``../shared/data`` beside the repository (the real logs; CI has them).
SHARED_DATA = REPO.parent / "shared" / "data"
#: What ``HOST`` in a page's line stands for.
HOST = "127.0.0.1"
#: Drives in fleet/ and of their samples: enough for a validation part of more than the
#: 5000 samples a streamed training calibrates σ on; drives of fleet/ again in logs/ (the glob).
N_FLEET, FLEET_SAMPLES, N_GLOB = 8, 10000, 3
#: The recording of the quick set written as docs/logs.md's my_log.csv.
MY_LOG_CSV_RECORDING = 8
#: Reference channels left out of my_drive.parquet ("no reference needed").
REFERENCE = ("beta_ref_rad", "vx_ref_mps", "vy_ref_mps")

#: What each command line writes, as written (a path ending in ``/``: a folder, not empty),
#: relative to the folder it runs in. Removed before the line runs: the lines of a page
#: are alternatives (e.g. two ``estimate --out estimates/`` of different observers, which
#: the second would refuse to resume), not one script.
WRITES: dict[str, tuple[str, ...]] = {
    "sideslip benchmark": ("report-paper/report.md", "report-paper/report.html",
                           "report-paper/results.json"),
    "sideslip benchmark --data-preset quick": (
        "report-quick/report.md", "report-quick/report.html", "report-quick/results.json"),
    "sideslip benchmark --data ../shared/data/stanford-250lm": (
        "report-stanford-250lm/report.html", "report-stanford-250lm/results.json"),
    "sideslip benchmark --data ../shared/data/me227-2021 --split-by files": (
        "report-me227-2021/report.html", "report-me227-2021/results.json"),
    "sideslip benchmark --data my_logs/ --mapping my.toml --vehicle my-car.toml": (
        "report-my_logs/report.html", "report-my_logs/results.json"),
    "sideslip evaluate --observer kinematic ../shared/data/stanford-250lm --json r.json": (
        "r.json",),
    "sideslip train --observer hybrid-mlp ../shared/data/me227-2021 --out mlp.sideslip": (
        "mlp.sideslip",),
    "sideslip train --observer hybrid-mlp my_log/ --mapping my.toml --inputs "
    "ay_mps2,yaw_rate_radps,speed_mps,steer_angle_rad --out m.sideslip": ("m.sideslip",),
    "sideslip identify my_log/ --mapping my.toml --vehicle my-car.toml --out car.toml": (
        "car.toml",),
    "sideslip estimate --model mlp.sideslip my_drive.parquet --out beta.parquet": (
        "beta.parquet",),
    "sideslip export --model mlp.sideslip --format onnx --out mlp.onnx": ("mlp.onnx",),
    "sideslip benchmark --train day1/ --data day2/ --mapping my.toml": (
        "report-day2/report.html", "report-day2/results.json"),
    "sideslip simulate --data-preset paper --out data/": ("data/paper-seed0/",),
    "sideslip simulate --data-preset paper --repeat 10 --out data/": ("data/paper-seed0-x10/",),
    "sideslip plot-dataset data/paper-seed0 --out plots/": ("plots/",),
    "sideslip estimate --model M fleet/ --out estimates/": ("estimates/",
                                                            "estimates/summary.json"),
    "sideslip estimate --observer ekf-dbm logs/2026-*.parquet --out estimates/": (
        "estimates/", "estimates/summary.json"),
    "sideslip evaluate --model M fleet/ --per-drive drives.csv": ("drives.csv",),
    "sideslip train --observer hybrid-mlp fleet/ --stream --out M": ("M",),
    "sideslip estimate --model M fleet/ --out estimates/ --workers 2": (
        "estimates/", "estimates/summary.json"),
    "sideslip estimate --model M fleet/ --out estimates/ --scheduler tcp://HOST:8786": (
        "estimates/", "estimates/summary.json"),
    "sideslip evaluate --model M fleet/ --per-drive drives.parquet --scheduler tcp://HOST:8786": (
        "drives.parquet",),
    "sideslip train --observer hybrid-mlp fleet/ --out M --workers 2": ("M",),
}


#: The lines that write no file (they print).
PRINTS = ("sideslip info ../shared/data/stanford-250lm",
          "sideslip evaluate --observer ekf-dbm ../shared/data/me227-2021",
          "sideslip evaluate --model mlp.sideslip ../shared/data/me227-2021",
          "sideslip evaluate --observer hybrid-mlp --train day1/ day2/ --mapping my.toml",
          "sideslip tune ../shared/data/me227-2021 --grid "
          "stage1=16-32-64-128,32-64-128;stage2=32-16,16",
          "sideslip info my_log.csv --mapping my_mapping.toml",
          "sideslip evaluate --observer kinematic my_log.csv --mapping my_mapping.toml "
          "--vehicle my-car.toml")
#: Files a line reads that the layout makes from ../shared/data (absent without it), besides
#: the lines that name ../shared/data.
FROM_SHARED = ("mlp.sideslip", "my_drive.parquet")


def needs_shared(argv: Sequence[str]) -> bool:
    """Whether the line reads the real logs (../shared/data), directly or through a file the
    layout or an earlier line makes from them."""
    return any(a.startswith("../shared/") or a in FROM_SHARED for a in argv)


def clear_outputs(cwd: Path, writes: Sequence[str]) -> None:
    """Remove what a line writes, before it runs."""
    for w in writes:
        p = cwd / w
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()


def missing_outputs(cwd: Path, writes: Sequence[str]) -> list[str]:
    """Those of ``writes`` that a line did not write (absent or empty)."""
    missing = []
    for w in writes:
        p = cwd / w
        if w.endswith("/"):
            if not p.is_dir() or not any(p.iterdir()):
                missing.append(w)
        elif not p.is_file() or p.stat().st_size == 0:
            missing.append(w)
    return missing


def line_text(argv: Sequence[str]) -> str:
    """A command line as the tables name it: its words joined by spaces (quotes and
    comments gone)."""
    return " ".join(argv)


@dataclass(frozen=True)
class Layout:
    """A laid-out scratch folder."""

    #: Where the lines run (the repository root as the pages assume it).
    cwd: Path
    #: ``cwd/../shared/data``, or None where the real logs are absent.
    shared: Path | None


def _own_car_log():
    """The module examples/own_car_log.py (the one home of the foreign logger's format)."""
    spec = importlib.util.spec_from_file_location("own_car_log",
                                                  REPO / "examples" / "own_car_log.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def run_sideslip(args: Sequence[str]) -> None:
    """``sideslip ARGS`` in this process (raises on a non-zero exit)."""
    from sideslip.cli import main

    try:
        main.main(list(args), standalone_mode=False)
    except SystemExit as e:  # a failed run exits 1 through sys.exit
        if e.code:
            raise


def lay_out(root: Path, *, me227_files: int | None = None,
            log: Callable[[str], None] = lambda _: None) -> Layout:
    """Lay out ``root`` as the pages assume (the module's docstring); ``me227_files`` = N
    links only the first N ME227 logs (sorted by name) instead of the whole folder."""
    import sideslip.io as sio
    from sideslip import sim
    from sideslip.commands.common import cache_root
    from sideslip.signals import Recording

    cwd = root / "sideslip"
    cwd.mkdir(parents=True)
    shared = None
    if SHARED_DATA.is_dir():
        shared = root / "shared" / "data"
        shared.mkdir(parents=True)
        (shared / "stanford-250lm").symlink_to(SHARED_DATA / "stanford-250lm")
        me227 = SHARED_DATA / "me227-2021"
        if me227_files is None:
            (shared / "me227-2021").symlink_to(me227)
        else:
            (shared / "me227-2021").mkdir()
            for f in sorted(me227.glob("*.mat"))[:me227_files]:
                (shared / "me227-2021" / f.name).symlink_to(f)
    log("layout: the simulated quick set (cached)")
    quick = sim.load_or_build("quick", 0, cache_root())
    sim.write_dataset(quick, root / "quick")
    for i in range(N_FLEET):
        rec = fleet_drive(i)
        sio.write_canonical(rec, cwd / "fleet" / f"{rec.meta.name}.parquet")
        if i < N_GLOB:
            sio.write_canonical(rec, cwd / "logs" / f"2026-01-0{i + 1}.parquet")
    # the own car's logs, as another logger writes them
    _own_car_log().rewrite(root / "quick", root / "drives")
    for day in ("day1", "day2"):
        shutil.copytree(root / "drives" / day, cwd / day)
        shutil.copytree(root / "drives" / day, cwd / "my_logs", dirs_exist_ok=True)
    shutil.copytree(root / "drives" / "day2", cwd / "my_log")
    shutil.copy(REPO / "examples" / "my_car.toml", cwd / "my.toml")
    # docs/logs.md, "Bring your own log": the vehicle file its Python block writes, its
    # mapping block, and a drive in the columns and units that mapping names
    shown = blocks("logs.md", "Bring your own log")
    (code,) = [text for lang, text in shown if lang == "python"]
    here = Path.cwd()
    os.chdir(cwd)
    try:
        exec(compile(code, "docs/logs.md", "exec"), {})
    finally:
        os.chdir(here)
    (cwd / "my_mapping.toml").write_text(next(text for lang, text in shown if lang == "toml"))
    _write_my_log_csv(quick[MY_LOG_CSV_RECORDING], cwd / "my_log.csv")
    log("layout: M, a hybrid MLP on fleet/ (quick preset)")
    here = Path.cwd()
    os.chdir(cwd)
    try:
        run_sideslip(["train", "--quiet", "--observer", "hybrid-mlp", "fleet/",
                      "--train-preset", "quick", "--out", "M"])
    finally:
        os.chdir(here)
    if shared is not None:
        first = sorted((shared / "me227-2021").glob("*.mat"))[0]
        (rec,) = sio.read(first)
        keep = {k: v for k, v in rec.channels.items() if k not in REFERENCE}
        sio.write_canonical(Recording(rec.t_s, keep, rec.meta), cwd / "my_drive.parquet")
    return Layout(cwd, shared)


def fleet_drive(i: int):
    """Drive ``i`` of fleet/: steady sinusoidal steering (tests/conftest.py), a speed and an
    amplitude of its own."""
    from tests.conftest import turning_recording

    return turning_recording(n=FLEET_SAMPLES, seed=i, name=f"drive-{i:02d}", v_mps=8.0 + i,
                             amplitude_rad=0.02 + 0.004 * i)


def _write_my_log_csv(rec, path: Path) -> None:
    """``rec`` in the columns and units of docs/logs.md's mapping block (g, deg/s
    clockwise-positive, the steering-wheel angle in deg, km/h)."""
    import math

    import pandas as pd

    from sideslip.signals.derived import vehicle_speed
    from sideslip.units import G_MPS2
    from sideslip.vehicle import get_vehicle

    car = get_vehicle(str(path.parent / "my-car.toml"))
    deg = 180.0 / math.pi
    pd.DataFrame({
        "Time": rec.t_s,
        "LongAcc": rec["ax_mps2"] / G_MPS2,
        "LatAcc": rec["ay_mps2"] / G_MPS2,
        "YawRate": -rec["yaw_rate_radps"] * deg,
        "SteeringWheelAngle": rec["steer_angle_rad"] * car.steering_ratio * deg,
        "VehSpd": vehicle_speed(rec, car) * 3.6,
        "SlipAngle": rec["beta_ref_rad"] * deg,
    }).to_csv(path, index=False, float_format="%.7g")


def for_host(argv: Sequence[str]) -> list[str]:
    """``argv`` with the placeholder ``HOST`` replaced by :data:`HOST`."""
    return [a.replace("HOST", HOST) for a in argv]


def package_env() -> dict[str, str]:
    """The environment of a process a line starts: this package (the one under test) first
    on its path."""
    import sideslip

    here = str(Path(sideslip.__file__).resolve().parents[1])
    return {**os.environ, "PYTHONPATH": os.pathsep.join(
        [here, *filter(None, [os.environ.get("PYTHONPATH")])])}


def start_background(argv: Sequence[str], cwd: Path, log_file: Path) -> subprocess.Popen:
    """A line that ends with ``&`` (``dask scheduler``, ``dask worker``), started in the
    background with its output in ``log_file``."""
    exe = shutil.which(argv[0]) or argv[0]
    return subprocess.Popen([exe, *argv[1:]], cwd=cwd, env=package_env(),
                            stdout=log_file.open("w"), stderr=subprocess.STDOUT)


def python_argv() -> list[str]:
    """How a ``sideslip`` line runs in a fresh process: this interpreter, this package."""
    return [sys.executable, "-c", "from sideslip.cli import main; main()"]
