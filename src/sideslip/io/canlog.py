"""CAN logs with the car's DBC: candump (``.log``), Vector ASC (``.asc``) and BLF (``.blf``).

The frames are read with python-can's log readers and decoded with the DBC through cantools
(extra ``logs``). The mapping (:mod:`sideslip.io.mapping`, :class:`~.bus_mapping.CanSignal`)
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

from ..errors import MappingError, ReaderError, UnitError
from ..signals.recording import Recording
from ..signals.schema import CHANNELS
from ..units import canonical_unit, si_unit
from .bus_mapping import CanSignal
from .common import finish_streams
from .mapping import ColumnMapping, ColumnSpec, _close, as_mapping

CAN_SUFFIXES = (".log", ".asc", ".blf")


class CanLogWarning(UserWarning):
    """Frames of a CAN log that did not decode, or values at their DBC range limit."""


def _libs() -> tuple[Any, Any]:
    try:
        import can
        import cantools
    except ImportError:
        raise ReaderError("reading CAN logs needs the packages python-can and cantools: pip "
                          "install 'sideslip[logs]'") from None
    return can, cantools


@dataclass
class _Channel:
    """One mapped channel, resolved against the DBC, and the values read for it."""

    name: str
    spec: ColumnSpec
    signal: str
    mux_signal: str | None
    mux: int | None
    sign_signal: str | None
    sign_negative: float
    #: The DBC range [lo, hi] of the signal (None: not declared).
    lo: float | None
    hi: float | None
    #: Half the signal's resolution (its DBC factor).
    tol: float
    t: array.array = dataclasses.field(default_factory=lambda: array.array("d"))
    v: array.array = dataclasses.field(default_factory=lambda: array.array("d"))
    n_clipped: int = 0
    first_clipped_s: float = float("nan")

    def __post_init__(self) -> None:
        # A limit counts where the signal can clip there: an upper limit above 0, a lower one
        # below 0 (a magnitude or a speed at its minimum 0 is not clipped); [0, 0] declares none.
        lo, hi = self.lo, self.hi
        declared = lo is not None and hi is not None and lo != hi
        self.clip_hi = hi - self.tol if declared and hi is not None and hi > 0 else float("inf")
        self.clip_lo = lo + self.tol if declared and lo is not None and lo < 0 else float("-inf")


# ---------------------------------------------------------------------- DBC
def load_dbc(m: ColumnMapping) -> Any:
    """The cantools database of ``[log].dbc``."""
    _, cantools = _libs()
    if not m.dbc:
        raise MappingError(f"{m.origin}: a CAN log needs the DBC file: [log].dbc = \"car.dbc\" "
                           "(relative to the mapping file)")
    p = Path(m.dbc)
    if not p.is_file():
        raise ReaderError(f"{m.origin}: [log].dbc: no such file {p}")
    try:
        return cantools.database.load_file(str(p), strict=False)
    except Exception as e:  # cantools raises assorted parse errors
        raise ReaderError(f"{p}: cannot read as a DBC file: {type(e).__name__}: "
                          f"{str(e).splitlines()[0] if str(e) else ''}") from None


def _message_for(db: Any, dbc: str, ch: str, cs: CanSignal) -> Any:
    msgs = list(db.messages)
    if cs.message is not None:
        named = [x for x in msgs if x.name == cs.message]
        if not named:
            close = _close(cs.message, [x.name for x in msgs], n=5)
            raise ReaderError(f"{dbc}: no message {cs.message!r} (for {ch})"
                              + (f"; close names: {', '.join(close)}" if close else "")
                              + f"; the DBC has {len(msgs)} messages")
        msgs = named
    if cs.frame_id is not None:
        msgs = [x for x in msgs if x.frame_id == cs.frame_id]
        if not msgs:
            raise ReaderError(f"{dbc}: no message {cs.message or ''} with frame ID "
                              f"0x{cs.frame_id:X} (for {ch})")
    carrying = [x for x in msgs if any(s.name == cs.signal for s in x.signals)]
    if not carrying:
        if len(msgs) == 1:
            sigs = [s.name for s in msgs[0].signals]
            close = _close(cs.signal, sigs, n=3)
            raise ReaderError(f"{dbc}: message {msgs[0].name!r} (ID 0x{msgs[0].frame_id:X}) has no "
                              f"signal {cs.signal!r} (for {ch})"
                              + (f"; close names: {', '.join(close)}" if close else "")
                              + f"; its signals: {', '.join(sigs[:30])}")
        every = sorted({s.name for x in msgs for s in x.signals})
        close = _close(cs.signal, every, n=5)
        raise ReaderError(f"{dbc}: no signal {cs.signal!r} (for {ch}) in any message"
                          + (f"; close names: {', '.join(close)}" if close else ""))
    if len(carrying) > 1:
        raise ReaderError(f"{dbc}: signal {cs.signal!r} (for {ch}) is in messages "
                          + ", ".join(f"{x.name} (ID 0x{x.frame_id:X})" for x in carrying)
                          + f"; set message = \"...\" or frame_id = 0x... in [channels.{ch}]")
    return carrying[0]


def _unit(dbc: str, ch: str, spec: ColumnSpec, msg: Any, sig: Any, notes: list[str]) -> str:
    dbc_unit = (sig.unit or "").strip()
    where = f"[channels.{ch}]"
    if spec.unit:
        if dbc_unit and dbc_unit != spec.unit:
            notes.append(f"{ch}: unit {spec.unit!r} of the mapping overrides {dbc_unit!r} of the "
                         f"DBC signal {msg.name}.{sig.name}")
        return spec.unit
    if not dbc_unit:
        raise UnitError(f"{dbc}: signal {msg.name}.{sig.name} (for {ch}) has no unit in the DBC; "
                        f"set unit = \"...\" in {where} (the channel is in "
                        f"{CHANNELS[ch].unit!r})")
    try:
        u = canonical_unit(dbc_unit)
    except UnitError:
        raise UnitError(f"{dbc}: signal {msg.name}.{sig.name} (for {ch}) is in {dbc_unit!r}, a "
                        f"unit sideslip does not know; set unit = \"...\" in {where} (the "
                        f"channel is in {CHANNELS[ch].unit!r})") from None
    if si_unit(u) != CHANNELS[ch].unit:
        raise UnitError(f"{dbc}: signal {msg.name}.{sig.name} is in {dbc_unit!r} but {ch} is in "
                        f"{CHANNELS[ch].unit!r}: is it the right signal? (or set unit in {where})")
    return dbc_unit


def resolve(m: ColumnMapping, db: Any, notes: list[str]) -> tuple[ColumnMapping,
                                                                  dict[int, tuple[Any, list[_Channel]]]]:
    """The mapping with each channel's unit resolved from the DBC, and per frame ID the
    cantools message and the channels it carries. Raises for a message, signal, multiplexer
    value or direction signal the DBC lacks."""
    if m.kind != "can":
        raise MappingError(f"{m.origin}: a CAN log needs channels that name DBC signals "
                           "(signal = \"...\"), not log columns or ROS topics")
    by_id: dict[int, tuple[Any, list[_Channel]]] = {}
    specs: dict[str, ColumnSpec] = {}
    for ch, spec in m.channels.items():
        cs = spec.bus
        assert isinstance(cs, CanSignal)
        msg = _message_for(db, m.dbc, ch, cs)
        sig = msg.get_signal_by_name(cs.signal)
        mux_signal = None
        if sig.multiplexer_ids is not None:
            if cs.mux is None:
                raise ReaderError(f"{m.dbc}: signal {msg.name}.{sig.name} (for {ch}) is "
                                  f"multiplexed: it is sent when {sig.multiplexer_signal} = "
                                  f"{', '.join(map(str, sig.multiplexer_ids))}; set mux = N in "
                                  f"[channels.{ch}]")
            if cs.mux not in sig.multiplexer_ids:
                raise ReaderError(f"{m.dbc}: signal {msg.name}.{sig.name} (for {ch}) is sent with "
                                  f"{sig.multiplexer_signal} = "
                                  f"{', '.join(map(str, sig.multiplexer_ids))}, not {cs.mux}")
            mux_signal = sig.multiplexer_signal
        elif cs.mux is not None:
            raise ReaderError(f"{m.dbc}: signal {msg.name}.{sig.name} (for {ch}) is not "
                              "multiplexed; remove mux")
        if cs.sign_signal is not None and cs.sign_signal not in [s.name for s in msg.signals]:
            raise ReaderError(f"{m.dbc}: message {msg.name!r} has no signal {cs.sign_signal!r} "
                              f"(the sign_signal of {ch}); its signals: "
                              f"{', '.join(s.name for s in msg.signals)}")
        specs[ch] = dataclasses.replace(spec, unit=_unit(m.dbc, ch, spec, msg, sig, notes),
                                        column=f"{msg.name}.{sig.name}")
        entry = by_id.setdefault(msg.frame_id, (msg, []))
        entry[1].append(_Channel(
            ch, specs[ch], sig.name, mux_signal, cs.mux, cs.sign_signal, cs.sign_negative,
            sig.minimum, sig.maximum, 0.5 * abs(float(sig.scale))))
    return dataclasses.replace(m, channels=specs), by_id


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
    notes: list[str] = []
    m, by_id = resolve(m, load_dbc(m), notes)
    failed = _collect(p, by_id)
    chans = [c for _, cs in by_id.values() for c in cs]
    empty = [c for c in chans if len(c.t) < 2]
    if empty:
        c = empty[0]
        msg = next(x for x, cs in by_id.values() if c in cs)
        raise ReaderError(f"{p}: {len(c.t)} frame(s) of {msg.name} (ID 0x{msg.frame_id:X}) carry "
                          f"{c.signal}" + (f" with {c.mux_signal} = {c.mux}" if c.mux is not None
                                           else "")
                          + f" (for {c.name}); a channel needs at least 2: is it the right bus, "
                          "message or multiplexer value?")
    origin = min(c.t[0] for c in chans)
    if failed:
        count, t_first, fid, reason = failed
        text = (f"{p}: {count} frame(s) of mapped IDs could not be decoded and are left out "
                f"(first at t={t_first - origin:.3f} s, ID 0x{fid:X}: {reason})")
        warnings.warn(text, CanLogWarning, stacklevel=2)
        notes.append(text)
    streams = {}
    clipped = []
    for c in chans:
        t = np.frombuffer(c.t, dtype=np.float64) - origin
        v = c.spec.apply(np.frombuffer(c.v, dtype=np.float64), c.name, m.steering_ratio)
        streams[c.name] = (t, v)
        if c.n_clipped:
            clipped.append(f"{c.name}={c.n_clipped}@{c.first_clipped_s - origin:.3f}")
            text = (f"{c.name}: {c.n_clipped} of {len(c.v)} values of {c.spec.column} at its DBC "
                    f"range limit [{c.lo:g}, {c.hi:g}] {c.spec.unit} (first at "
                    f"t={c.first_clipped_s - origin:.3f} s): clipped")
            warnings.warn(f"{p}: {text}", CanLogWarning, stacklevel=2)
            notes.append(text)
    recs = finish_streams(p, m, streams, notes, interpolate_nan_s, label="CAN")
    extra = {("time_origin_ns", str(round(origin * 1e9)))}
    if clipped:
        extra.add(("dbc_clipped", ";".join(clipped)))
    return [r.with_meta(extra=tuple(sorted({*r.meta.extra, *extra}))) for r in recs]


def _collect(p: Path, by_id: dict[int, tuple[Any, list[_Channel]]]
             ) -> tuple[int, float, int, str] | None:
    """Decode the mapped frames into the channels' arrays; returns the decode failures as
    ``(count, first time, first ID, first reason)``, or None."""
    n_failed = 0
    first: tuple[float, int, str] | None = None
    for msg in _frames(p, set(by_id)):
        entry = by_id.get(msg.arbitration_id)
        if entry is None or msg.is_error_frame or msg.is_remote_frame:
            continue
        dbc_msg, chans = entry
        if msg.is_extended_id != dbc_msg.is_extended_frame:
            continue
        try:
            dec = dbc_msg.decode(msg.data, decode_choices=False)
        except Exception as e:  # cantools DecodeError, or a short frame
            n_failed += 1
            if first is None:
                first = (msg.timestamp, msg.arbitration_id, f"{type(e).__name__}: {e}")
            continue
        ts = msg.timestamp
        for c in chans:
            if c.mux is not None and dec.get(c.mux_signal) != c.mux:
                continue
            x = float(dec[c.signal])
            if x >= c.clip_hi or x <= c.clip_lo:
                c.n_clipped += 1
                if c.n_clipped == 1:
                    c.first_clipped_s = ts
            if c.sign_signal is not None and dec[c.sign_signal] == c.sign_negative:
                x = -x
            c.t.append(ts)
            c.v.append(x)
    return None if first is None else (n_failed, *first)


__all__ = ["CAN_SUFFIXES", "CanLogWarning", "load_dbc", "read_can", "resolve"]
