"""Streaming latency per step and batch throughput of every registered observer, on one core.

Targets: hybrid MLP streaming ≤ 20 µs per step via onnxruntime, batch ≥ 1 M samples/s; EKF
step ≤ 10 µs; hybrid TCN step ≤ 50 µs (the observer and its ONNX file). Prints medians of
several repeats and the ratio against each target measured in the same run.

    python benchmarks/bench_latency.py [--repeats 5] [--steps 2000] [--batch-n 200000]
                                       [--observers hybrid-tcn,...] [--unfitted-monitor]

``--unfitted-monitor`` runs every input monitor unfitted (no wheel-speed redundancy checks,
:data:`~sideslip.signals.redundancy.UNFITTED`), in its rows and in the files it exports: the
difference to a default run is what those checks cost per sample.

Every figure is given twice: wall-clock time and the CPU time of the benchmarking thread
(``time.thread_time``; onnxruntime runs with one intra-op thread, i.e. in the calling thread,
numba's kernels are single-threaded). On a machine shared with other jobs the wall clock
includes time when the process was not scheduled; the CPU time is what one core of this
machine spends. Two reference rows calibrate the machine: an onnxruntime graph with a single
Identity node (the floor of one ``run``), and a plain float32 MLP with the paper's layer sizes
(8-16-32-64-128-32-16-1, tanh; no standardisation, β_kin or validity) run the same way — the
single-sample run of a similar MLP that the step target was set against
(:data:`REFERENCE_MLP_US`), so ``ref ×`` shows how much slower this machine is than the one
the targets were set on. Each reference is run through onnxruntime's public
``run_with_iobinding(binding, None)`` (onnxruntime then builds default run options on every
call) and, ", RunOptions", with one preallocated ``RunOptions`` as
:class:`~sideslip.export.runtime.OnnxStepper` does.

The observers come from the registry (:func:`sideslip.observers.observer_names`); their rows
run them as the package does, inside :class:`~sideslip.observers.Monitored` (the shared input
monitor, validity and hold-last): "step" is ``Monitored(obs).step(sample)``, "batch"
``Monitored(obs).estimate(recording)``. Rows "(onnxruntime)" are files written by
:func:`sideslip.export.export_onnx` for the exportable observers and run by
:class:`~sideslip.export.runtime.OnnxStepper` (IOBinding, preallocated buffers): "step" is
``OnnxStepper.step(sample_dict)`` incl. copying the dict into the input buffer, "batch" is
``run_batch(recording)``. "+valid" graphs also compute the observer's validity flags; every
graph but "no σ" also its calibrated σ (``sigma_rad``; the learned observers here are fitted
with validation recordings, so they have a σ model); "β only" graphs were exported with
``validity=False, sigma=False``, "no σ" ones with ``sigma=False``; "opset 20" reduces the
validity flags with a bool ReduceMin; "input monitor" runs the file inside ``Monitored``
(``OnnxStepper(monitor=True)``), so that ``valid`` equals the observer's. The default export
is float32, opset 17, with validity and σ; the hybrid TCN's is float64 (its rows: "float64
+valid", the default file, and "float32 +valid"); its file steps the EKF-DBM and the network
in one graph, batch runs step it sample by sample (over the first :data:`STEPPED_BATCH_N`
samples, as the GRU cell). Its rows "N streams a call" step N independent streams (the
graph's N rows) in each onnxruntime call and give µs per stream and sample.
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from conftest import turning_recording  # noqa: E402
from sideslip.errors import ConfigError  # noqa: E402
from sideslip.observers import (  # noqa: E402
    Monitored,
    make_observer,
    observer_names,
    observer_traits,
)
from sideslip.observers.learned.common import LearnedObserver  # noqa: E402
from sideslip.observers.learned.mlp import HybridMLPObserver  # noqa: E402
from sideslip.signals import Recording  # noqa: E402
from sideslip.signals.redundancy import UNFITTED  # noqa: E402

torch.set_num_threads(1)
_MLP_ORT = ("hybrid-mlp (onnxruntime, +valid)", "hybrid-mlp (onnxruntime, +valid, no σ)",
            "hybrid-mlp (onnxruntime, +valid, opset 20)", "hybrid-mlp (onnxruntime, β only)")
_TCN_ORT = "hybrid-tcn (onnxruntime, float64 +valid)"
TARGET_STEP_US = {**dict.fromkeys(_MLP_ORT, 20.0), "ekf-dbm": 10.0, "hybrid-tcn": 50.0,
                  _TCN_ORT: 50.0}
TARGET_BATCH = dict.fromkeys(_MLP_ORT, 1e6)
#: Streams one call of the TCN step file steps in its "N streams a call" rows (µs per stream
#: and sample: the graph's N rows share each node's fixed cost).
TCN_STREAMS_PER_CALL = (4, 8, 16)
#: Samples of the batch runs of the files that step sample by sample (GRU cell, TCN).
STEPPED_BATCH_N = 20_000
#: The single-sample figure of a similar plain MLP via onnxruntime that the step target was
#: set against, µs.
REFERENCE_MLP_US = 13.6
_REF_MLP = "ref: plain MLP (13.6 µs reference)"


def _long(n: int) -> Recording:
    parts = [turning_recording(n=n // 4, seed=i, v_mps=8 + 4 * i) for i in range(4)]
    t = np.arange(sum(len(p) for p in parts)) * 0.02
    chans = {k: np.concatenate([p[k] for p in parts]) for k in parts[0].names}
    return Recording(t.astype(np.float64), chans, parts[0].meta)


def _timed(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median (wall s, thread-CPU s) of ``repeats`` calls of ``fn`` (after one warm-up)."""
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        c0, t0 = time.thread_time(), time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def _per_step(step: Callable[[dict[str, float]], object], reset: Callable[[], object],
              samples: list[dict[str, float]], repeats: int) -> tuple[float, float]:
    def run() -> None:
        reset()
        for s in samples:
            step(s)

    wall, cpu = _timed(run, repeats)
    return wall / len(samples) * 1e6, cpu / len(samples) * 1e6


def _throughput(fn: Callable[[], object], n: int, repeats: int) -> tuple[float, float]:
    wall, cpu = _timed(fn, repeats)
    return n / wall, n / max(cpu, 1e-12)


def _reference_rows(repeats: int, d: Path) -> list[tuple[str, float, float, float, float]]:
    """The Identity-graph floor and the plain paper-size MLP, single sample via IOBinding."""
    import onnx
    import onnxruntime as ort
    from onnx import TensorProto, helper, numpy_helper

    rng = np.random.default_rng(0)
    sizes = [8, 16, 32, 64, 128, 32, 16, 1]
    nodes, inits, a = [], [], "x"
    for i in range(len(sizes) - 1):
        inits += [numpy_helper.from_array(
            (rng.standard_normal((sizes[i], sizes[i + 1])) / np.sqrt(sizes[i])).astype(
                np.float32), f"w{i}"),
            numpy_helper.from_array(np.zeros(sizes[i + 1], np.float32), f"b{i}")]
        nodes.append(helper.make_node("Gemm", [a, f"w{i}", f"b{i}"], [f"g{i}"]))
        a = f"g{i}"
        if i < len(sizes) - 2:
            nodes.append(helper.make_node("Tanh", [a], [f"t{i}"]))
            a = f"t{i}"
    graphs = {
        "ref: onnxruntime Identity": ([helper.make_node("Identity", ["x"], ["y"])], [], "y", 8),
        _REF_MLP: (nodes, inits, a, 1),
    }
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    rows: list[tuple[str, float, float, float, float]] = []
    batch_x = rng.standard_normal((4096, 8)).astype(np.float32)
    for name, (nds, ins, out, n_out) in graphs.items():
        g = helper.make_graph(nds, "ref", [helper.make_tensor_value_info(
            "x", TensorProto.FLOAT, ["N", 8])], [helper.make_tensor_value_info(
                out, TensorProto.FLOAT, ["N", n_out])], ins)
        m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])
        m.ir_version = 9
        p = d / f"ref{len(rows)}.onnx"
        onnx.save(m, str(p))
        sess = ort.InferenceSession(str(p), opts, providers=["CPUExecutionProvider"])
        x = np.zeros((1, 8), np.float32)
        y = np.zeros((1, n_out), np.float32)
        b = sess.io_binding()
        b.bind_input("x", "cpu", 0, np.float32, [1, 8], x.ctypes.data)
        b.bind_output(out, "cpu", 0, np.float32, [1, n_out], y.ctypes.data)
        n = 2000

        def batch(sess=sess, out=out) -> None:
            for _ in range(25):
                sess.run([out], {"x": batch_x})

        thr = _throughput(batch, 25 * len(batch_x), repeats)
        run_options = ort.RunOptions()
        # as OnnxStepper: graph capture off, so the wrapper finds the entry it looks up
        run_options.add_run_config_entry("gpu_graph_id", "-1")
        for label, ro in (("", None), (", RunOptions", run_options)):
            def loop(run=sess.run_with_iobinding, b=b, n=n, ro=ro) -> None:
                for _ in range(n):
                    run(b, ro)

            wall, cpu = _timed(loop, repeats)
            rows.append((name + label, wall / n * 1e6, cpu / n * 1e6, *thr))
    return rows


def _onnx_rows(obs: LearnedObserver, stem: Path, samples: list[dict[str, float]], rec: Recording,
               repeats: int, notes: list[str]) -> list[tuple[str, float, float, float, float]]:
    """The exported variants of a fitted exportable observer, run by OnnxStepper."""
    name = obs.name
    try:
        from sideslip.export import OnnxStepper, export_onnx
    except ImportError as e:
        notes.append(f"{name} (onnxruntime): skipped ({e})")
        return []
    kind = obs.export_description().kind
    variants: list[tuple[str, dict[str, Any]]] = [
        ("+valid", {}), ("+valid, no σ", {"sigma": False}),
        ("β only", {"validity": False, "sigma": False})]
    if kind == "tcn":
        variants = [("float64 +valid", {}), ("float32 +valid", {"dtype": "float32"}),
                    ("float64 β only", {"validity": False, "sigma": False})]
    elif kind == "mlp":
        variants += [("+valid, opset 20", {"opset": 20}),
                     ("float64 +valid", {"dtype": "float64"})]
    else:
        variants.append(("sequence +valid", {"sequence": True}))
    variants.append(("+valid, input monitor", {"monitor": True}))
    rows: list[tuple[str, float, float, float, float]] = []
    for i, (label, opts) in enumerate(variants):
        monitor = bool(opts.pop("monitor", False))
        p = export_onnx(obs, stem.with_name(f"{stem.name}-{i}.onnx"), **opts)
        runner = OnnxStepper(p, monitor=monitor)
        us = _per_step(runner.step, runner.reset, samples, repeats)
        # the GRU cell and the TCN step through every sample: time them over a shorter log
        stepped = (runner.is_gru and not runner.is_sequence) or runner.is_tcn
        brec = rec.slice(0, STEPPED_BATCH_N) if stepped else rec
        thr = _throughput(functools.partial(runner.run_batch, brec), len(brec), repeats)
        rows.append((f"{name} (onnxruntime, {label})", *us, *thr))
        if runner.is_tcn and not opts and not monitor:
            for n in TCN_STREAMS_PER_CALL:
                rows.append((f"{name} (onnxruntime, {label}, {n} streams a call)",
                             *_streams_per_call(runner, samples, n, repeats), float("nan"),
                             float("nan")))
    return rows


def _streams_per_call(runner: Any, samples: list[dict[str, float]], n_streams: int,
                      repeats: int) -> tuple[float, float]:
    """µs per stream and sample (wall, thread-CPU) of a TCN step file stepping
    ``n_streams`` independent streams in one onnxruntime call (the graph's N rows; stream j
    reads the samples from offset j·len/n on, cyclically), by IOBinding as OnnxStepper
    binds one stream: inputs read in place, each state's two buffers swapped every step."""
    from sideslip.export.metadata import BETA, FAULTS, MEASUREMENTS, SIGMA, T_S, VALID

    graph = runner.graph  # the file's session and its states, under OnnxStepper
    sess, dt = graph.session, graph.dtype
    vals = np.array([graph.values(s) for s in samples], dtype=dt)
    ts = np.array([s["t_s"] for s in samples], dtype=dt)
    shift = [j * len(samples) // n_streams for j in range(n_streams)]
    xs = np.stack([np.roll(vals, -k, axis=0) for k in shift], axis=1)  # (steps, N, C)
    # a shifted stream's times restart at its first sample: a time gap restarts its filter
    tt = np.stack([np.roll(ts, -k) for k in shift], axis=1)[..., None]
    x, t = np.zeros(xs.shape[1:], dt), np.zeros((n_streams, 1), dt)
    faults = np.zeros((n_streams, 1), np.int32)
    outs = [np.zeros((n_streams, 1), dtype=bool if n == VALID else dt) for n in (BETA, VALID,
                                                                               SIGMA)]
    states = [[np.zeros((n_streams, *shape[1:]), dt) for _ in range(2)]
              for _, _, shape in graph.states]
    bindings = []
    for i in range(2):
        b = sess.io_binding()
        for name, arr in ((MEASUREMENTS, x), (T_S, t), (FAULTS, faults)):
            b.bind_input(name, "cpu", 0, arr.dtype, list(arr.shape), arr.ctypes.data)
        for name, arr in zip((BETA, VALID, SIGMA), outs, strict=True):
            b.bind_output(name, "cpu", 0, arr.dtype, list(arr.shape), arr.ctypes.data)
        for (name_in, name_out, _), pair in zip(graph.states, states, strict=True):
            b.bind_input(name_in, "cpu", 0, dt, list(pair[i].shape), pair[i].ctypes.data)
            b.bind_output(name_out, "cpu", 0, dt, list(pair[1 - i].shape),
                          pair[1 - i].ctypes.data)
        bindings.append(b)
    import onnxruntime as ort

    run_options = ort.RunOptions()
    run_options.add_run_config_entry("gpu_graph_id", "-1")  # as OnnxStepper

    def run() -> None:
        for pair in states:
            for buf in pair:
                buf[...] = 0.0
        run_with = sess.run_with_iobinding
        for k in range(len(xs)):
            x[...] = xs[k]
            t[...] = tt[k]
            run_with(bindings[k & 1], run_options)

    wall, cpu = _timed(run, repeats)
    per = len(samples) * n_streams
    return wall / per * 1e6, cpu / per * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--batch-n", type=int, default=200_000)
    ap.add_argument("--observers", default="",
                    help="comma-separated names (default: every registered observer)")
    ap.add_argument("--unfitted-monitor", action="store_true",
                    help="run every observer's input monitor unfitted (UNFITTED: without the "
                         "wheel-speed redundancy checks), to tell their cost from the rest")
    a = ap.parse_args()
    names = [n for n in a.observers.split(",") if n] or list(observer_names())
    train = [turning_recording(n=3000, seed=i, v_mps=8 + 3 * i) for i in range(4)]
    rec = _long(a.batch_n)
    samples = list(rec.slice(0, a.steps).samples())
    rows: list[tuple[str, float, float, float, float]] = []
    notes: list[str] = []
    tmp = tempfile.TemporaryDirectory()
    d = Path(tmp.name)
    rows += _reference_rows(a.repeats, d)
    for name in names:
        traits = observer_traits(name)
        kw = {"preset": "quick", "progress": False} if traits.learned else {}
        try:
            obs = make_observer(name, "stadtpilot-a6", **kw).fit(train[:3], train[3:])
        except (ConfigError, ImportError) as e:
            notes.append(f"{name}: skipped, not importable here ({e})")
            continue
        if a.unfitted_monitor:
            obs.monitor_thresholds = UNFITTED
        mon = Monitored(obs)
        step_us = _per_step(mon.step, mon.reset, samples, a.repeats)
        mon.estimate(rec.slice(0, 1000))  # warm-up (JIT)
        thr = _throughput(functools.partial(mon.estimate, rec), len(rec), a.repeats)
        rows.append((name, *step_us, *thr))
        if isinstance(obs, HybridMLPObserver) and obs.model is not None \
                and name == "hybrid-mlp":
            model = obs.model
            x1 = torch.zeros(1, len(obs.input_channels()))
            b1 = torch.zeros(1, 1)

            def eager(model=model, x1=x1, b1=b1) -> None:
                with torch.no_grad():
                    for _ in range(500):
                        model(x1, b1)

            wall, cpu = _timed(eager, a.repeats)
            rows.append(("hybrid-mlp (torch eager net)", wall / 500 * 1e6, cpu / 500 * 1e6,
                         float("nan"), float("nan")))
        if traits.exportable and isinstance(obs, LearnedObserver):
            rows += _onnx_rows(obs, d / f"{name}-{len(rows)}", samples, rec, a.repeats, notes)
    tmp.cleanup()
    ref = next(r for r in rows if r[0] == _REF_MLP)
    factor_wall, factor_cpu = ref[1] / REFERENCE_MLP_US, ref[2] / REFERENCE_MLP_US
    print(f"{'observer':<50}{'step µs':>9}{'(cpu)':>8}{'batch /s':>11}{'(cpu)':>10}   "
          "targets: ratio wall / cpu (≤ 1 meets it)")
    for name, us, us_cpu, per_s, per_s_cpu in rows:
        parts = []
        if name in TARGET_STEP_US:
            t_us = TARGET_STEP_US[name]
            parts.append(f"step ≤ {t_us:g} µs: {us / t_us:.2f}× / {us_cpu / t_us:.2f}×")
        if name in TARGET_BATCH:
            t = TARGET_BATCH[name]
            parts.append(f"batch ≥ {t:.0e}/s: {t / per_s:.2f}× / {t / per_s_cpu:.2f}×")
        print(f"{name:<50}{us:>9.1f}{us_cpu:>8.1f}{per_s:>11.3g}{per_s_cpu:>10.3g}   "
              f"{'; '.join(parts)}")
    print(f"\nmachine factor: the plain MLP takes {ref[1]:.1f} µs wall / {ref[2]:.1f} µs cpu here "
          f"vs the {REFERENCE_MLP_US} µs reference ({factor_wall:.2f}× / "
          f"{factor_cpu:.2f}×). Step targets scaled by it (cpu):")
    for name, t in TARGET_STEP_US.items():
        row = next((r for r in rows if r[0] == name), None)
        if row is not None:
            print(f"  {name:<50} {row[2]:.1f} µs cpu ≤ {t * factor_cpu:.1f} µs "
                  f"({row[2] / (t * factor_cpu):.2f}×)")
    if a.unfitted_monitor:
        notes.append("every input monitor ran unfitted (--unfitted-monitor): no wheel-speed "
                     "redundancy checks")
    for n in notes:
        print("note:", n)


if __name__ == "__main__":
    main()
