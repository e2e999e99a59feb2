"""Fleet estimate: wall time in-process vs a local Dask cluster, and peak memory vs fleet size.

Builds (or reuses) K× simulated fleets with ``sideslip simulate --repeat K`` and runs
``sideslip estimate --observer ekf-dbm FLEET --out DIR/`` in a fresh process for each case,
measuring its wall time and the peak resident memory of the command's process and of its
largest Dask worker process (``resource.getrusage``). Prints a line per case and the ratios
measured in the same run.

    python benchmarks/bench_fleet.py --preset paper --sizes 1,10 --workers 2
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path


def _run(args: list[str]) -> tuple[float, float, float]:
    """(wall s, peak RSS MB of the command's process, of its largest worker process; 0
    without workers) of ``sideslip args`` in a fresh interpreter."""
    code = ("import resource, sys\nfrom sideslip.cli import main\n"
            "try:\n    main(sys.argv[1:])\nfinally:\n"
            "    me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
            "    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss\n"
            "    print('PEAK_KB', me, kids, file=sys.stderr)\n")
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    peaks = [line.split()[1:] for line in p.stderr.splitlines() if line.startswith("PEAK_KB")]
    if p.returncode != 0 or not peaks:
        raise SystemExit(f"sideslip {' '.join(args)} failed:\n{p.stdout[-2000:]}"
                         f"{p.stderr[-2000:]}")
    return wall, int(peaks[-1][0]) / 1024, int(peaks[-1][1]) / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--sizes", default="1,10", help="fleet sizes K (data sets of K seeds)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--data", default="data/fleet", help="where the fleets are written")
    ap.add_argument("--out", default="data/fleet-estimates")
    args = ap.parse_args()
    rows = []
    warm = True
    for k in (int(s) for s in args.sizes.split(",")):
        name = f"{args.preset}-seed0" + ("" if k == 1 else f"-x{k}")
        fleet = Path(args.data) / name
        if not fleet.is_dir():
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", "from sideslip.cli import main; main()",
                            "simulate", "--preset", args.preset, "--repeat", str(k), "--out",
                            args.data], check=True, capture_output=True)
            print(f"built {fleet} in {time.perf_counter() - t0:.0f} s", flush=True)
        n = sum(1 for _ in fleet.glob("*.parquet"))
        if warm:  # the first command in a fresh machine loads the compiled kernels' caches
            _run(["estimate", "--observer", "ekf-dbm", str(fleet), "--out",
                  f"{Path(args.out) / 'warm-up'}/", "--overwrite"])
            warm = False
        for mode, extra in (("in-process", []), (f"--workers {args.workers}",
                                                  ["--workers", str(args.workers)])):
            out = Path(args.out) / f"{name}-{'local' if not extra else 'dask'}"
            wall, peak, worker = _run(["estimate", "--observer", "ekf-dbm", str(fleet),
                                       "--out", f"{out}/", "--overwrite", *extra])
            peak = max(peak, worker)
            rows.append((k, mode, n, wall, peak))
            print(f"{k:3d}× fleet ({n} drives) {mode:12s}: {wall:7.1f} s wall, peak RSS "
                  f"{peak:6.0f} MB (largest process)", flush=True)
    by = {(k, m): (w, p) for k, m, _, w, p in rows}
    for k in sorted({r[0] for r in rows}):
        w1, _ = by[(k, "in-process")]
        w2, _ = by[(k, f"--workers {args.workers}")]
        print(f"{k}× fleet: in-process / --workers {args.workers} wall = {w1 / w2:.2f}")
    ks = sorted({r[0] for r in rows})
    if len(ks) > 1:
        for m in ("in-process", f"--workers {args.workers}"):
            print(f"peak RSS {ks[-1]}× / {ks[0]}× ({m}): "
                  f"{by[(ks[-1], m)][1] / by[(ks[0], m)][1]:.2f}")


if __name__ == "__main__":
    main()
