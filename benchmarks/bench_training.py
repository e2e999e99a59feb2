"""Training speed of the paper's hybrid MLP at batch 64 on one CPU thread.

Prints samples/s (median of ``--runs`` runs) of

* ``compiled``  — :func:`sideslip.training.loop.train_mlp`: one numba-compiled epoch (the
  shared float32 dense-chain forward pass, hand-written backward, flat Adam, pre-shuffled
  arrays): what the observers use (compiled before timing);
* ``eager``     — autograd + ``torch.optim.Adam`` on pre-shuffled tensors sliced per batch;
* ``dataloader``— the plain baseline: ``DataLoader(TensorDataset, shuffle=True)`` + autograd;

and the ratios against the DataLoader baseline, all measured in this run. Optionally
(``--gru``) the hybrid GRU loop in samples (time steps) per second, with the compiled step the
observer trains with (:mod:`sideslip.training.gru_step`) and with eager autograd through
``torch.nn.GRU`` (interleaved runs, medians).

    python benchmarks/bench_training.py
    python benchmarks/bench_training.py --quick    # fewer samples and runs
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from sideslip.observers.learned.networks import (
    HybridGRU,
    HybridMLP,
    gru_spec,
    load_gru_weights,
    mlp_spec,
)
from sideslip.training.config import TrainConfig
from sideslip.training.gru_step import CompiledGRU
from sideslip.training.loop import MLPData, train_mlp, train_mlp_autograd
from sideslip.training.sequences import SequenceData, train_sequence

PAPER_TRAIN_SAMPLES = int(0.8 * 1.03e6)  # paper Section IV: 1.03 M samples, 80 % training


def _data(n: int) -> MLPData:
    rng = np.random.default_rng(0)
    x = rng.standard_normal((n, 8))
    return MLPData.of(x, rng.standard_normal(n), np.tanh(x[:, 0] - 0.5 * x[:, 3]))


def bench_compiled(data: MLPData, cfg: TrainConfig) -> float:
    torch.manual_seed(0)
    chain = mlp_spec(HybridMLP(8))
    t0 = time.perf_counter()
    train_mlp(chain, data, None, cfg)
    return len(data) * cfg.epochs / (time.perf_counter() - t0)


def bench_autograd(data: MLPData, cfg: TrainConfig, dataloader: bool, steps: int) -> float:
    torch.manual_seed(0)
    model = HybridMLP(8)
    t0 = time.perf_counter()
    n = train_mlp_autograd(model, data, cfg, dataloader=dataloader, max_steps=steps)
    return n / (time.perf_counter() - t0)


def bench_gru(n_seq: int, cfg: TrainConfig, compiled: bool) -> float:
    """The hybrid GRU loop in samples (time steps) per second: the compiled step the observer
    trains with (:class:`~sideslip.training.gru_step.CompiledGRU`), or eager autograd."""
    rng = np.random.default_rng(0)
    seqs = [SequenceData(rng.standard_normal((5000, 9)).astype(np.float32),
                         rng.standard_normal(5000).astype(np.float32), np.ones(5000, bool))
            for _ in range(n_seq)]
    torch.manual_seed(0)
    model = HybridGRU(9)
    step = (CompiledGRU(gru_spec(model), cfg, lambda w: load_gru_weights(model, *w))
            if compiled else None)
    hist = train_sequence(model, seqs, None, cfg, chunk_len=100, compiled=step)
    return hist.samples_per_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=100_000, help="training samples per epoch")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--baseline-steps", type=int, default=1500,
                    help="optimiser steps per run of the autograd loops")
    ap.add_argument("--quick", action="store_true", help="fewer samples and runs")
    ap.add_argument("--gru", action="store_true", help="also time the GRU loop")
    args = ap.parse_args()
    if args.quick:
        args.samples, args.runs, args.baseline_steps = 40_000, 3, 600
    cfg = TrainConfig(epochs=1, batch_size=64, progress=False, num_threads=1)
    data = _data(args.samples)
    bench_compiled(MLPData.of(data.x[:256], data.extra[:256], data.y[:256]), cfg)  # JIT
    res: dict[str, list[float]] = {"compiled": [], "eager": [], "dataloader": []}
    for _ in range(args.runs):  # interleaved, so that load changes hit every loop alike
        res["compiled"].append(bench_compiled(data, cfg))
        res["eager"].append(bench_autograd(data, cfg, False, args.baseline_steps))
        res["dataloader"].append(bench_autograd(data, cfg, True, args.baseline_steps))
    med = {k: statistics.median(v) for k, v in res.items()}
    print(f"hybrid MLP (paper sizes, 8 inputs), batch 64, 1 thread, torch {torch.__version__}")
    for k, v in med.items():
        runs = ", ".join(f"{x / 1e3:.1f}" for x in res[k])
        print(f"  {k:<10s} {v / 1e3:8.1f} k samples/s  (runs: {runs} k)   "
              f"x{v / med['dataloader']:.2f} vs dataloader")
    mins = PAPER_TRAIN_SAMPLES * 30 / med["compiled"] / 60
    print(f"  paper-sized training (0.82 M samples x 30 epochs) at the compiled rate: "
          f"{mins:.1f} min")
    if args.gru:
        gcfg = TrainConfig(epochs=2, batch_size=16, progress=False, grad_clip=1.0)
        bench_gru(1, TrainConfig(epochs=1, batch_size=16, progress=False), True)  # JIT
        g: dict[str, list[float]] = {"compiled": [], "eager": []}
        for _ in range(args.runs):
            g["compiled"].append(bench_gru(4, gcfg, True))
            g["eager"].append(bench_gru(4, gcfg, False))
        gm = {k: statistics.median(v) for k, v in g.items()}
        for k in g:
            print(f"hybrid GRU {k} (hidden 64, chunks of 100, batch 16): {gm[k] / 1e3:.1f} "
                  f"k samples/s  x{gm[k] / gm['eager']:.2f} vs eager")


if __name__ == "__main__":
    main()
