"""The sequence training loop: a recurrent (or windowed) torch module on chunks of contiguous
sequences, eager PyTorch autograd, truncated back-propagation through time, fused Adam.

:func:`train_sequence` trains a recurrent module (and, through :mod:`.windows`, a windowed
one) on standardised sequences (:class:`SequenceData`) held in memory or given in buffers by a
:class:`SequenceSource` (e.g. :class:`~.stream.StreamedSequences`, from Parquet). Seeding,
thread policy and history are those of :mod:`.loop`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch
from numpy.typing import NDArray
from tqdm.auto import tqdm

from ..errors import ConfigError
from ..progress import bar_disable
from .config import TrainConfig
from .loop import F32, EarlyStopper, TrainHistory, thread_limit


class SequenceModel(Protocol):
    """What :func:`train_sequence` trains: a torch module mapping standardised features
    (batch, time, f) to (ŷ (batch, time), final hidden state), from a zero state."""

    def __call__(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]: ...

    def parameters(self, recurse: bool = True) -> Iterator[torch.nn.Parameter]: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state_dict: Mapping[str, Any], strict: bool = True,
                        assign: bool = False) -> Any: ...

    def train(self, mode: bool = True) -> Any: ...

    def eval(self) -> Any: ...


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


class CompiledStep(Protocol):
    """An optimiser step that replaces autograd in :func:`train_sequence` (e.g.
    :class:`~.gru_step.CompiledGRU`): it holds the weights and the optimiser state, minimises
    the masked MSE (with the clip and Adam of the loop's configuration), and writes its
    weights into the module being trained on :meth:`write`."""

    def step(self, x: NDArray[np.float32], y: NDArray[np.float32],
             m: NDArray[np.float32]) -> float: ...

    def write(self) -> None: ...


def _masked_mse(pred: torch.Tensor, y: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    return torch.sum(m * (pred - y) ** 2) / torch.clamp(torch.sum(m), min=1.0)


def _gru_forward(model: Any, x: torch.Tensor) -> torch.Tensor:
    return model(x)[0]


def train_sequence(model: SequenceModel, train: Sequence[SequenceData] | SequenceSource,
                   validation: Sequence[SequenceData] | SequenceSource | None,
                   config: TrainConfig, *,
                   chunk_len: int, burn_in: int = 0, rng: np.random.Generator | None = None,
                   desc: str = "training",
                   forward: Callable[[Any, torch.Tensor], torch.Tensor] = _gru_forward,
                   loss: Callable[[torch.Tensor, torch.Tensor, torch.Tensor],
                                  torch.Tensor] | None = None,
                   validate: Callable[[Any, Sequence[SequenceData]], float] | None = None,
                   compiled: CompiledStep | None = None) -> TrainHistory:
    """Train a recurrent model ``model(x) -> (ŷ, h)`` on chunks of the training sequences.

    Each epoch: new random chunk offsets (:func:`make_chunks`), shuffled chunks, batches of
    ``config.batch_size`` chunks, hidden state zero at each chunk start, loss = MSE over every
    masked-in step after the first ``burn_in`` steps, back-propagation through the chunk only
    (truncated BPTT), optional gradient-norm clip, Adam (coupled L2 ``weight_decay``).
    Validation: each validation sequence run whole from a zero state.

    ``train`` and ``validation`` are lists of sequences in memory, or sources that give them
    in buffers (:class:`SequenceSource`, e.g. :class:`~.stream.StreamedSequences` from
    Parquet): each buffer is cut into chunks and shuffled on its own, so memory holds one
    buffer; a list is one buffer (the same draws as a source whose sequences fit one).

    Other models: ``forward(model, x)`` gives the prediction whose ``loss(pred, y, mask)``
    (default: the masked MSE) is minimised, and ``validate(model, sequences)`` the validation
    loss (default: :func:`sequence_mse`).

    ``compiled``: the optimiser steps are its (:class:`CompiledStep`, which minimises the
    default masked MSE; the epochs, chunks, batches, validation and early stopping are this
    loop's), the module receives its weights after every epoch; None: eager autograd and
    ``torch.optim.Adam`` (fused) on ``model``.
    """
    if compiled is not None and (loss is not None or forward is not _gru_forward):
        raise ConfigError("train_sequence: a compiled step minimises the masked MSE of the "
                          "model's own forward pass, not a given loss or forward")
    loss_of = loss or _masked_mse
    val_of = validate or sequence_mse
    rng = rng if rng is not None else np.random.default_rng(config.seed)
    src = _sequence_source(train)
    vsrc = _sequence_source(validation) if validation is not None and len(validation) else None
    hist = TrainHistory(n_train=src.n_masked, n_val=vsrc.n_masked if vsrc is not None else 0)
    if hist.n_train == 0:
        raise ConfigError("no training samples (all below the minimum speed or non-finite?)")
    opt = None if compiled is not None else torch.optim.Adam(
        model.parameters(), lr=config.lr, weight_decay=config.weight_decay, fused=True)
    stopper = EarlyStopper(config.early_stopping_patience)
    best = {k: v.detach().clone() for k, v in model.state_dict().items()}
    t0 = time.perf_counter()
    n_seen = 0
    with thread_limit(config.num_threads):
        bar = tqdm(range(config.epochs_for(hist.n_train)), desc=desc,
                   disable=bar_disable(config.progress), leave=False)
        for epoch in bar:
            model.train()
            tot, cnt = 0.0, 0.0
            for buffer in src.buffers(rng):
                xc, yc, mc = make_chunks(buffer, chunk_len, rng)
                if burn_in:
                    mc[:, :burn_in] = 0.0
                perm = rng.permutation(xc.shape[0])
                xs, ys, ms = (np.ascontiguousarray(a[perm]) for a in (xc, yc, mc))
                xt, yt, mt = (torch.from_numpy(a) for a in (xs, ys, ms))
                for s in range(0, xt.shape[0], config.batch_size):
                    batch = slice(s, s + config.batch_size)
                    w = float(mt[batch].sum())
                    if compiled is not None:
                        value = compiled.step(xs[batch], ys[batch], ms[batch])
                    else:
                        assert opt is not None
                        opt.zero_grad(set_to_none=True)
                        step_loss = loss_of(forward(model, xt[batch]), yt[batch], mt[batch])
                        step_loss.backward()
                        if config.grad_clip is not None:
                            torch.nn.utils.clip_grad_norm_(model.parameters(),
                                                           config.grad_clip)
                        opt.step()
                        value = float(step_loss.detach())
                    tot += value * w
                    cnt += w
                    n_seen += int(w)
            if compiled is not None:
                compiled.write()
            hist.train_loss.append(tot / max(cnt, 1.0))
            post = {"loss": f"{hist.train_loss[-1]:.4g}"}
            if vsrc is not None:
                val = _validation_loss(val_of, model, vsrc)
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


class SequenceSource(Protocol):
    """Sequences :func:`train_sequence` trains on, in buffers: their number, the masked-in
    samples, and the buffers of an epoch (``rng``: the order; None: stored order)."""

    @property
    def n_masked(self) -> int: ...

    def __len__(self) -> int: ...

    def buffers(self, rng: np.random.Generator | None) -> Iterator[list[SequenceData]]: ...


@dataclass(frozen=True)
class _InMemory:
    """A list of sequences as one buffer."""

    seqs: Sequence[SequenceData]

    @property
    def n_masked(self) -> int:
        return int(sum(int(s.mask.sum()) for s in self.seqs))

    def __len__(self) -> int:
        return len(self.seqs)

    def buffers(self, rng: np.random.Generator | None) -> Iterator[list[SequenceData]]:
        yield list(self.seqs)


def _sequence_source(seqs: Sequence[SequenceData] | SequenceSource) -> SequenceSource:
    return _InMemory(seqs) if isinstance(seqs, Sequence) else seqs


def _validation_loss(val_of: Callable[[Any, Sequence[SequenceData]], float], model: Any,
                     source: SequenceSource) -> float:
    """``val_of`` over every sequence of ``source``: of the one buffer, or the buffers'
    losses weighted by their masked-in samples (``val_of`` is a masked mean)."""
    parts = []
    for buf in source.buffers(None):
        parts.append((val_of(model, buf), sum(int(s.mask.sum()) for s in buf)))
    if len(parts) == 1:
        return parts[0][0]
    n = sum(w for _, w in parts)
    return sum(v * w for v, w in parts) / max(n, 1)


def sequence_mse(model: SequenceModel, seqs: Sequence[SequenceData],
                 forward: Callable[[Any, torch.Tensor], torch.Tensor] = _gru_forward) -> float:
    """Masked MSE of ``model`` over whole sequences, each from a zero state; ``forward(model,
    x)`` gives the prediction (batch, time)."""
    model.eval()
    tot, cnt = 0.0, 0.0
    with torch.no_grad():
        for s in seqs:
            if not s.mask.any():
                continue
            pred = forward(model, torch.from_numpy(s.x)[None])
            d = (pred[0].numpy().astype(np.float64) - s.y)[s.mask]
            tot += float(np.sum(d * d))
            cnt += d.size
    model.train()
    return tot / max(cnt, 1.0)
