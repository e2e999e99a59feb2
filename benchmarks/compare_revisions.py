"""Old against new, timed in one run: a benchmark script run alternately in two revisions.

On a shared machine a row read in two separate runs can differ by 2× (the VM switches between
speed states over minutes to hours), so a before/after figure compares like with like only
when both are timed in the same window. This script checks out ``--old`` (and ``--new``,
default: the working tree) into temporary git worktrees, runs the benchmark there ``--rounds``
times, alternating ABBA (old, new, new, old, …: a drift of the machine's speed cancels), each
run in its own process with ``PYTHONPATH`` on that tree's ``src``, and prints every row's best
figure of each revision and their ratio (new/old; > 1 slower), marking the rows more than
``--limit`` slower.

    python benchmarks/compare_revisions.py --old b34d10f [--new HEAD] [--rounds 4]
        [--bench latency|training] [-- extra arguments of the benchmark]

``latency``: ``bench_latency.py`` (default arguments ``--repeats 3 --steps 1000 --batch-n
50000``); a row's figures are the CPU µs per step (best = the smallest of the runs) and the CPU
batch throughput (best = the largest). ``training``: ``bench_training.py --quick --gru``; a
row's figure is its k samples/s (best = the largest). The best of several runs is the figure
least disturbed by the machine's other work; the script also prints each row's spread (the
worst against the best) so that a ratio inside that spread reads as what it is.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: A bench_latency row: label, step µs wall, step µs CPU, batch /s wall, batch /s CPU.
_LATENCY_ROW = re.compile(r"^(\S.*?)\s{2,}(\d+\.\d+)\s+(\d+\.\d+)\s+(\S+)\s+(\S+)")
#: A bench_training row: label, k samples/s.
_TRAINING_ROW = re.compile(r"^\s{2}(\w+)\s+(\d+\.\d+) k samples/s")
#: A bench_training GRU row (before the compiled step there was one, the eager loop's).
_GRU_ROW = re.compile(r"^hybrid GRU(?: (\w+))? \(hidden.*?: (\d+\.\d+) k samples/s")

BENCHES = {
    "latency": ("bench_latency.py", ["--repeats", "3", "--steps", "1000", "--batch-n", "50000"]),
    "training": ("bench_training.py", ["--quick", "--gru"]),
}


@dataclass
class Figure:
    """One row's figure over the runs of one revision; ``higher``: larger is better."""

    higher: bool
    runs: list[float] = field(default_factory=list)

    @property
    def best(self) -> float:
        vals = [v for v in self.runs if v == v]
        if not vals:
            return float("nan")
        return max(vals) if self.higher else min(vals)

    @property
    def spread(self) -> float:
        """The worst run against the best (≥ 1)."""
        vals = [v for v in self.runs if v == v]
        if not vals:
            return float("nan")
        lo, hi = min(vals), max(vals)
        return hi / lo if lo > 0 else float("nan")


def parse(bench: str, text: str) -> dict[str, Figure]:
    """The figures of one run's output, by row (``label`` or ``label [batch]``)."""
    rows: dict[str, Figure] = {}

    def add(key: str, value: float, higher: bool) -> None:
        rows.setdefault(key, Figure(higher)).runs.append(value)

    for line in text.splitlines():
        if bench == "latency":
            m = _LATENCY_ROW.match(line)
            if m is None or line.startswith("observer"):
                continue
            add(m.group(1).strip(), float(m.group(3)), False)
            batch = float(m.group(5)) if m.group(5) != "nan" else float("nan")
            if batch == batch:
                add(m.group(1).strip() + " [batch /s]", batch, True)
        elif (m := _TRAINING_ROW.match(line)) is not None:
            add(m.group(1).strip(), float(m.group(2)), True)
        elif (m := _GRU_ROW.match(line)) is not None:
            add(f"hybrid GRU {m.group(1) or 'eager'}", float(m.group(2)), True)
    return rows


def _worktree(rev: str, parent: Path) -> Path:
    path = parent / rev.replace("/", "_")
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-f", str(path), rev],
                   check=True, capture_output=True)
    return path


def _run(tree: Path, bench: str, args: list[str]) -> str:
    script, defaults = BENCHES[bench]
    env = dict(os.environ, PYTHONPATH=str(tree / "src"), OMP_NUM_THREADS="1",
               NUMBA_NUM_THREADS="1")
    out = subprocess.run([sys.executable, str(tree / "benchmarks" / script), *(args or defaults)],
                         cwd=tree, env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"{script} failed in {tree}:\n{out.stderr[-3000:]}")
    return out.stdout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, help="the revision before (a commit, tag, branch)")
    ap.add_argument("--new", default=None,
                    help="the revision after (default: this working tree as it is)")
    ap.add_argument("--rounds", type=int, default=4, help="runs of each revision (ABBA order)")
    ap.add_argument("--bench", choices=sorted(BENCHES), default="latency")
    ap.add_argument("--limit", type=float, default=1.10,
                    help="mark rows whose new/old time ratio exceeds this")
    ap.add_argument("--keep", type=Path, default=None,
                    help="write every run's output into this folder")
    ap.add_argument("extra", nargs="*", help="arguments of the benchmark (after --)")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"old": _worktree(a.old, Path(tmp))}
        trees["new"] = _worktree(a.new, Path(tmp)) if a.new else ROOT
        figures: dict[str, dict[str, Figure]] = {"old": {}, "new": {}}
        order = [w for r in range(a.rounds) for w in (("old", "new") if r % 2 == 0
                                                      else ("new", "old"))]
        try:
            for i, which in enumerate(order):
                t0 = time.perf_counter()
                text = _run(trees[which], a.bench, a.extra)
                if a.keep is not None:
                    a.keep.mkdir(parents=True, exist_ok=True)
                    (a.keep / f"{i:02d}_{which}.txt").write_text(text)
                for key, fig in parse(a.bench, text).items():
                    figures[which].setdefault(key, Figure(fig.higher)).runs += fig.runs
                print(f"[{time.strftime('%H:%M:%S')}] run {i + 1}/{len(order)} ({which}) "
                      f"{time.perf_counter() - t0:.0f} s", file=sys.stderr)
        finally:
            for tree in trees.values():
                if tree != ROOT:
                    subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                                    str(tree)], check=False, capture_output=True)
    _report(figures, a)


def _report(figures: dict[str, dict[str, Figure]], a: argparse.Namespace) -> None:
    new_label = a.new or "working tree"
    print(f"{a.bench}: best of {a.rounds} runs each, {a.old} (old) against {new_label} (new), "
          f"alternated ABBA; time ratio new/old (> 1 slower; throughput rows inverted)")
    print(f"{'row':<62}{'old':>10}{'new':>10}{'ratio':>8}  spread old/new")
    slower = []
    for key, new in figures["new"].items():
        old = figures["old"].get(key)
        if old is None:
            print(f"{key:<62}{'—':>10}{new.best:>10.4g}{'':>8}  (new row)")
            continue
        ratio = old.best / new.best if new.higher else new.best / old.best
        mark = " <" if ratio > a.limit else ""
        if mark:
            slower.append(key)
        print(f"{key:<62}{old.best:>10.4g}{new.best:>10.4g}{ratio:>8.2f}{mark:2}"
              f"{old.spread:6.2f} /{new.spread:5.2f}")
    for key in figures["old"]:
        if key not in figures["new"]:
            print(f"{key:<62}{figures['old'][key].best:>10.4g}{'—':>10}  (gone)")
    print(f"\n{len(slower)} row(s) more than {a.limit:g}× slower" +
          (": " + "; ".join(slower) if slower else ""))


if __name__ == "__main__":
    main()
