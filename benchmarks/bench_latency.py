"""Streaming latency per step and batch throughput of every observer, on one core.

Targets (issue 7): hybrid MLP streaming ≤ 20 µs per step via onnxruntime, batch ≥ 1 M
samples/s; EKF step ≤ 10 µs. Prints medians of several repeats and the ratio against each
target measured in the same run.

    python benchmarks/bench_latency.py [--repeats 5] [--steps 2000]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from conftest import turning_recording  # noqa: E402
from sideslip.observers import make_observer  # noqa: E402
from sideslip.signals import Recording  # noqa: E402

torch.set_num_threads(1)
TARGET_STEP_US = {"hybrid-mlp (onnxruntime)": 20.0, "ekf-dbm": 10.0}
TARGET_BATCH = {"hybrid-mlp": 1e6}
LEARNED = ("hybrid-mlp", "hybrid-gru")


def _long(n: int) -> Recording:
    parts = [turning_recording(n=n // 4, seed=i, v_mps=8 + 4 * i) for i in range(4)]
    t = np.arange(sum(len(p) for p in parts)) * 0.02
    chans = {k: np.concatenate([p[k] for p in parts]) for k in parts[0].names}
    return Recording(t, chans, parts[0].meta)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--batch-n", type=int, default=200_000)
    a = ap.parse_args()
    train = [turning_recording(n=3000, seed=i, v_mps=8 + 3 * i) for i in range(4)]
    rec = _long(a.batch_n)
    samples = list(rec.slice(0, a.steps).samples())
    rows = []
    for name in ("kinematic", "ekf-dbm", "hybrid-mlp", "hybrid-gru"):
        kw = {"preset": "quick"} if name in LEARNED else {}
        obs = make_observer(name, "stadtpilot-a6", **kw).fit(train[:3], train[3:])
        step_us = []
        for _ in range(a.repeats):
            obs.reset()
            t0 = time.perf_counter()
            for s in samples:
                obs.step(s)
            step_us.append((time.perf_counter() - t0) / len(samples) * 1e6)
        obs.estimate(rec.slice(0, 1000))  # warm-up (JIT)
        batch = []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            obs.estimate(rec)
            batch.append(len(rec) / (time.perf_counter() - t0))
        rows.append((name, statistics.median(step_us), statistics.median(batch)))
        if name in ("hybrid-mlp", "hybrid-gru"):
            try:
                from sideslip.export.onnx import OnnxStepper, export_onnx
            except ImportError:
                continue
            with tempfile.TemporaryDirectory() as d:
                p = export_onnx(obs, Path(d) / "m.onnx")
                runner = OnnxStepper(p)
                us = []
                for _ in range(a.repeats):
                    runner.reset()
                    t0 = time.perf_counter()
                    for s in samples:
                        runner.step(s)
                    us.append((time.perf_counter() - t0) / len(samples) * 1e6)
                thr = []
                for _ in range(a.repeats):
                    t0 = time.perf_counter()
                    runner.run_batch(rec)
                    thr.append(len(rec) / (time.perf_counter() - t0))
                rows.append((f"{name} (onnxruntime)", statistics.median(us),
                             statistics.median(thr)))
    print(f"{'observer':<28}{'step µs':>10}{'batch samples/s':>18}   targets (ratio)")
    for name, us, thr in rows:
        notes = []
        if name in TARGET_STEP_US:
            notes.append(f"step ≤ {TARGET_STEP_US[name]:g} µs ({us / TARGET_STEP_US[name]:.2f}×)")
        base = name.split(" ")[0]
        if base in TARGET_BATCH and "onnx" in name or name in TARGET_BATCH:
            notes.append(f"batch ≥ {TARGET_BATCH[base]:.0e}/s ({thr / TARGET_BATCH[base]:.2f}×)")
        print(f"{name:<28}{us:>10.1f}{thr:>18.3g}   {'; '.join(notes)}")


if __name__ == "__main__":
    main()
