"""Fleet commands: wall time in-process vs a local Dask cluster, and peak memory vs fleet size.

Builds (or reuses) K× simulated fleets with ``sideslip simulate --repeat K`` and runs, each in
a fresh process, measuring its wall time and the peak resident memory of the command's
process and of its largest Dask worker process (``resource.getrusage``):

* ``estimate`` — ``sideslip estimate --observer ekf-dbm FLEET --out DIR/``;
* ``train`` — a learned observer (``--observer``, default the hybrid MLP): ``sideslip
  train`` in memory on the smallest fleet, and
  ``sideslip train --stream`` on every fleet (in-process and with workers), with the time per
  epoch of each (the training loop's own clock, reading the streamed rows included), and the
  test-split MAE of the in-memory model beside the streamed ones on the smallest fleet (the
  same split), with the default shuffle buffer and a small one (``--small-buffer``).

* ``evaluate`` — ``sideslip evaluate --observer ekf-dbm --split all FLEET --per-drive T.csv``
  (every sample scored), in-process and with workers.

Prints a line per case and the ratios measured in the same run.

    python benchmarks/bench_fleet.py --preset paper --sizes 1,10 --workers 2 \
        --what estimate,train,evaluate
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _hwm_mb(pid: int) -> float:
    """The peak resident memory (VmHWM, since the process's exec) of ``pid``, MB; 0 where it
    is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def _run(args: list[str]) -> tuple[float, float, float]:
    """(wall s, peak RSS MB of the command's process, of its largest descendant process: the
    Dask workers; 0 without) of ``sideslip args`` in a fresh interpreter. The peaks are the
    processes' own high-water marks (``VmHWM``, reset at exec; ``getrusage``'s ``ru_maxrss``
    would inherit the forking parent's size), the workers' read every 0.1 s while they run,
    the command's at its exit."""
    import psutil

    code = ("import sys\nfrom sideslip.cli import main\n"
            "try:\n    main(sys.argv[1:])\nfinally:\n"
            "    hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM:')]\n"
            "    print('PEAK_KB', hwm[0].split()[1], file=sys.stderr)\n")
    t0 = time.perf_counter()
    with tempfile.TemporaryFile("w+") as fo, tempfile.TemporaryFile("w+") as fe:
        # files, not pipes: a pipe nobody reads while polling would block the command
        p = subprocess.Popen([sys.executable, "-c", code, *args], stdout=fo, stderr=fe,
                             text=True)
        me = psutil.Process(p.pid)
        kids: dict[int, float] = {}
        while p.poll() is None:
            try:
                for c in me.children(recursive=True):
                    kids[c.pid] = max(kids.get(c.pid, 0.0), _hwm_mb(c.pid))
            except psutil.Error:
                pass
            time.sleep(0.1)
        wall = time.perf_counter() - t0
        fo.seek(0)
        fe.seek(0)
        out, err = fo.read(), fe.read()
    peaks = [line.split()[1] for line in err.splitlines() if line.startswith("PEAK_KB")]
    if p.returncode != 0 or not peaks:
        raise SystemExit(f"sideslip {' '.join(args)} failed:\n{out[-2000:]}{err[-2000:]}")
    return wall, int(peaks[-1]) / 1024, max(kids.values(), default=0.0)


def _fleet(preset: str, k: int, data: str) -> Path:
    """The K× fleet of ``preset`` under ``data``, built where missing."""
    fleet = Path(data) / (f"{preset}-seed0" + ("" if k == 1 else f"-x{k}"))
    if not fleet.is_dir():
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "from sideslip.cli import main; main()",
                        "simulate", "--preset", preset, "--repeat", str(k), "--out", data],
                       check=True, capture_output=True)
        print(f"built {fleet} in {time.perf_counter() - t0:.0f} s", flush=True)
    return fleet


def _epoch_s(model: Path) -> float:
    """Seconds per epoch of the training loop that wrote ``model`` (read in a fresh process:
    this one stays small, its size would floor the next commands' memory)."""
    code = ("import json, sys\nfrom sideslip.artifacts import load_artifact\n"
            "h = load_artifact(sys.argv[1]).info['history']\n"
            "print(h['seconds'] / max(1, len(h['train_loss'])))")
    done = subprocess.run([sys.executable, "-c", code, str(model)], check=True,
                          capture_output=True, text=True)
    return float(done.stdout.split()[-1])


def _test_mae(model: Path, fleet: Path) -> float:
    """The model's overall MAE (mrad) on the test split it was trained with (``sideslip
    evaluate`` in a fresh process: this one stays small)."""
    js = model.with_suffix(".test.json")
    subprocess.run([sys.executable, "-c", "from sideslip.cli import main; main()", "evaluate",
                    "--model", str(model), str(fleet), "--json", str(js)], check=True,
                   capture_output=True)
    return float(json.loads(js.read_text())["scenarios"]["overall"]["mae_mrad"])


def bench_train(args: argparse.Namespace) -> None:
    """The learned observer trained in memory (smallest fleet) and streamed (every fleet)."""
    sizes = [int(s) for s in args.sizes.split(",")]
    out = Path(args.out) / "models"
    out.mkdir(parents=True, exist_ok=True)
    base = ["train", "--observer", args.observer, "--preset", args.train_preset]
    small = _fleet(args.preset, sizes[0], args.data)
    cases = [(sizes[0], "in memory", small, [])]
    cases += [(sizes[0], f"stream, buffer {args.small_buffer}", small,
               ["--stream", "--buffer-rows", str(args.small_buffer)])]
    for k in sizes:
        fleet = _fleet(args.preset, k, args.data)
        cases += [(k, "stream", fleet, ["--stream"]),
                  (k, f"stream --workers {args.workers}", fleet,
                   ["--workers", str(args.workers)])]
    res = {}
    for k, mode, fleet, extra in cases:
        model = out / f"{args.observer}-x{k}-{mode.replace(' ', '_').replace(',', '')}.sideslip"
        wall, peak, worker = _run([*base, str(fleet), "--out", str(model), *extra])
        ep = _epoch_s(model)
        mae = _test_mae(model, fleet) if k == sizes[0] else float("nan")
        res[(k, mode)] = (wall, max(peak, worker), ep, mae)
        print(f"train {k:3d}× fleet {mode:24s}: {wall:7.1f} s wall, {ep:6.2f} s/epoch, peak "
              f"RSS {peak:6.0f} MB (command) {worker:6.0f} MB (largest worker)"
              + (f", test MAE {mae:.3f} mrad" if mae == mae else ""), flush=True)
    mem = res[(sizes[0], "in memory")]
    for (k, mode), (_, peak, ep, mae) in res.items():
        if mode != "in memory":
            print(f"train {k}× {mode}: s/epoch vs in memory on {sizes[0]}×: {ep / mem[2]:.2f}; "
                  f"peak RSS {peak:.0f} MB ({peak / mem[1]:.2f}× in memory)"
                  + (f"; test MAE {mae - mem[3]:+.3f} mrad vs in memory" if mae == mae else ""))


def bench_evaluate(args: argparse.Namespace) -> None:
    """Fleet evaluate of the preset EKF over every sample, in-process and on workers."""
    res = {}
    for k in (int(s) for s in args.sizes.split(",")):
        fleet = _fleet(args.preset, k, args.data)
        for mode, extra in (("in-process", []), (f"--workers {args.workers}",
                                                  ["--workers", str(args.workers)])):
            table = Path(args.out) / f"x{k}-{'local' if not extra else 'dask'}-drives.csv"
            table.parent.mkdir(parents=True, exist_ok=True)
            wall, peak, worker = _run(["evaluate", "--observer", "ekf-dbm", "--split", "all",
                                       str(fleet), "--per-drive", str(table), *extra])
            res[(k, mode)] = (wall, peak, worker)
            print(f"evaluate {k:3d}× fleet {mode:12s}: {wall:7.1f} s wall, peak RSS "
                  f"{peak:6.0f} MB (command) {worker:6.0f} MB (largest worker)", flush=True)
    ks = sorted({k for k, _ in res})
    for m in ("in-process", f"--workers {args.workers}"):
        print(f"evaluate {m}: " + ", ".join(f"{k}× {res[(k, m)][0]:.1f} s" for k in ks)
              + (f"; command peak RSS {ks[-1]}× / {ks[0]}×: "
                 f"{res[(ks[-1], m)][1] / res[(ks[0], m)][1]:.2f}" if len(ks) > 1 else ""))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--sizes", default="1,10", help="fleet sizes K (data sets of K seeds)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--data", default="data/fleet", help="where the fleets are written")
    ap.add_argument("--out", default="data/fleet-estimates")
    ap.add_argument("--what", default="estimate,train,evaluate",
                    help="which commands: estimate, train, evaluate (comma-separated)")
    ap.add_argument("--observer", default="hybrid-mlp",
                    help="the learned observer trained (hybrid-mlp, hybrid-mlp-stage1, hybrid-gru)")
    ap.add_argument("--train-preset", default="paper", help="its training preset")
    ap.add_argument("--small-buffer", type=int, default=100_000,
                    help="rows of the small shuffle buffer compared on the smallest fleet")
    args = ap.parse_args()
    what = set(args.what.split(","))
    if "train" in what:
        bench_train(args)
    if "evaluate" in what:
        bench_evaluate(args)
    if "estimate" not in what:
        return
    rows = []
    warm = True
    for k in (int(s) for s in args.sizes.split(",")):
        fleet = _fleet(args.preset, k, args.data)
        name = fleet.name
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
