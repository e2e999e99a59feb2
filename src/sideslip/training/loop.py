"""The training loops: plain PyTorch / numba, no training framework. The loop owns the device.

Training is a leaf of the package: it trains anything that satisfies a small protocol
(:class:`DenseChainParams` for :func:`train_mlp`, :class:`~.sequences.SequenceModel` for
:func:`~.sequences.train_sequence`) and knows no observer. Two loops share one configuration
(:class:`~.config.TrainConfig`), and this module's seeding, thread policy and history:

* :func:`train_mlp` — a chain of dense layers (rows of independent samples). The net is tiny, so at batch
  64 an eager autograd step is dominated by per-operation overhead. This loop instead runs
  one compiled function per epoch (:func:`.mlp_epoch.train_epoch`: the shared float32 forward
  pass of :mod:`sideslip.kernels.dense`, a hand-written backward pass and Adam on one flat
  parameter vector) on pre-shuffled arrays, with the BLAS held at ``num_threads`` threads. It
  computes what autograd and ``torch.optim.Adam(weight_decay=λ)`` compute (tested against
  :func:`train_mlp_autograd`, the reference loop); see ``benchmarks/bench_training.py`` for
  the speed against the DataLoader baseline.
* :func:`~.sequences.train_sequence` — recurrent or windowed modules, eager PyTorch autograd on
  contiguous chunks with a loss at every (valid) step, truncated back-propagation through
  time, fused Adam.

Reproducibility: every random choice (initialisation, shuffling, chunk offsets) comes from
``config.seed``; with one thread the result is bit-identical between runs.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import re
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import torch
from numpy.typing import NDArray
from tqdm.auto import tqdm

from ..errors import ConfigError
from ..kernels.dense import PackedChain
from ..progress import bar_disable
from .config import TrainConfig
from .mlp_epoch import chain_sse, train_epoch
from .stream import Chunk

F32 = np.float32
#: Adam's β1, β2 and ε: the defaults of ``torch.optim.Adam``.
ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8


# ------------------------------------------------------------------------------ threads
#: :func:`_openblas_setters`' last answer, by the number of imported modules it was found at.
_SETTERS: dict[int, list[tuple[Callable[[int], None], Callable[[], int]]]] = {}


def _openblas_setters() -> list[tuple[Callable[[int], None], Callable[[], int]]]:
    """set/get thread-count functions of every OpenBLAS loaded into this process (Linux).

    Found by scanning ``/proc/self/maps`` (milliseconds: the inference of every recording
    holds a :func:`thread_limit`), so the answer is kept until the process imports another
    module — the way a new OpenBLAS (NumPy's, SciPy's) comes in."""
    key = len(sys.modules)
    if key not in _SETTERS:
        _SETTERS.clear()
        _SETTERS[key] = _scan_openblas()
    return _SETTERS[key]


def _scan_openblas() -> list[tuple[Callable[[int], None], Callable[[], int]]]:
    out: list[tuple[Callable[[int], None], Callable[[], int]]] = []
    try:
        with open("/proc/self/maps") as f:
            libs = sorted(set(re.findall(r"(/\S*openblas\S*\.so[\w.]*)", f.read())))
    except OSError:
        return out
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for stem in ("scipy_openblas", "openblas"):
            for suffix in ("64_", ""):
                setter = getattr(lib, f"{stem}_set_num_threads{suffix}", None)
                getter = getattr(lib, f"{stem}_get_num_threads{suffix}", None)
                if setter is not None and getter is not None:
                    setter.argtypes = [ctypes.c_int]
                    getter.restype = ctypes.c_int
                    out.append((setter, getter))
                    break
            else:
                continue
            break
    return out


@contextlib.contextmanager
def thread_limit(n: int) -> Iterator[None]:
    """Hold torch's intra-op threads and NumPy's OpenBLAS threads at ``n``, then restore.

    Small networks train faster on one thread, and an unbounded BLAS competes with other
    processes on a shared machine.
    """
    old_torch = torch.get_num_threads()
    blas = _openblas_setters()
    old_blas = [get() for _, get in blas]
    torch.set_num_threads(n)
    for setter, _ in blas:
        setter(n)
    try:
        yield
    finally:
        torch.set_num_threads(old_torch)
        for (setter, _), k in zip(blas, old_blas, strict=True):
            setter(k)


def seed_everything(seed: int) -> np.random.Generator:
    """Seed torch (CPU and any accelerator) and return a NumPy generator for the loop."""
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


# ------------------------------------------------------------------------------ history
@dataclass
class TrainHistory:
    """What happened during training (stored in artifacts' info)."""

    train_loss: list[float] = field(default_factory=list)
    val_loss: list[float] = field(default_factory=list)
    best_epoch: int = -1
    stopped_early: bool = False
    n_train: int = 0
    n_val: int = 0
    seconds: float = 0.0
    samples_per_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"train_loss": self.train_loss, "val_loss": self.val_loss,
                "best_epoch": self.best_epoch, "stopped_early": self.stopped_early,
                "n_train": self.n_train, "n_val": self.n_val, "seconds": self.seconds,
                "samples_per_s": self.samples_per_s}


class EarlyStopper:
    """Tracks the best validation loss; says when ``patience`` epochs brought no improvement
    (never with ``patience=None``)."""

    def __init__(self, patience: int | None) -> None:
        self.patience = patience
        self.best = math.inf
        self.best_epoch = -1
        self.bad = 0

    def update(self, epoch: int, val: float) -> tuple[bool, bool]:
        """(improved, stop)."""
        if val < self.best:
            self.best, self.best_epoch, self.bad = val, epoch, 0
            return True, False
        self.bad += 1
        return False, self.patience is not None and self.bad >= self.patience


# ------------------------------------------------------------------------------ MLP
class DenseLayerParams(Protocol):
    """One dense layer as :func:`train_mlp` reads it: ``y = x @ weight + bias``, then tanh
    if ``tanh``; ``weight`` (n_in, n_out)."""

    @property
    def weight(self) -> NDArray[Any]: ...

    @property
    def bias(self) -> NDArray[Any]: ...

    @property
    def tanh(self) -> bool: ...


class DenseChainParams(Protocol):
    """What :func:`train_mlp` trains: dense layers applied in order, one extra input column
    appended to the input of layer ``inject_at`` (``-1``: none), e.g. the hybrid MLP's
    :class:`~sideslip.observers.learned.spec.DenseChain`."""

    @property
    def layers(self) -> Sequence[DenseLayerParams]: ...

    @property
    def inject_at(self) -> int: ...


#: Trained parameters of a dense chain: ``[(weight (n_in, n_out), bias (n_out,)), ...]``.
DenseWeights = list[tuple[NDArray[np.float32], NDArray[np.float32]]]


@dataclass(frozen=True)
class MLPData:
    """Standardised training (or validation) samples of the hybrid MLP, in memory (a source
    of :func:`train_mlp`, as :class:`~.stream.StreamedRows` is for rows on disk)."""

    x: NDArray[np.float32]  # (n, n_inputs)
    extra: NDArray[np.float32]  # (n, 1): β_kin
    y: NDArray[np.float32]  # (n, 1): target

    @classmethod
    def of(cls, x: NDArray[Any], extra: NDArray[Any], y: NDArray[Any]) -> MLPData:
        return cls(np.ascontiguousarray(x, dtype=F32),
                   np.ascontiguousarray(np.reshape(extra, (-1, 1)), dtype=F32),
                   np.ascontiguousarray(np.reshape(y, (-1, 1)), dtype=F32))

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def epoch(self, rng: np.random.Generator) -> Iterator[Chunk]:
        """Every row once, in one random permutation."""
        perm = rng.permutation(len(self))
        yield self.x[perm], self.extra[perm, 0], self.y[perm, 0]

    def chunks(self) -> Iterator[Chunk]:
        """Every row once, in stored order."""
        yield self.x, self.extra[:, 0], self.y[:, 0]


class RowSource(Protocol):
    """Rows :func:`train_mlp` trains on: their number, an epoch's shuffled chunks (every row
    once) and the unshuffled chunks (the validation loss). :class:`MLPData` (in memory) and
    :class:`~.stream.StreamedRows` (Parquet files, a shuffle buffer) are sources."""

    def __len__(self) -> int: ...

    def epoch(self, rng: np.random.Generator) -> Iterator[Chunk]: ...

    def chunks(self) -> Iterator[Chunk]: ...


#: Rows per block when the validation loss is computed.
_VALIDATION_BLOCK_ROWS = 8192


def _mse(chain: PackedChain, data: RowSource) -> float:
    sse = sum(float(chain_sse(chain.theta, chain.layout, chain.inject, x, e, y,
                              _VALIDATION_BLOCK_ROWS)) for x, e, y in data.chunks())
    return sse / max(1, len(data))


def train_mlp(net: DenseChainParams, train: RowSource, validation: RowSource | None,
              config: TrainConfig, *, rng: np.random.Generator | None = None,
              desc: str = "training") -> tuple[DenseWeights, TrainHistory]:
    """Train the dense chain ``net`` (its weights are the initial values, not changed).

    Minimises MSE(ŷ, y) with Adam (``config.lr``, L2 ``config.weight_decay`` as coupled
    weight decay) for ``config.epochs`` epochs of shuffled mini-batches of
    ``config.batch_size`` (the last one may be smaller), in float32, one compiled epoch at a
    time (:func:`.mlp_epoch.train_epoch`, once per chunk of the source: one chunk in memory,
    one per shuffle buffer from disk). ``rng`` drives the shuffling (default: seeded from
    ``config.seed``). With early stopping, the best-validation weights are kept. Returns the
    trained ``[(weight, bias), ...]`` (float32, in the layout of ``net.layers``) and the
    history.
    """
    if len(train) == 0:
        raise ConfigError("no training samples (all below the minimum speed or non-finite?)")
    rng = rng if rng is not None else np.random.default_rng(config.seed)
    hist = TrainHistory(n_train=len(train), n_val=len(validation) if validation else 0)
    chain = PackedChain.of([(layer.weight, layer.bias, layer.tanh) for layer in net.layers],
                           net.inject_at, dtype=F32)
    theta = chain.theta
    grad, m1, m2 = np.zeros_like(theta), np.zeros_like(theta), np.zeros_like(theta)
    t = 0
    stopper = EarlyStopper(config.early_stopping_patience)
    best = theta.copy()
    n, bs = len(train), config.batch_size
    t0 = time.perf_counter()
    with thread_limit(config.num_threads):
        bar = tqdm(range(config.epochs_for(hist.n_train)), desc=desc,
                   disable=bar_disable(config.progress), leave=False)
        for epoch in bar:
            tot = 0.0
            for xs, es, ys in train.epoch(rng):
                part, t = train_epoch(theta, grad, m1, m2, t, config.lr,
                                      *ADAM_BETAS, ADAM_EPS, config.weight_decay,
                                      chain.layout, chain.inject, xs, es, ys, bs)
                tot += part
            hist.train_loss.append(tot / n)
            post = {"loss": f"{tot / n:.4g}"}
            if validation is not None and len(validation):
                val = _mse(chain, validation)
                hist.val_loss.append(val)
                post["val"] = f"{val:.4g}"
                improved, stop = stopper.update(epoch, val)
                if improved and config.early_stopping_patience is not None:
                    best[...] = theta
                if stop:
                    hist.stopped_early = True
                    theta[...] = best
                    bar.set_postfix(post)
                    break
            bar.set_postfix(post)
        bar.close()
    if config.early_stopping_patience is not None and hist.val_loss and not hist.stopped_early:
        theta[...] = best  # keep the best-validation weights, as when stopping early
    hist.seconds = time.perf_counter() - t0
    hist.samples_per_s = n * len(hist.train_loss) / hist.seconds if hist.seconds > 0 else 0.0
    hist.best_epoch = stopper.best_epoch if hist.val_loss else len(hist.train_loss) - 1
    return [(w.copy(), b.copy()) for w, b in chain.weights()], hist


def train_mlp_autograd(model: torch.nn.Module, train: MLPData, config: TrainConfig, *,
                       rng: np.random.Generator | None = None, dataloader: bool = False,
                       max_steps: int | None = None) -> int:
    """Reference loop: eager autograd + ``torch.optim.Adam`` (tests and the benchmark).

    With ``dataloader=False`` it visits the same batches as :func:`train_mlp` for the same
    ``rng``; with ``dataloader=True`` it is the plain ``DataLoader(shuffle=True)`` loop that
    the benchmark compares against. Returns the number of samples processed.
    """
    rng = rng if rng is not None else np.random.default_rng(config.seed)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    x, e, y = (torch.from_numpy(a) for a in (train.x, train.extra, train.y[:, 0]))
    n, bs, done, steps = len(train), config.batch_size, 0, 0
    with thread_limit(config.num_threads):
        for _ in range(config.epochs):
            if dataloader:
                ds = torch.utils.data.TensorDataset(x, e, y)
                batches: Any = torch.utils.data.DataLoader(ds, batch_size=bs, shuffle=True)
            else:
                perm = torch.from_numpy(rng.permutation(n))
                xs, es, ys = x[perm], e[perm], y[perm]
                batches = ((xs[s:s + bs], es[s:s + bs], ys[s:s + bs]) for s in range(0, n, bs))
            for xb, eb, yb in batches:
                opt.zero_grad(set_to_none=True)
                loss = torch.nn.functional.mse_loss(model(xb, eb), yb)
                loss.backward()
                opt.step()
                done += int(yb.shape[0])
                steps += 1
                if max_steps is not None and steps >= max_steps:
                    return done
    return done
