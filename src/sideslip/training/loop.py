"""The training loops: plain PyTorch / NumPy, no training framework. The loop owns the device.

Two loops share one configuration (:class:`~.config.TrainConfig`), seeding, thread policy,
progress bar and history:

* :func:`train_mlp` — the hybrid MLP. The net is tiny (≈ 15 k parameters), so at batch 64 an
  eager autograd step is dominated by per-operation overhead (≈ 45 k samples/s with a
  DataLoader on one core). This loop instead runs a hand-written float32 forward/backward
  pass on pre-shuffled arrays sliced per batch, and Adam on one flat parameter vector, with
  the BLAS held at ``num_threads`` threads: by default one numba-compiled function per epoch
  (:mod:`._mlp_numba`; compiled once, ~15 s, then cached on disk), else the same steps from
  Python (:class:`FusedMLP`, :class:`FlatAdam`). Both compute what autograd and
  ``torch.optim.Adam(weight_decay=λ)`` compute (tested against them step by step); see
  ``benchmarks/bench_training.py`` for the speed against the DataLoader baseline.
* :func:`train_sequence` — the hybrid GRU, eager PyTorch autograd on contiguous chunks with a
  loss at every (valid) step, truncated back-propagation through time, fused Adam.

Reproducibility: every random choice (initialisation, shuffling, chunk offsets) comes from
``config.seed``; with one thread the result is bit-identical between runs.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import re
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from tqdm.auto import tqdm

from ..errors import ConfigError
from .config import TrainConfig

F32 = np.float32


# ------------------------------------------------------------------------------ threads
def _openblas_setters() -> list[tuple[Callable[[int], None], Callable[[], int]]]:
    """set/get thread-count functions of every OpenBLAS loaded into this process (Linux)."""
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

    Small networks train faster on one thread (1.3–1.7× measured on 2 cores), and an
    unbounded BLAS competes with other processes on a shared machine.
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


class _EarlyStopper:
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
class FlatAdam:
    """Adam on one flat float32 vector, the update of ``torch.optim.Adam`` (coupled L2)::

        g ← g + λθ;  m ← β1 m + (1−β1) g;  v ← β2 v + (1−β2) g²
        θ ← θ − lr/(1−β1^t) · m / (√v / √(1−β2^t) + ε)
    """

    def __init__(self, theta: NDArray[np.float32], grad: NDArray[np.float32], lr: float,
                 weight_decay: float, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8) -> None:
        self.theta, self.grad = theta, grad
        self.lr, self.wd, self.b1, self.b2, self.eps = lr, weight_decay, *betas, eps
        self.m = np.zeros_like(theta)
        self.v = np.zeros_like(theta)
        self.tmp = np.empty_like(theta)
        self.t = 0

    def step(self) -> None:
        self.t += 1
        g, m, v, tmp = self.grad, self.m, self.v, self.tmp
        if self.wd:
            np.multiply(self.theta, F32(self.wd), out=tmp)
            g += tmp
        m *= F32(self.b1)
        np.multiply(g, F32(1.0 - self.b1), out=tmp)
        m += tmp
        v *= F32(self.b2)
        np.multiply(g, g, out=tmp)
        tmp *= F32(1.0 - self.b2)
        v += tmp
        bc1 = 1.0 - self.b1 ** self.t
        bc2 = 1.0 - self.b2 ** self.t
        np.sqrt(v, out=tmp)
        tmp *= F32(1.0 / math.sqrt(bc2))
        tmp += F32(self.eps)
        np.divide(m, tmp, out=tmp)
        tmp *= F32(-self.lr / bc1)
        self.theta += tmp


class FusedMLP:
    """Float32 forward/backward of a tanh MLP with one extra input column at layer ``inject``.

    Layer i computes ``a_{i+1} = tanh(a_i W_i + b_i)`` (no tanh on the last layer); the input
    of layer ``inject`` is ``[a_inject, extra]``. Parameters live in one flat vector
    ``theta`` (views ``W[i]``, ``b[i]``), gradients in ``grad``.
    """

    def __init__(self, weights: Sequence[tuple[NDArray[Any], NDArray[Any]]], inject: int) -> None:
        sizes = [w.size + b.size for w, b in weights]
        self.theta = np.zeros(sum(sizes), dtype=F32)
        self.grad = np.zeros_like(self.theta)
        self.W: list[NDArray[np.float32]] = []
        self.b: list[NDArray[np.float32]] = []
        self.gW: list[NDArray[np.float32]] = []
        self.gb: list[NDArray[np.float32]] = []
        off = 0
        layout: list[tuple[int, int, int, int]] = []
        for w, b in weights:
            n_in, n_out = w.shape
            layout.append((n_in, n_out, off, off + w.size))
            for store, gstore, shape, n in ((self.W, self.gW, (n_in, n_out), w.size),
                                            (self.b, self.gb, (n_out,), b.size)):
                store.append(self.theta[off:off + n].reshape(shape))
                gstore.append(self.grad[off:off + n].reshape(shape))
                off += n
            self.W[-1][...] = w
            self.b[-1][...] = b
        self.inject = inject
        #: (n_in, n_out, weight offset, bias offset) per layer, for the compiled epoch
        self.layout = tuple(np.array(col, dtype=np.int64) for col in zip(*layout, strict=True))

    def forward(self, x: NDArray[np.float32], extra: NDArray[np.float32],
                keep: bool = False) -> tuple[NDArray[np.float32], list[NDArray[np.float32]]]:
        inputs: list[NDArray[np.float32]] = []
        a = x
        last = len(self.W) - 1
        for i, (w, b) in enumerate(zip(self.W, self.b, strict=True)):
            if i == self.inject:
                a = np.concatenate([a, extra], axis=1)
            if keep:
                inputs.append(a)
            z = a @ w
            z += b
            if i != last:
                np.tanh(z, out=z)
            a = z
        return a, inputs

    def loss_and_grad(self, x: NDArray[np.float32], extra: NDArray[np.float32],
                      y: NDArray[np.float32]) -> float:
        """MSE(ŷ, y) over the batch; fills ``grad`` with its gradient."""
        out, inputs = self.forward(x, extra, keep=True)
        d = out - y
        loss = float(np.dot(d[:, 0], d[:, 0])) / d.shape[0]
        d *= F32(2.0 / d.shape[0])
        for i in range(len(self.W) - 1, -1, -1):
            a_in = inputs[i]
            np.matmul(a_in.T, d, out=self.gW[i])
            np.sum(d, axis=0, out=self.gb[i])
            if i == 0:
                break
            da = d @ self.W[i].T
            a_prev = a_in
            if i == self.inject:  # drop the column of the extra input
                da = da[:, :-1]
                a_prev = a_in[:, :-1]
            # d tanh(z)/dz = 1 − tanh²
            d = da - da * a_prev * a_prev
        return loss

    def mse(self, x: NDArray[np.float32], extra: NDArray[np.float32], y: NDArray[np.float32],
            batch: int = 8192) -> float:
        tot = 0.0
        for s in range(0, x.shape[0], batch):
            out, _ = self.forward(x[s:s + batch], extra[s:s + batch])
            d = (out - y[s:s + batch]).astype(np.float64)
            tot += float(np.sum(d * d))
        return tot / max(1, x.shape[0])

    def export(self) -> list[tuple[NDArray[np.float32], NDArray[np.float32]]]:
        return [(w.copy(), b.copy()) for w, b in zip(self.W, self.b, strict=True)]


@dataclass(frozen=True)
class MLPData:
    """Standardised training (or validation) samples of the hybrid MLP."""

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


def _numba_epoch(kernel: str) -> Callable[..., tuple[float, int]] | None:
    """The compiled epoch of :mod:`._mlp_numba` for ``kernel`` "numba"/"auto", else None."""
    if kernel == "numpy":
        return None
    try:
        from ._mlp_numba import train_epoch
    except ImportError:
        if kernel == "numba":
            raise ConfigError("mlp_kernel='numba' needs numba (pip install numba)") from None
        return None
    return train_epoch  # type: ignore[no-any-return]


def _mlp_weights(model: Any) -> list[tuple[NDArray[np.float32], NDArray[np.float32]]]:
    return [(lin.weight.detach().numpy().T.astype(F32), lin.bias.detach().numpy().astype(F32))
            for lin in model.linear_layers()]


def _load_mlp_weights(model: Any, weights: Sequence[tuple[NDArray[Any], NDArray[Any]]]) -> None:
    with torch.no_grad():
        for lin, (w, b) in zip(model.linear_layers(), weights, strict=True):
            lin.weight.copy_(torch.from_numpy(np.ascontiguousarray(w.T)))
            lin.bias.copy_(torch.from_numpy(b))


def train_mlp(model: Any, train: MLPData, validation: MLPData | None, config: TrainConfig, *,
              rng: np.random.Generator | None = None, desc: str = "hybrid-mlp") -> TrainHistory:
    """Train a :class:`~sideslip.observers.learned.networks.HybridMLP` in place.

    Minimises MSE(ŷ, y) with Adam (``config.lr``, L2 ``config.weight_decay`` as coupled
    weight decay) for ``config.epochs`` epochs of shuffled mini-batches of
    ``config.batch_size`` (the last one may be smaller). ``rng`` drives the shuffling (default:
    seeded from ``config.seed``). With early stopping, the best-validation weights are kept.
    """
    if len(train) == 0:
        raise ConfigError("no training samples (all below the minimum speed or non-finite?)")
    rng = rng if rng is not None else np.random.default_rng(config.seed)
    hist = TrainHistory(n_train=len(train), n_val=len(validation) if validation else 0)
    net = FusedMLP(_mlp_weights(model), model.inject_layer)
    opt = FlatAdam(net.theta, net.grad, config.lr, config.weight_decay)
    stopper = _EarlyStopper(config.early_stopping_patience)
    best = net.theta.copy()
    n, bs = len(train), config.batch_size
    epoch_kernel = _numba_epoch(config.mlp_kernel)
    t0 = time.perf_counter()
    with thread_limit(config.num_threads):
        bar = tqdm(range(config.epochs_for(hist.n_train)), desc=desc,
                   disable=not config.progress, leave=False)
        for epoch in bar:
            perm = rng.permutation(n)
            xs, es, ys = train.x[perm], train.extra[perm], train.y[perm]
            tot = 0.0
            if epoch_kernel is not None:
                tot, opt.t = epoch_kernel(net.theta, net.grad, opt.m, opt.v, opt.t, opt.lr,
                                          opt.b1, opt.b2, opt.eps, opt.wd, *net.layout,
                                          net.inject, xs, es, ys, bs)
            else:
                for s in range(0, n, bs):
                    e = min(n, s + bs)
                    tot += net.loss_and_grad(xs[s:e], es[s:e], ys[s:e]) * (e - s)
                    opt.step()
            hist.train_loss.append(tot / n)
            post = {"loss": f"{tot / n:.4g}"}
            if validation is not None and len(validation):
                val = net.mse(validation.x, validation.extra, validation.y)
                hist.val_loss.append(val)
                post["val"] = f"{val:.4g}"
                improved, stop = stopper.update(epoch, val)
                if improved and config.early_stopping_patience is not None:
                    best[...] = net.theta
                if stop:
                    hist.stopped_early = True
                    net.theta[...] = best
                    bar.set_postfix(post)
                    break
            bar.set_postfix(post)
        bar.close()
    if config.early_stopping_patience is not None and hist.val_loss and not hist.stopped_early:
        net.theta[...] = best  # keep the best-validation weights, as when stopping early
    hist.seconds = time.perf_counter() - t0
    hist.samples_per_s = n * len(hist.train_loss) / hist.seconds if hist.seconds > 0 else 0.0
    hist.best_epoch = stopper.best_epoch if hist.val_loss else len(hist.train_loss) - 1
    _load_mlp_weights(model, net.export())
    return hist


def train_mlp_autograd(model: Any, train: MLPData, config: TrainConfig, *,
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


# ------------------------------------------------------------------------------ sequences
@dataclass(frozen=True)
class SequenceData:
    """One contiguous standardised sequence: features (n, f), target (n,), loss mask (n,)."""

    x: NDArray[np.float32]
    y: NDArray[np.float32]
    mask: NDArray[np.bool_]

    def __len__(self) -> int:
        return int(self.x.shape[0])


def make_chunks(seqs: Sequence[SequenceData], chunk_len: int, rng: np.random.Generator
                ) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
    """Cut every sequence into non-overlapping chunks of ``chunk_len`` from a random offset.

    The offset is drawn per sequence in [0, chunk_len) so that chunk boundaries move from epoch
    to epoch; a sequence shorter than ``chunk_len`` becomes one chunk padded with masked-out
    zeros. Returns (x (c, L, f), y (c, L), mask (c, L) as 0/1 floats).
    """
    xs, ys, ms = [], [], []
    steps = np.arange(chunk_len)
    for s in seqs:
        n = len(s)
        if n == 0:
            continue
        if n < chunk_len:
            pad = chunk_len - n
            xs.append(np.pad(s.x, ((0, pad), (0, 0)))[None])
            ys.append(np.pad(s.y, (0, pad))[None])
            ms.append(np.pad(s.mask.astype(F32), (0, pad))[None])
            continue
        off = int(rng.integers(0, min(chunk_len, n - chunk_len + 1)))
        starts = np.arange(off, n - chunk_len + 1, chunk_len)
        idx = starts[:, None] + steps[None, :]
        xs.append(s.x[idx])
        ys.append(s.y[idx])
        ms.append(s.mask[idx].astype(F32))
    if not xs:
        raise ConfigError("no training sequences to cut into chunks")
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(ms)


def _masked_mse(pred: torch.Tensor, y: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    return torch.sum(m * (pred - y) ** 2) / torch.clamp(torch.sum(m), min=1.0)


def train_sequence(model: torch.nn.Module, train: Sequence[SequenceData],
                   validation: Sequence[SequenceData] | None, config: TrainConfig, *,
                   chunk_len: int, burn_in: int = 0, rng: np.random.Generator | None = None,
                   desc: str = "hybrid-gru") -> TrainHistory:
    """Train a recurrent model ``model(x) -> (ŷ, h)`` on chunks of the training sequences.

    Each epoch: new random chunk offsets (:func:`make_chunks`), shuffled chunks, batches of
    ``config.batch_size`` chunks, hidden state zero at each chunk start, loss = MSE over every
    masked-in step after the first ``burn_in`` steps, back-propagation through the chunk only
    (truncated BPTT), optional gradient-norm clip, Adam (coupled L2 ``weight_decay``).
    Validation: each validation sequence run whole from a zero state.
    """
    rng = rng if rng is not None else np.random.default_rng(config.seed)
    hist = TrainHistory(n_train=int(sum(int(s.mask.sum()) for s in train)),
                        n_val=int(sum(int(s.mask.sum()) for s in validation or ())))
    if hist.n_train == 0:
        raise ConfigError("no training samples (all below the minimum speed or non-finite?)")
    opt = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay,
                           fused=True)
    stopper = _EarlyStopper(config.early_stopping_patience)
    best = {k: v.detach().clone() for k, v in model.state_dict().items()}
    t0 = time.perf_counter()
    n_seen = 0
    with thread_limit(config.num_threads):
        bar = tqdm(range(config.epochs_for(hist.n_train)), desc=desc,
                   disable=not config.progress, leave=False)
        for epoch in bar:
            model.train()
            xc, yc, mc = make_chunks(train, chunk_len, rng)
            if burn_in:
                mc[:, :burn_in] = 0.0
            perm = rng.permutation(xc.shape[0])
            xt, yt, mt = (torch.from_numpy(np.ascontiguousarray(a[perm])) for a in (xc, yc, mc))
            tot, cnt = 0.0, 0.0
            for s in range(0, xt.shape[0], config.batch_size):
                xb, yb, mb = (a[s:s + config.batch_size] for a in (xt, yt, mt))
                opt.zero_grad(set_to_none=True)
                pred, _ = model(xb)
                loss = _masked_mse(pred, yb, mb)
                loss.backward()
                if config.grad_clip is not None:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
                opt.step()
                w = float(mb.sum())
                tot += float(loss.detach()) * w
                cnt += w
                n_seen += int(w)
            hist.train_loss.append(tot / max(cnt, 1.0))
            post = {"loss": f"{hist.train_loss[-1]:.4g}"}
            if validation:
                val = sequence_mse(model, validation)
                hist.val_loss.append(val)
                post["val"] = f"{val:.4g}"
                improved, stop = stopper.update(epoch, val)
                if improved and config.early_stopping_patience is not None:
                    best = {k: v.detach().clone() for k, v in model.state_dict().items()}
                if stop:
                    hist.stopped_early = True
                    model.load_state_dict(best)
                    bar.set_postfix(post)
                    break
            bar.set_postfix(post)
        bar.close()
    if config.early_stopping_patience is not None and hist.val_loss and not hist.stopped_early:
        model.load_state_dict(best)  # keep the best-validation weights
    model.eval()
    hist.seconds = time.perf_counter() - t0
    hist.samples_per_s = n_seen / hist.seconds if hist.seconds > 0 else 0.0
    hist.best_epoch = stopper.best_epoch if hist.val_loss else len(hist.train_loss) - 1
    return hist


def sequence_mse(model: torch.nn.Module, seqs: Sequence[SequenceData]) -> float:
    """Masked MSE of ``model`` over whole sequences, each from a zero hidden state."""
    model.eval()
    tot, cnt = 0.0, 0.0
    with torch.no_grad():
        for s in seqs:
            if not s.mask.any():
                continue
            pred, _ = model(torch.from_numpy(s.x)[None])
            d = (pred[0].numpy().astype(np.float64) - s.y)[s.mask]
            tot += float(np.sum(d * d))
            cnt += d.size
    model.train()
    return tot / max(cnt, 1.0)
