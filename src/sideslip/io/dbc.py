"""A mapping resolved against the car's DBC, and the decode of one CAN frame: the one home.

Both the CAN log reader (:mod:`sideslip.io.canlog`) and the live bus (:mod:`sideslip.io.live`)
decode frames through :class:`FrameDecoder`, so that a signal means the same on the bus as in
its log:

* :func:`resolve` finds each channel's message and signal in the DBC (by name, frame ID,
  multiplexer value) and the unit it is in: the DBC's, converted to SI by
  :func:`sideslip.units.to_si`, or the mapping's ``unit``, which overrides it (a note says so).
* :meth:`FrameDecoder.decode` decodes a frame with cantools (the DBC's factor and offset),
  keeps the multiplexed signals of the frame's multiplexer value, applies a direction signal
  (``sign_signal``: ``−x`` where it equals ``sign_negative``) and flags a value at (or beyond)
  its DBC range limit, within half a resolution step, as clipped. A frame of a mapped ID that
  does not decode is counted (:attr:`FrameDecoder.n_failed`, the first time, ID and reason).
* :meth:`MappedSignal.to_si` (one value) and :meth:`ColumnSpec.apply` (an array: the log
  reader) apply the mapping's ``sign``, ``scale``, ``offset`` and ``steering_wheel``: the same
  arithmetic.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import MappingError, ReaderError, UnitError
from ..signals.schema import CHANNELS
from ..units import canonical_unit, si_unit
from .bus_mapping import CanSignal
from .mapping import ColumnMapping, ColumnSpec, _close


def _libs() -> tuple[Any, Any]:
    try:
        import can
        import cantools
    except ImportError:
        raise ReaderError("reading CAN logs needs the packages python-can and cantools: pip "
                          "install 'sideslip[logs]'") from None
    return can, cantools


@dataclass(frozen=True)
class MappedSignal:
    """One mapped channel, resolved against the DBC: where it is in a frame, its range."""

    #: The channel.
    name: str
    #: Its mapping entry, with the unit resolved and ``column`` = ``MESSAGE.SIGNAL``.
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
    #: The steering ratio of a ``steering_wheel`` channel (the mapping's or its vehicle's).
    steering_ratio: float | None = None
    #: A decoded value at or above / at or below these is at the DBC range limit (clipped).
    clip_hi: float = dataclasses.field(init=False)
    clip_lo: float = dataclasses.field(init=False)

    def __post_init__(self) -> None:
        # A limit counts where the signal can clip there: an upper limit above 0, a lower one
        # below 0 (a magnitude or a speed at its minimum 0 is not clipped); [0, 0] declares none.
        lo, hi = self.lo, self.hi
        declared = lo is not None and hi is not None and lo != hi
        object.__setattr__(self, "clip_hi", hi - self.tol if declared and hi is not None
                           and hi > 0 else float("inf"))
        object.__setattr__(self, "clip_lo", lo + self.tol if declared and lo is not None
                           and lo < 0 else float("-inf"))

    def to_si(self, value: float) -> float:
        """A decoded value (direction applied) in the channel's SI unit, by the mapping
        (:meth:`ColumnSpec.apply`, as the log reader converts its arrays)."""
        return float(self.spec.apply((value,), self.name, self.steering_ratio)[0])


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
                                                                  dict[int, tuple[Any, list[MappedSignal]]]]:
    """The mapping with each channel's unit resolved from the DBC, and per frame ID the
    cantools message and the channels it carries. Raises for a message, signal, multiplexer
    value or direction signal the DBC lacks."""
    if m.kind != "can":
        raise MappingError(f"{m.origin}: a CAN log needs channels that name DBC signals "
                           "(signal = \"...\"), not log columns or ROS topics")
    by_id: dict[int, tuple[Any, list[MappedSignal]]] = {}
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
        entry[1].append(MappedSignal(
            ch, specs[ch], sig.name, mux_signal, cs.mux, cs.sign_signal, cs.sign_negative,
            sig.minimum, sig.maximum, 0.5 * abs(float(sig.scale)),
            m.steering_ratio if spec.steering_wheel else None))
    return dataclasses.replace(m, channels=specs), by_id


#: One decoded value of a frame: the channel's signal, the value (DBC scaling and direction
#: applied, in the signal's unit) and whether it is at its DBC range limit.
Decoded = tuple[MappedSignal, float, bool]


class FrameDecoder:
    """The mapped channels of a mapping with its DBC, decoded frame by frame (module docstring).

    ``FrameDecoder(mapping)`` loads ``[log].dbc`` and resolves the mapping (raises for a
    message, signal, multiplexer value or direction signal the DBC lacks); :attr:`mapping` is
    the resolved mapping, :attr:`notes` what resolving it noted (unit overrides)."""

    def __init__(self, mapping: ColumnMapping, db: Any | None = None) -> None:
        self.notes: list[str] = []
        self.db = load_dbc(mapping) if db is None else db
        self.mapping, self.by_id = resolve(mapping, self.db, self.notes)
        #: Every mapped channel's signal, in the order of the frame IDs.
        self.signals: tuple[MappedSignal, ...] = tuple(
            c for _, cs in self.by_id.values() for c in cs)
        #: Frames of mapped IDs that did not decode, and the first: (time, ID, reason).
        self.n_failed = 0
        self.first_failure: tuple[float, int, str] | None = None

    def message_of(self, signal: MappedSignal) -> Any:
        """The cantools message that carries ``signal``."""
        return next(x for x, cs in self.by_id.values() if signal in cs)

    def decode(self, msg: Any) -> list[Decoded]:
        """The mapped values a python-can message carries (:data:`Decoded`), in the order of
        the mapping; none for a frame of an unmapped ID, an error or remote frame, a standard
        frame where the DBC has an extended one (or the reverse), a multiplexer value no
        channel maps, or a frame that does not decode (counted in :attr:`n_failed`)."""
        entry = self.by_id.get(msg.arbitration_id)
        if entry is None or msg.is_error_frame or msg.is_remote_frame:
            return []
        dbc_msg, chans = entry
        if msg.is_extended_id != dbc_msg.is_extended_frame:
            return []
        try:
            dec = dbc_msg.decode(msg.data, decode_choices=False)
        except Exception as e:  # cantools DecodeError, or a short frame
            self.n_failed += 1
            if self.first_failure is None:
                self.first_failure = (msg.timestamp, msg.arbitration_id,
                                      f"{type(e).__name__}: {e}")
            return []
        out = []
        for c in chans:
            if c.mux is not None and dec.get(c.mux_signal) != c.mux:
                continue
            x = float(dec[c.signal])
            clipped = x >= c.clip_hi or x <= c.clip_lo
            if c.sign_signal is not None and dec[c.sign_signal] == c.sign_negative:
                x = -x
            out.append((c, x, clipped))
        return out


__all__ = ["Decoded", "FrameDecoder", "MappedSignal", "load_dbc", "resolve"]
