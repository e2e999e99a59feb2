"""A bounded memo of what is computed from recordings, keyed by the recordings themselves.

A :class:`~sideslip.signals.recording.Recording` cannot change: a frozen dataclass whose
arrays are read-only copies made at construction. What a pure function computes from one
recording object therefore stays true of that object, and a process that asks again (the
benchmark's worker fits fourteen observers on the same split; every fit asks for the input
monitor's limits on the training drives and its bits on every recording) can be given the
first answer instead of the same arithmetic again: the same numbers, bit for bit, since
they are the same arrays.

:class:`RecordingMemo` keys an entry on the identity of the recordings it was computed from
and on a key of everything else the computation reads (the vehicle, the monitor's limits:
their ``repr``, which writes every float exactly). It holds the recordings of each entry, so
that no identity can be reused by a new object while the entry lives, and forgets the least
recently used entries beyond its byte budget (which counts the recordings it holds). What it
hands out is read-only (an array the memo gives twice must not be changed by the first
caller).

The memos keep answers only inside :func:`memoising` (the benchmark's fits: in its process
and in each of its workers); elsewhere ``get`` computes and keeps nothing, so that a
long-lived process that reads each drive once (a fleet worker, a live stream, a command over
a folder of logs) holds no recording for an answer nobody asks for again. Leaving the
outermost scope forgets every entry.
"""

from __future__ import annotations

import threading
import weakref
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, Generic, TypeVar

import numpy as np

from .recording import Recording

T = TypeVar("T")


def _nbytes(value: Any) -> int:
    """Bytes of the arrays in ``value`` (an array, or a tuple of them and small objects)."""
    if isinstance(value, np.ndarray):
        return int(value.nbytes)
    if isinstance(value, tuple):
        return sum(_nbytes(v) for v in value)
    return 0


def _read_only(value: T) -> T:
    """``value`` with its arrays made read-only (in place: they are the memo's own)."""
    if isinstance(value, np.ndarray):
        value.setflags(write=False)
    elif isinstance(value, tuple):
        for v in value:
            _read_only(v)
    return value


#: Every memo of the process (cleared when the outermost :func:`memoising` scope ends).
_MEMOS: weakref.WeakSet[RecordingMemo[Any]] = weakref.WeakSet()
#: Open :func:`memoising` scopes of the process (> 0: the memos keep their answers).
_depth = 0
_depth_lock = threading.Lock()


@contextmanager
def memoising() -> Iterator[None]:
    """A scope in which the process's memos keep their answers; the outermost one forgets
    them all when it ends (nested scopes, e.g. a benchmark inside a test's, keep them)."""
    global _depth
    with _depth_lock:
        _depth += 1
    try:
        yield
    finally:
        with _depth_lock:
            _depth -= 1
            last = _depth == 0
        if last:
            for memo in list(_MEMOS):
                memo.clear()


def memoising_forever() -> None:
    """Open a :func:`memoising` scope for the rest of the process (a benchmark's worker
    process, which ends with the pool)."""
    global _depth
    with _depth_lock:
        _depth += 1


def is_memoising() -> bool:
    """Whether a :func:`memoising` scope is open in this process."""
    return _depth > 0


class RecordingMemo(Generic[T]):
    """Results of one computation on recordings: at most ``max_entries`` of them and
    ``max_bytes`` of arrays (the least recently used go first; an entry larger than that is
    not kept)."""

    def __init__(self, name: str, max_bytes: int, max_entries: int = 4096) -> None:
        self.name = name
        self.max_bytes = max_bytes
        self.max_entries = max_entries
        self._entries: OrderedDict[tuple[Hashable, ...],
                                   tuple[tuple[Recording, ...], T, int]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0
        _MEMOS.add(self)

    def get(self, recordings: Sequence[Recording], key: Hashable,
            compute: Callable[[], T]) -> T:
        """What ``compute()`` returns for ``recordings`` and ``key``: computed on the first
        call, the same (read-only) object on the next ones, inside a :func:`memoising`
        scope; outside one, computed each time and not kept."""
        if not is_memoising():
            return _read_only(compute())
        recs = tuple(recordings)
        full = (tuple(id(r) for r in recs), key)
        with self._lock:
            entry = self._entries.get(full)
            if entry is not None:
                self._entries.move_to_end(full)
                self.hits += 1
                return entry[1]
        value = _read_only(compute())
        # the recordings count too: the entry keeps them alive
        size = _nbytes(value) + sum(r.t_s.nbytes * (1 + len(r.channels)) for r in recs)
        with self._lock:
            self.misses += 1
            if size <= self.max_bytes and full not in self._entries:
                self._entries[full] = (recs, value, size)
                self._bytes += size
                while self._bytes > self.max_bytes or len(self._entries) > self.max_entries:
                    _, (_, _, dropped) = self._entries.popitem(last=False)
                    self._bytes -= dropped
        return value

    def clear(self) -> None:
        """Forget every entry (and the recordings they hold)."""
        with self._lock:
            self._entries.clear()
            self._bytes = 0

    def __len__(self) -> int:
        return len(self._entries)


__all__ = ["RecordingMemo", "is_memoising", "memoising", "memoising_forever"]
