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
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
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

    def get(self, recordings: Sequence[Recording], key: Hashable,
            compute: Callable[[], T]) -> T:
        """What ``compute()`` returns for ``recordings`` and ``key``: computed on the first
        call, the same (read-only) object on the next ones."""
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


__all__ = ["RecordingMemo"]
