"""Every command line of README.md and the site's pages (docs/*.md), run as written: the wall
time and exit status of each, and what it did not write of what it says it writes.

The lines run in page order, each in a fresh process as a user runs it (``sideslip …`` as
this interpreter with this checkout's package), in a scratch folder laid out as the pages
assume (tests/docs_layout.py: the same layout as tests/test_docs_commands.py, which runs the
heavy lines with declared reductions; here nothing is reduced: ``sideslip benchmark`` is the
paper preset, the ME227 lines read all 49 logs, ``dask scheduler --port 8786 &`` starts a
scheduler on that port). Sections that are one walk-through (docs/own-car.md then
docs/deployment.md; the CAN and ROS 2 mappings of docs/logs.md) run in a folder of their own,
as their tests run them. Not run: the set-up lines (they install or are CI's own steps) and
``sideslip live`` (it needs a CAN bus); ``--list`` says which and why. A line already run
with the same words (README.md repeats docs/benchmark.md) is not run again.

    python benchmarks/docs_commands.py --list
    python benchmarks/docs_commands.py --only commands.md
    python benchmarks/docs_commands.py            # all: the paper benchmark alone ~13 min

Prints one line per command (wall s, exit status, the line) and a closing count; exits 1 if
any line failed.
"""

from __future__ import annotations

import argparse
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.docs_blocks import bash_commands, blocks  # noqa: E402
from tests.docs_layout import (  # noqa: E402
    HOST,
    REPO,
    WRITES,
    clear_outputs,
    for_host,
    lay_out,
    line_text,
    missing_outputs,
    package_env,
    python_argv,
    start_background,
)

#: The pages in the order they run: README.md, then docs/ by name, but the deployment page
#: after the own-car page (its walk-through goes on from there).
PAGES = ["README.md", *sorted(p.name for p in (REPO / "docs").glob("*.md")
                              if p.name != "deployment.md")]
PAGES.insert(PAGES.index("own-car.md") + 1, "deployment.md")
#: Lines not run, and why.
NOT_RUN = {
    "python -m pip install -e .[all]": "installs (CI's first step, .ci/run)",
    "python -m pytest -q": "the test suite (CI's step, .ci/run)",
    "mkdocs build --strict": "builds the site from the repository (CI's step, .ci/run)",
    "pip install -e .[fleet]": "installs",
}
#: Sections that run in a folder of their own: (page, title) → the walk-through they belong to.
WALKS = {
    ("own-car.md", "Your own car in five commands"): "own-car",
    ("deployment.md", "From a raw log to β̂, one sample at a time"): "own-car",
    ("logs.md", "CAN logs with a DBC"): "can",
    ("logs.md", "ROS 2 bags"): "ros2",
    ("logs.md", "Live on the bus"): None,  # needs a CAN bus: not run
}
#: How long a background line (``dask scheduler``/``dask worker``) may take to come up, s.
START_S = 120.0


def plan(only: str | None) -> list[tuple[str, str, list[str]]]:
    """(page, folder, argv) of every line to consider, in order; folder "" is the layout,
    else a walk-through's own, or "-" for a line not run."""
    walked = {(p, line_text(a)): w for (p, title), w in WALKS.items()
              for a in bash_commands(p, title)}
    out = []
    for page in PAGES:
        for argv in bash_commands(page):
            text = line_text(argv)
            folder = walked.get((page, text), "")
            out.append((page, "-" if folder is None or text in NOT_RUN else folder, argv))
    if only is None:
        return out
    # a page's lines, and those of the walk-throughs they go on from
    walks = {f for p, f, _ in out if p == only and f not in ("", "-")}
    return [x for x in out[:max(i for i, x in enumerate(out) if x[0] == only) + 1]
            if x[0] == only or x[1] in walks]


def _write_toml_blocks(page: str, title: str, folder: Path) -> None:
    """A section's TOML blocks, each written to the file its first comment names."""
    for lang, block in blocks(page, title):
        if lang == "toml":
            name = block.splitlines()[0].lstrip("# ").strip()
            if name.endswith(".toml"):
                (folder / name).write_text(block)


def prepare_walk(name: str, root: Path) -> Path:
    """The folder of a walk-through, as its test prepares it."""
    folder = root / name
    folder.mkdir()
    if name == "own-car":
        (folder / "examples").mkdir()
        for f in ("own_car_log.py", "my_car.toml", "stream_onnx.py"):
            shutil.copy(REPO / "examples" / f, folder / "examples")
        for (page, title), walk in WALKS.items():
            if walk == name:
                _write_toml_blocks(page, title, folder)
    else:
        from tests.bus_logs import DBC_PATH, write_can_log, write_mcap

        title = "CAN logs with a DBC" if name == "can" else "ROS 2 bags"
        _write_toml_blocks("logs.md", title, folder)
        if name == "can":
            shutil.copy(DBC_PATH, folder / "car.dbc")
            write_can_log(folder / "drive.log", dbc=folder / "car.dbc")
        else:
            write_mcap(folder / "drive.mcap")
    return folder


def _wait_for_cluster(argv: list[str], started: list[subprocess.Popen], log: Path) -> None:
    """Wait until a background ``dask scheduler`` listens, or a ``dask worker``'s processes
    joined it (``--nworkers``)."""
    from dask.distributed import Client

    deadline = time.monotonic() + START_S
    if argv[1] == "scheduler":
        port = argv[argv.index("--port") + 1] if "--port" in argv else "8786"
        while "Scheduler at:" not in log.read_text() and started[-1].poll() is None:
            if time.monotonic() > deadline:
                raise TimeoutError(f"dask scheduler did not start in {START_S:.0f} s")
            time.sleep(0.2)
        print(f"    (scheduler on port {port})")
        return
    n = int(argv[argv.index("--nworkers") + 1]) if "--nworkers" in argv else 1
    with Client(argv[2], timeout=START_S) as client:
        client.wait_for_workers(n, timeout=START_S)


def run(only: str | None, keep: Path | None) -> int:
    root = Path(tempfile.mkdtemp(prefix="docs-commands-")) if keep is None else keep
    root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    folders: dict[str, Path] = {"": lay_out(root / "layout", log=print).cwd}
    print(f"laid out {root} in {time.perf_counter() - t0:.1f} s")
    background: list[subprocess.Popen] = []
    done: set[tuple[str, str]] = set()
    failed = ran = 0
    try:
        for page, folder, argv in plan(only):
            text = line_text(argv)
            if folder == "-":
                print(f"{'':>9}  {'—':>4}  {page}: {text}  (not run: "
                      f"{NOT_RUN.get(text, 'needs a CAN bus')})")
                continue
            if (folder, text) in done:
                print(f"{'':>9}  {'—':>4}  {page}: {text}  (run above)")
                continue
            done.add((folder, text))
            if folder not in folders:
                folders[folder] = prepare_walk(folder, root)
            cwd = folders[folder]
            writes = WRITES.get(text, ()) if folder == "" else ()
            clear_outputs(cwd, writes)
            words = for_host(argv)
            t = time.perf_counter()
            if words[-1] == "&":
                log = cwd / f".{words[0]}-{words[1]}-{len(background)}.log"
                background.append(start_background(words[:-1], cwd, log))
                try:
                    _wait_for_cluster(words[:-1], background, log)
                    rc = 0
                except (TimeoutError, OSError) as e:
                    print(f"    {e}")
                    rc = 1
            else:
                exe = {"sideslip": python_argv(), "python": [sys.executable]}.get(
                    words[0], [words[0]])
                rc = subprocess.run([*exe, *words[1:]], cwd=cwd, env=package_env()).returncode
            wall = time.perf_counter() - t
            missing = missing_outputs(cwd, writes) if rc == 0 else []
            ran += 1
            failed += rc != 0 or bool(missing)
            print(f"{wall:8.1f}s  rc={rc:<2} {page}: {text}"
                  + (f"  DID NOT WRITE {missing}" if missing else ""), flush=True)
    finally:
        for p in reversed(background):
            p.send_signal(signal.SIGINT)
        for p in reversed(background):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
    print(f"{ran} lines run, {failed} failed, {time.perf_counter() - t0:.0f} s in all; "
          f"scratch folder {root} (HOST = {HOST})")
    return 1 if failed else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", metavar="PAGE", choices=PAGES,
                    help="run only this page's lines (README.md or a docs/ page, e.g. fleet.md)")
    ap.add_argument("--list", action="store_true",
                    help="list every line and where it runs; run nothing")
    ap.add_argument("--keep", type=Path, metavar="DIR",
                    help="lay out and run in DIR (default: a fresh temporary folder)")
    args = ap.parse_args()
    if args.list:
        for page, folder, argv in plan(args.only):
            text = line_text(argv)
            where = {"-": f"not run: {NOT_RUN.get(text, 'needs a CAN bus')}",
                     "": "the layout"}.get(folder, f"walk-through {folder}/")
            print(f"{page:14} {text}\n{'':14}   ({where})")
        return
    sys.exit(run(args.only, args.keep))


if __name__ == "__main__":  # the guard matters: Dask's local cluster re-imports this file
    main()
