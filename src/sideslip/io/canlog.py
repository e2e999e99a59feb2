"""CAN logs with the car's DBC: candump (``.log``), Vector ASC (``.asc``) and BLF (``.blf``).

The frames are read with python-can's log readers and decoded with the DBC through cantools
(extra ``logs``) by :class:`~.dbc.FrameDecoder`, the decode the live bus
(:mod:`sideslip.io.live`) uses too. The mapping (:mod:`sideslip.io.mapping`, :class:`~.bus_mapping.CanSignal`)
names, per channel, the DBC signal (and its message, frame ID, multiplexer value and direction
signal where needed); ``[log].dbc`` is the DBC file, relative to the mapping file.

* **Units and scaling** come from the DBC: cantools applies its factor and offset, and the
  signal's unit string is converted to SI by :func:`sideslip.units.to_si`. A mapping ``unit``
  overrides the DBC's (a note says so); ``sign``, ``scale``, ``offset`` and
  ``steering_wheel`` apply as for a column (:meth:`ColumnSpec.apply`).
* **Magnitude + direction**: with ``sign_signal``, the channel is
  ``−x`` where the direction signal of the same frame equals ``sign_negative``, else ``x``.
* **Clipping**: a decoded value at (or beyond) the signal's DBC range limit (within half a
  resolution step) is counted per channel; the notes and ``meta.extra["dbc_clipped"]`` say how
  many and where the first is, and a warning is raised. (The validation then refuses a
  channel that saturates, as for every reader: :func:`sideslip.signals.validation.check_live`.)
* **Time**: each signal keeps its frames' time stamps; ``t_s`` = 0 at the first mapped frame,
  whose absolute time is ``meta.extra["time_origin_ns"]`` (ns since the epoch where the log
  has absolute times). The signals are brought onto one grid by
  :func:`sideslip.io.common.finish_streams`: a signal faster than the grid is low-pass filtered
  (Butterworth, zero phase, at 0.8 × the grid's Nyquist frequency) before it is linearly
  interpolated; a slower one is linearly interpolated; a direction bit is applied frame by
  frame before (so it is never interpolated). The signal rates are in the notes and in
  ``meta.extra["signal_rates_hz"]`` (``sideslip info`` shows them).
* **Never silently dropped**: a frame of a mapped ID that does not decode (wrong length, a
  multiplexer value the DBC does not know) is counted; a warning and a note give the count,
  the first time and ID. A truncated or corrupt log, a DBC without the named message or
  signal, a multiplexed signal mapped without ``mux``: one :class:`ReaderError` that names the
  file, message, signal and time.

Memory is bounded by the channels kept: the frames are streamed, frames of unmapped IDs are
skipped as text (candump, ASC) before python-can builds a message, and only the mapped
signals' values are stored (``array.array``, grown in chunks).
"""

from __future__ import annotations

import array
import dataclasses
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from ..errors import ReaderError
from ..signals.recording import Recording
from .common import finish_streams
from .dbc import FrameDecoder, MappedSignal, _libs, load_dbc, resolve
from .mapping import ColumnMapping, as_mapping

CAN_SUFFIXES = (".log", ".asc", ".blf")


class CanLogWarning(UserWarning):
    """Frames of a CAN log that did not decode, or values at their DBC range limit."""


@dataclass
class _Values:
    """The values read for one mapped channel (its decoded signal's, direction applied)."""

    signal: MappedSignal
    t: array.array = dataclasses.field(default_factory=lambda: array.array("d"))
    v: array.array = dataclasses.field(default_factory=lambda: array.array("d"))
    n_clipped: int = 0
    first_clipped_s: float = float("nan")


# ---------------------------------------------------------------------- frames
class _LineFilter:
    """The lines of a text log that python-can needs: everything but the frames of IDs that
    no channel maps (recognised from the text, so that no message is built for them).
    Counts the frame lines it passes on."""

    def __init__(self, f: TextIO, kind: str, wanted: set[int]) -> None:
        self.f, self.kind, self.wanted = f, kind, wanted
        self.cache: dict[str, bool] = {}
        self.base = 16
        self.passed = 0
        self.lines = 0

    def _keep_id(self, token: str) -> bool:
        keep = self.cache.get(token)
        if keep is None:
            try:
                keep = int(token.rstrip("xX"), self.base) in self.wanted
            except ValueError:
                keep = True  # not an ID: python-can decides
            self.cache[token] = keep
        return keep

    def __iter__(self) -> Iterator[str]:
        for line in self.f:
            self.lines += 1
            if self.kind == "log":
                i = line.find("#")
                if i > 0 and not self._keep_id(line[line.rfind(" ", 0, i) + 1:i]):
                    continue
            else:
                tok = line.split(None, 3)
                if len(tok) >= 3 and tok[0][:1].isdigit() and tok[1].isdigit():
                    if not self._keep_id(tok[2]):
                        continue
                elif len(tok) >= 2 and tok[0].lower() == "base":
                    self.base = 10 if tok[1].lower() == "dec" else 16
            self.passed += 1
            yield line

    def close(self) -> None:
        self.f.close()


def _check_complete(p: Path, kind: str) -> None:
    """A text log cut while it was written: no final newline (candump), no ``End
    TriggerBlock`` (ASC, written when a measurement stops)."""
    size = p.stat().st_size
    if size == 0:
        raise ReaderError(f"{p}: the file is empty")
    with p.open("rb") as f:
        f.seek(max(0, size - 512))
        tail = f.read()
    if kind == "log" and not tail.endswith(b"\n"):
        last = tail.splitlines()[-1][:60].decode("utf-8", "replace")
        raise ReaderError(f"{p}: the last line {last!r} is incomplete: the log is truncated; "
                          "delete its last line or copy the log again")
    if kind == "asc" and b"end triggerblock" not in tail.lower():
        raise ReaderError(f"{p}: no 'End TriggerBlock' at its end: the ASC log is truncated (a "
                          "measurement that stopped writes it); copy the log again")


def _frames(p: Path, wanted: set[int]) -> Iterator[Any]:
    """The frames of mapped IDs, as python-can messages, in the order of the log."""
    can, _ = _libs()
    kind = p.suffix.lower()[1:]
    if kind == "blf":
        yield from _blf_frames(p, can)
        return
    _check_complete(p, kind)
    f = _LineFilter(p.open("r", encoding="utf-8", errors="replace"), kind, wanted)
    reader = (can.CanutilsLogReader(f) if kind == "log"
              else can.ASCReader(f, relative_timestamp=False))
    try:
        yield from reader
    except (ValueError, IndexError) as e:
        raise ReaderError(f"{p}: line {f.lines} cannot be read as a "
                          f"{'candump' if kind == 'log' else 'Vector ASC'} frame (corrupt log?): "
                          f"{type(e).__name__}: {e}") from None
    finally:
        f.close()


def _blf_frames(p: Path, can: Any) -> Iterator[Any]:
    size = p.stat().st_size
    try:
        reader = can.BLFReader(str(p))
    except Exception as e:  # BLFParseError, struct.error on a short header
        raise ReaderError(f"{p}: not a BLF file (or its header is cut): {type(e).__name__}: "
                          f"{e}") from None
    try:
        if reader.file_size == 0 or size < reader.file_size:
            raise ReaderError(f"{p}: the BLF header says {reader.file_size} bytes, the file has "
                              f"{size}: the log is truncated (or its logger did not close it)")
        n = 0
        try:
            for msg in reader:
                n += 1
                yield msg
        except Exception as e:  # BLFParseError, zlib.error
            raise ReaderError(f"{p}: corrupt BLF data after {n} frames: {type(e).__name__}: "
                              f"{e}") from None
        if reader._tail:
            raise ReaderError(f"{p}: the BLF log ends inside an object after {n} frames: it is "
                              "truncated or corrupt")
    finally:
        reader.stop()


# ---------------------------------------------------------------------- reading
def read_can(path: str | Path, mapping: str | Path | ColumnMapping, *,
             interpolate_nan_s: float = 0.0) -> list[Recording]:
    """Read a candump, ASC or BLF log with a mapping and its DBC (module docstring)."""
    p = Path(path)
    m = as_mapping(mapping)
    if not p.is_file():
        raise ReaderError(f"{p}: no such file")
    if p.suffix.lower() not in CAN_SUFFIXES:
        raise ReaderError(f"{p}: a CAN log is candump .log, Vector .asc or .blf")
    decoder = FrameDecoder(m)
    m, notes = decoder.mapping, decoder.notes
    chans = _collect(p, decoder)
    empty = [c for c in chans if len(c.t) < 2]
    if empty:
        c, s = empty[0], empty[0].signal
        msg = decoder.message_of(s)
        raise ReaderError(f"{p}: {len(c.t)} frame(s) of {msg.name} (ID 0x{msg.frame_id:X}) carry "
                          f"{s.signal}" + (f" with {s.mux_signal} = {s.mux}" if s.mux is not None
                                           else "")
                          + f" (for {s.name}); a channel needs at least 2: is it the right bus, "
                          "message or multiplexer value?")
    origin = min(c.t[0] for c in chans)
    if decoder.first_failure is not None:
        t_first, fid, reason = decoder.first_failure
        text = (f"{p}: {decoder.n_failed} frame(s) of mapped IDs could not be decoded and are "
                f"left out (first at t={t_first - origin:.3f} s, ID 0x{fid:X}: {reason})")
        warnings.warn(text, CanLogWarning, stacklevel=2)
        notes.append(text)
    streams = {}
    clipped = []
    for c in chans:
        s = c.signal
        t = np.frombuffer(c.t, dtype=np.float64) - origin
        v = s.spec.apply(np.frombuffer(c.v, dtype=np.float64), s.name, s.steering_ratio)
        streams[s.name] = (t, v)
        if c.n_clipped:
            clipped.append(f"{s.name}={c.n_clipped}@{c.first_clipped_s - origin:.3f}")
            text = (f"{s.name}: {c.n_clipped} of {len(c.v)} values of {s.spec.column} at its DBC "
                    f"range limit [{s.lo:g}, {s.hi:g}] {s.spec.unit} (first at "
                    f"t={c.first_clipped_s - origin:.3f} s): clipped")
            warnings.warn(f"{p}: {text}", CanLogWarning, stacklevel=2)
            notes.append(text)
    recs = finish_streams(p, m, streams, notes, interpolate_nan_s, label="CAN")
    extra = {("time_origin_ns", str(round(origin * 1e9)))}
    if clipped:
        extra.add(("dbc_clipped", ";".join(clipped)))
    return [r.with_meta(extra=tuple(sorted({*r.meta.extra, *extra}))) for r in recs]


def _collect(p: Path, decoder: FrameDecoder) -> list[_Values]:
    """The mapped frames of the log decoded into each channel's arrays (decode failures are
    counted by ``decoder``)."""
    values = {s.name: _Values(s) for s in decoder.signals}
    decode = decoder.decode
    for msg in _frames(p, set(decoder.by_id)):
        ts = msg.timestamp
        for s, x, clip in decode(msg):
            c = values[s.name]
            if clip:
                c.n_clipped += 1
                if c.n_clipped == 1:
                    c.first_clipped_s = ts
            c.t.append(ts)
            c.v.append(x)
    return list(values.values())


__all__ = ["CAN_SUFFIXES", "CanLogWarning", "load_dbc", "read_can", "resolve"]
