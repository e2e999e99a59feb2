"""Training samples that do not fit in memory: read from Parquet files as a stream.

Two layouts, one Parquet file per drive, float64 columns ``x0 … x{k−1}`` and ``y``:

* **rows** (:func:`write_rows`, :class:`RowFiles`) — independent samples (the hybrid MLP),
  in row groups of :data:`ROW_GROUP_ROWS`;
* **sequences** (:func:`write_sequences`, :class:`SequenceFiles`) — contiguous pieces (the
  hybrid GRU) with a ``mask`` column (the samples in the loss), one row group per piece, so
  a piece is always read whole.

Both are read the same way:

* **first pass** — ``moments()``: count, mean, variance, min and max of every column (of the
  masked rows for sequences), a buffer at a time, merged (Chan, Golub & LeVeque 1979: for
  parts A, B with counts n_A, n_B, means μ, sums of squared deviations M, δ = μ_B − μ_A:
  μ = μ_A + δ·n_B/n, M = M_A + M_B + δ²·n_A·n_B/n), so the standardisation is fitted without
  holding the rows;
* **epochs** — each epoch visits the row groups in a seeded random order, fills a shuffle
  buffer of at least ``buffer_rows`` rows from consecutive groups and hands it to the
  training loop: rows permuted (:meth:`RowFiles.stream` for :func:`~.loop.train_mlp`), or
  sequences cut into chunks and the chunks permuted (:meth:`SequenceFiles.sequences` for
  :func:`~.sequences.train_sequence`); then the next buffer. Memory is bounded by the buffer.
  Where every row fits in one buffer, the groups keep their stored order and the one buffer
  is shuffled by the same draws as the in-memory path, so both train the same model.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError
from ..files import atomic_path

#: Rows per Parquet row group of a written file (the unit of reading).
ROW_GROUP_ROWS = 65_536
#: Default shuffle-buffer size, rows (≈ 90 MB of float64 rows of the hybrid MLP).
BUFFER_ROWS = 1_000_000

#: (x (m, k), extra (m,), y (m,)) float32 rows ready for the compiled epoch.
Chunk = tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]
#: Raw feature rows (m, k) float64 and targets (m,) → a :data:`Chunk` (the standardisation).
Transform = Callable[[NDArray[np.float64], NDArray[np.float64]], Chunk]


@dataclass(frozen=True)
class RunningMoments:
    """Count, mean, sum of squared deviations ``m2``, min and max per column of rows seen so
    far; :meth:`merge` combines two parts exactly as one pass over both would (up to
    rounding)."""

    n: int
    mean: NDArray[np.float64]
    m2: NDArray[np.float64]
    lo: NDArray[np.float64]
    hi: NDArray[np.float64]

    @classmethod
    def of(cls, x: NDArray[np.floating]) -> RunningMoments:
        """The moments of the rows of ``x`` (n, k) (or of a 1-D array as one column)."""
        a = np.asarray(x, dtype=np.float64)
        a = a[:, None] if a.ndim == 1 else a
        if a.shape[0] == 0:
            z = np.zeros(a.shape[1])
            return cls(0, z, z.copy(), np.full(a.shape[1], np.inf), np.full(a.shape[1], -np.inf))
        mean = a.mean(axis=0)
        d = a - mean
        return cls(int(a.shape[0]), mean, np.sum(d * d, axis=0), a.min(axis=0), a.max(axis=0))

    def merge(self, other: RunningMoments) -> RunningMoments:
        """The moments of both parts' rows."""
        if other.n == 0:
            return self
        if self.n == 0:
            return other
        n = self.n + other.n
        delta = other.mean - self.mean
        return RunningMoments(n, self.mean + delta * (other.n / n),
                              self.m2 + other.m2 + delta * delta * (self.n * other.n / n),
                              np.minimum(self.lo, other.lo), np.maximum(self.hi, other.hi))

    @property
    def std(self) -> NDArray[np.float64]:
        """Population standard deviation √(m2 / n) (as ``numpy.std``)."""
        return np.sqrt(self.m2 / max(self.n, 1))


def _columns(x: NDArray[np.floating], y: NDArray[np.floating]) -> dict[str, NDArray[Any]]:
    a = np.asarray(x, dtype=np.float64)
    t = np.asarray(y, dtype=np.float64)
    if a.ndim != 2 or t.shape != (a.shape[0],):
        raise ConfigError(f"rows {a.shape} and targets {t.shape} do not match")
    return {**{f"x{j}": a[:, j] for j in range(a.shape[1])}, "y": t}


def write_rows(path: str | Path, x: NDArray[np.floating], y: NDArray[np.floating]) -> Path:
    """Write feature rows ``x`` (n, k) and targets ``y`` (n,) to the Parquet file ``path``
    (columns ``x0 … x{k−1}``, ``y``; float64; row groups of :data:`ROW_GROUP_ROWS`), under a
    temporary name first, then renamed: a reader never sees half a file."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(path)
    with atomic_path(out) as tmp:
        pq.write_table(pa.table(_columns(x, y)), tmp, row_group_size=ROW_GROUP_ROWS)
    return out


def write_sequences(path: str | Path,
                    pieces: Sequence[tuple[NDArray[np.floating], NDArray[np.floating],
                                           NDArray[np.bool_]]]) -> Path:
    """Write contiguous sequences (features (n, k), targets (n,), loss mask (n,) each) to the
    Parquet file ``path``, one row group per sequence (columns ``x0 … x{k−1}``, ``y``,
    ``mask``), under a temporary name first, then renamed: :class:`SequenceFiles` reads them
    back whole."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(path)
    with atomic_path(out) as tmp:
        writer = None
        try:
            for x, y, mask in pieces:
                table = pa.table({**_columns(x, y), "mask": np.asarray(mask, dtype=bool)})
                if writer is None:
                    writer = pq.ParquetWriter(tmp, table.schema)
                writer.write_table(table, row_group_size=max(1, table.num_rows))
        finally:
            if writer is not None:
                writer.close()
        if writer is None:
            raise ConfigError(f"{out}: no sequence to write")
    return out


@dataclass(frozen=True)
class _Group:
    path: Path
    index: int
    n_rows: int


@dataclass(frozen=True)
class RowFiles:
    """Feature rows in Parquet files (:func:`write_rows`), read group by group."""

    paths: tuple[Path, ...]
    buffer_rows: int = BUFFER_ROWS

    def __post_init__(self) -> None:
        if self.buffer_rows < 1:
            raise ConfigError(f"the shuffle buffer must hold at least one row, got "
                              f"{self.buffer_rows}")

    @cached_property
    def _groups(self) -> tuple[_Group, ...]:
        import pyarrow.parquet as pq

        out = []
        for p in self.paths:
            meta = pq.read_metadata(p)
            out += [_Group(Path(p), i, meta.row_group(i).num_rows)
                    for i in range(meta.num_row_groups) if meta.row_group(i).num_rows]
        return tuple(out)

    def __len__(self) -> int:
        return sum(g.n_rows for g in self._groups)

    @cached_property
    def n_columns(self) -> int:
        """k, the feature columns (0 without rows)."""
        import pyarrow.parquet as pq

        if not self._groups:
            return 0
        return sum(n.startswith("x") for n in pq.read_schema(self._groups[0].path).names)

    def _read(self, groups: Sequence[_Group]) -> tuple[NDArray[np.float64],
                                                       NDArray[np.float64]]:
        xs, ys = [], []
        for g in groups:
            x, y, _ = self._group(g)
            xs.append(x)
            ys.append(y)
        return np.concatenate(xs), np.concatenate(ys)

    def _group(self, g: _Group) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                         NDArray[np.bool_]]:
        """One row group: features, targets and the loss mask (every row of a rows file)."""
        import pyarrow.parquet as pq

        t = pq.ParquetFile(g.path).read_row_group(g.index)
        x = np.column_stack([t.column(f"x{j}").to_numpy() for j in range(self.n_columns)])
        mask = (t.column("mask").to_numpy(zero_copy_only=False).astype(bool)
                if "mask" in t.column_names else np.ones(t.num_rows, dtype=bool))
        return x, t.column("y").to_numpy(), mask

    def _batches(self, order: Sequence[int]) -> Iterator[list[_Group]]:
        """Consecutive groups of ``order`` in batches of ≥ ``buffer_rows`` rows (the last
        one smaller)."""
        take: list[_Group] = []
        rows = 0
        for i in order:
            take.append(self._groups[i])
            rows += self._groups[i].n_rows
            if rows >= self.buffer_rows:
                yield take
                take, rows = [], 0
        if take:
            yield take

    def _buffers(self, order: Sequence[int]) -> Iterator[tuple[NDArray[np.float64],
                                                             NDArray[np.float64]]]:
        """Consecutive groups of ``order`` read into buffers of ≥ ``buffer_rows`` rows."""
        for take in self._batches(order):
            yield self._read(take)

    def moments(self) -> tuple[RunningMoments, RunningMoments]:
        """The first pass: moments of the feature columns and of the target over every
        row in the loss (all rows of a rows file; the masked-in ones of sequences), a buffer
        at a time (one buffer: the moments of all rows at once, as an in-memory fit computes
        them)."""
        mx = my = None
        for take in self._batches(range(len(self._groups))):
            parts = [self._group(g) for g in take]
            bx = RunningMoments.of(np.concatenate([x[m] for x, _, m in parts]))
            by = RunningMoments.of(np.concatenate([y[m] for _, y, m in parts]))
            mx, my = (bx, by) if mx is None or my is None else (mx.merge(bx), my.merge(by))
        if mx is None or my is None or mx.n == 0:
            raise ConfigError("no training rows in the streamed data set")
        return mx, my

    def stream(self, transform: Transform) -> StreamedRows:
        """These rows as a training source, each buffer mapped by ``transform``."""
        return StreamedRows(self, transform)


@dataclass(frozen=True)
class StreamedRows:
    """A source of :func:`~.loop.train_mlp` (``len``, ``epoch``, ``chunks``) over
    :class:`RowFiles`."""

    files: RowFiles
    transform: Transform

    def __len__(self) -> int:
        return len(self.files)

    def epoch(self, rng: np.random.Generator) -> Iterator[Chunk]:
        """Every row once, in shuffle buffers (module docstring)."""
        n_groups = len(self.files._groups)
        one_buffer = len(self.files) <= self.files.buffer_rows
        order = range(n_groups) if one_buffer else rng.permutation(n_groups).tolist()
        for x, y in self.files._buffers(order):
            perm = rng.permutation(x.shape[0])
            yield self.transform(x[perm], y[perm])

    def chunks(self) -> Iterator[Chunk]:
        """Every row once, in stored order (the validation loss)."""
        for x, y in self.files._buffers(range(len(self.files._groups))):
            yield self.transform(x, y)


#: Raw features (n, k), targets (n,) and loss mask (n,) of one sequence → what
#: :func:`~.sequences.train_sequence` trains on (its standardised ``SequenceData``).
SequenceTransform = Callable[[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]], Any]


@dataclass(frozen=True)
class SequenceFiles(RowFiles):
    """Contiguous training sequences in Parquet files (:func:`write_sequences`), a row group
    each, read sequence by sequence; :meth:`~RowFiles.moments` are those of the masked rows
    (the samples trained on), as an in-memory fit computes them."""

    def sequences(self, transform: SequenceTransform) -> StreamedSequences:
        """These sequences as a source of :func:`~.sequences.train_sequence`."""
        return StreamedSequences(self, transform)


@dataclass(frozen=True)
class StreamedSequences:
    """A source of :func:`~.sequences.train_sequence` over :class:`SequenceFiles`: each epoch the
    sequences in a seeded random order (their stored order where all fit one buffer), whole,
    in buffers of at least ``buffer_rows`` rows."""

    files: SequenceFiles
    transform: SequenceTransform

    def __len__(self) -> int:
        return len(self.files._groups)

    @cached_property
    def n_masked(self) -> int:
        """The samples trained on (masked in)."""
        import pyarrow.parquet as pq

        n = 0
        for p in self.files.paths:
            n += int(np.count_nonzero(pq.read_table(p, columns=["mask"]).column(0)
                                      .to_numpy(zero_copy_only=False)))
        return n

    def buffers(self, rng: np.random.Generator | None) -> Iterator[list[Any]]:
        """The sequences, transformed, in buffers (``rng`` None: stored order)."""
        n_groups = len(self.files._groups)
        one_buffer = len(self.files) <= self.files.buffer_rows
        order = (range(n_groups) if rng is None or one_buffer
                 else rng.permutation(n_groups).tolist())
        for take in self.files._batches(order):
            yield [self.transform(*self.files._group(g)) for g in take]
