"""The live CAN bus: frames decoded as they arrive, sampled and held at the observer rate.

:class:`BusSampler` is the pure part: it takes python-can messages one at a time (from a bus,
or any iterable, so that a test drives it without threads) and turns them into observer
samples (:class:`Tick`). :func:`open_bus` and :func:`receive` are the thin loop around
``can.Bus.recv``; :class:`EstimateMessage` encodes an estimate as a CAN message of the DBC.

* **Decoding** is the CAN log reader's (:class:`~.dbc.FrameDecoder`: DBC scaling, multiplexer
  values, direction signals, clipping flags, the mapping's units, signs and steering ratio), so
  a signal means the same on the bus as in its log.
* **Sample and hold on the frames' own clock.** Each channel holds its freshest value. The
  ticks are at t_k = t_0 + k / ``rate_hz`` on the frames' time stamps (never the wall clock,
  so a replay gives the same ticks however fast it runs): t_0 is the time stamp of the frame
  that brings the last channel's first value. Tick t_k is closed, and its sample handed out,
  when a frame stamped after t_k + :data:`TICK_TOLERANCE_S` arrives (every frame of the bus
  counts, mapped or not); its sample holds, per channel, the value of the last frame stamped
  at or before t_k + :data:`TICK_TOLERANCE_S`. At the end of a stream (:meth:`BusSampler.flush`)
  the ticks up to the last frame's time are closed. Times are relative to the first frame of
  a live channel (``time_origin_ns``), as the log reader's ``t_s``; so a log replayed whose
  signals are all sent at the grid's times gives the samples the log reader's grid has. Where
  they are not, the numbers differ from the log's: the log reader interpolates between the
  frames before and after a grid point and low-pass filters a signal faster than the grid
  (zero phase: it needs the future), the bus holds the last value (causal); and the log's grid
  starts at the first time every *mapped* channel (the reference too) has a frame.
* **Age.** A channel is *stale* at a tick when its value is older than its age limit:
  ``max_age_s[channel]`` where given, else max(:data:`AGE_PERIODS` × its period,
  ``min_age_s`` = :data:`MIN_AGE_S`), its period being the median interval of its first
  :data:`RATE_INTERVALS` frames (until its second frame: :data:`UNKNOWN_RATE_AGE_S`).
  :attr:`Tick.stale` names each stale channel with its age and limit; its held value is still
  handed out (the caller decides: ``sideslip live`` steps the observer on it and flags the
  step invalid).
* **Clipping.** :attr:`Tick.clipped` names the channels whose held value is at its DBC range
  limit.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from statistics import median
from typing import Any

import numpy as np

from ..errors import ConfigError, ReaderError, UnitError
from ..signals.recording import Recording, RecordingMeta
from ..signals.schema import IN_CAR, OBSERVER_RATE_HZ
from ..units import canonical_unit, factor_to_si, si_unit
from .dbc import Decoded, FrameDecoder, _libs
from .mapping import _close

#: A channel is stale when older than this many of its periods (or :data:`MIN_AGE_S`).
AGE_PERIODS = 3.0
#: The smallest default age limit, s.
MIN_AGE_S = 0.1
#: A channel's period is the median of its first this many frame intervals.
RATE_INTERVALS = 16
#: The age limit of a channel whose second frame has not come yet, s.
UNKNOWN_RATE_AGE_S = 1.0
#: A frame stamped at most this long after a tick still counts for it (time-stamp rounding), s.
TICK_TOLERANCE_S = 1e-5


@dataclass(frozen=True)
class Stale:
    """A channel older than its age limit at a tick."""

    channel: str
    age_s: float
    limit_s: float

    def describe(self) -> str:
        return f"{self.channel} {self.age_s:.3f} s old (limit {self.limit_s:.3f} s)"


@dataclass(frozen=True)
class Tick:
    """One observer step's inputs, made by :class:`BusSampler`."""

    #: The tick's index (0 at t_0).
    k: int
    #: Time since ``time_origin_ns``, s.
    t_s: float
    #: Absolute time, ns since the epoch (as the estimate file stamps a log's samples).
    stamp_ns: int
    #: ``{"t_s": t_s, channel: value in SI, ...}`` of the live channels (held values).
    sample: dict[str, float]
    stale: tuple[Stale, ...] = ()
    clipped: tuple[str, ...] = ()
    #: The number of frames pushed when the newest value in :attr:`sample` arrived (1: the
    #: first frame), so that a caller can time a frame's arrival to its estimate.
    newest_frame: int = 0


class _Held:
    """One live channel's freshest value and what its frames say of its rate."""

    __slots__ = ("name", "value", "t", "clipped", "frame", "first_t", "intervals", "period",
                 "limit", "fixed_limit")

    def __init__(self, name: str, fixed_limit: float | None) -> None:
        self.name = name
        self.value = math.nan
        self.t = -math.inf
        self.clipped = False
        self.frame = 0
        self.intervals: list[float] = []
        self.period = math.nan
        self.fixed_limit = fixed_limit
        self.limit = UNKNOWN_RATE_AGE_S if fixed_limit is None else fixed_limit

    def update(self, t: float, value: float, clipped: bool, frame: int,
               min_age_s: float) -> None:
        if t < self.t:  # an older frame than the one held (out of order): keep the fresher
            return
        if self.t > -math.inf and len(self.intervals) < RATE_INTERVALS and t > self.t:
            self.intervals.append(t - self.t)
            self.period = median(self.intervals)
            if self.fixed_limit is None:
                self.limit = max(AGE_PERIODS * self.period, min_age_s)
        self.t, self.value, self.clipped, self.frame = t, value, clipped, frame


class BusSampler:
    """python-can messages in, observer samples (:class:`Tick`) out (module docstring).

    ``channels``: the channels to hold and hand out (default: every in-car channel of the
    mapping; the reference channels are not on a car's bus). ``max_age_s``: age limits, s,
    of channels; the others have ``every_age_s`` where given, else the default rule, whose
    floor is ``min_age_s``.
    """

    def __init__(self, decoder: FrameDecoder, channels: Sequence[str] | None = None, *,
                 rate_hz: float = OBSERVER_RATE_HZ, max_age_s: Mapping[str, float] | None = None,
                 every_age_s: float | None = None, min_age_s: float = MIN_AGE_S) -> None:
        mapped = [s.name for s in decoder.signals]
        chans = [c for c in mapped if c in IN_CAR] if channels is None else list(channels)
        unknown = [c for c in chans if c not in mapped]
        if unknown:
            raise ConfigError(f"{decoder.mapping.origin}: the mapping has no channel "
                              f"{', '.join(unknown)}; it maps {', '.join(mapped)}")
        limits = dict(max_age_s or {})
        bad = [c for c in limits if c not in chans]
        if bad:
            raise ConfigError(f"age limit for {', '.join(bad)}: not a live channel; the live "
                              f"channels are {', '.join(chans)}")
        if every_age_s is not None:
            limits = {**{c: every_age_s for c in chans}, **limits}
        for c, v in limits.items():
            if not (v > 0 and math.isfinite(v)):
                raise ConfigError(f"age limit of {c}: {v!r} s; give a time > 0")
        if not min_age_s > 0:
            raise ConfigError(f"the smallest age limit must be > 0 s, got {min_age_s!r}")
        self.decoder = decoder
        self.channels = tuple(chans)
        self.period_s = 1.0 / rate_hz
        self.min_age_s = min_age_s
        self._held = {c: _Held(c, limits.get(c)) for c in self.channels}
        self._order = [self._held[c] for c in self.channels]
        # the frame IDs that carry a live channel, and which of their signals are live
        self._ids = {fid for fid, (_, sigs) in decoder.by_id.items()
                     if any(s.name in self._held for s in sigs)}
        self._missing = set(self.channels)
        #: Time stamp (s, as the frames carry it) of the first frame of a live channel.
        self.origin_s = math.nan
        self._origin_ns = 0
        self._t0 = math.nan  # t_0 relative to the origin; NaN until every channel came
        self._k = 0  # the next tick to close
        self._last_t = -math.inf  # the newest frame time stamp, relative
        #: Frames pushed so far.
        self.n_frames = 0

    # ------------------------------------------------------------ what it knows
    @property
    def time_origin_ns(self) -> int:
        """The absolute time of ``t_s`` = 0, ns (0 before the first frame of a live channel)."""
        return self._origin_ns

    @property
    def started(self) -> bool:
        """Whether every live channel has had a frame (ticks run from then on)."""
        return not self._missing

    def waiting_for(self) -> list[str]:
        """The live channels that have had no frame yet."""
        return [c for c in self.channels if c in self._missing]

    def age_limit(self, channel: str) -> float:
        """The age limit of ``channel`` now, s (module docstring)."""
        return self._held[channel].limit

    def rates_known(self) -> bool:
        """Whether every channel's period is observed (its age limit final)."""
        return all(len(h.intervals) >= RATE_INTERVALS or h.fixed_limit is not None
                   for h in self._order)

    def describe_limits(self) -> str:
        """Each channel's age limit and observed rate, in words."""
        parts = []
        for h in self._order:
            rate = f"{1.0 / h.period:.4g} Hz" if h.period == h.period else "rate not known yet"
            how = "given" if h.fixed_limit is not None else rate
            parts.append(f"{h.name} {h.limit:.3f} s ({how})")
        return ", ".join(parts)

    def template(self, name: str) -> Recording:
        """A two-sample recording of zeros with the live channels and the mapping's vehicle:
        what a model is checked against (channels, vehicle) before the first frame."""
        m = self.decoder.mapping
        meta = RecordingMeta(name=name, source=name, rate_hz=1.0 / self.period_s)
        if m.vehicle:
            meta = meta.with_vehicle(m.vehicle_params())
        zeros = np.zeros(2)
        return Recording(np.array([0.0, self.period_s]), {c: zeros for c in self.channels}, meta)

    # ------------------------------------------------------------ frames in, ticks out
    def push(self, msg: Any) -> list[Tick]:
        """Take one frame: the ticks it closes (stamped before it), then its values held."""
        self.n_frames += 1
        ts = float(msg.timestamp)
        mapped = msg.arbitration_id in self._ids
        decoded = self.decoder.decode(msg) if mapped else []  # once per frame
        if self.origin_s != self.origin_s:  # no live frame yet: nothing to close
            if not any(s.name in self._held for s, _, _ in decoded):
                return []
            self.origin_s = ts
            self._origin_ns = round(ts * 1e9)
        t = ts - self.origin_s
        ticks = self._close(t) if t > self._last_t else []
        self._last_t = max(self._last_t, t)
        if mapped:
            self._hold(decoded, t)
        return ticks

    def flush(self) -> list[Tick]:
        """The end of the stream: the ticks up to the newest frame's time stamp."""
        return self._close(self._last_t + 2 * TICK_TOLERANCE_S) if self.started else []

    def ticks(self, messages: Iterable[Any]) -> Iterator[Tick]:
        """Every tick of a finite stream of messages (:meth:`push` each, then :meth:`flush`)."""
        push = self.push
        for msg in messages:
            yield from push(msg)
        yield from self.flush()

    def _hold(self, decoded: Sequence[Decoded], t: float) -> None:
        """Hold the frame's decoded values ``(signal, raw value, clipped)`` at time ``t``."""
        held, frame, min_age = self._held, self.n_frames, self.min_age_s
        for s, x, clipped in decoded:
            h = held.get(s.name)
            if h is None:
                continue
            h.update(t, s.to_si(x), clipped, frame, min_age)
            if self._missing:
                self._missing.discard(s.name)
                if not self._missing:
                    self._t0 = t

    def _close(self, t: float) -> list[Tick]:
        """The ticks t_k with t_k + tolerance < t (a frame stamped ``t`` has come)."""
        if self._missing:
            return []
        out = []
        t0, period, k = self._t0, self.period_s, self._k
        tk = t0 + k * period
        while tk + TICK_TOLERANCE_S < t:
            out.append(self._tick(k, tk))
            k += 1
            tk = t0 + k * period
        self._k = k
        return out

    def _tick(self, k: int, tk: float) -> Tick:
        sample = {"t_s": tk}
        stale: list[Stale] = []
        clipped: list[str] = []
        newest = 0
        for h in self._order:
            sample[h.name] = h.value
            age = tk - h.t
            if age > h.limit:
                stale.append(Stale(h.name, age, h.limit))
            if h.clipped:
                clipped.append(h.name)
            if h.frame > newest:
                newest = h.frame
        return Tick(k, tk, self._origin_ns + round(tk * 1e9), sample, tuple(stale),
                    tuple(clipped), newest)


# ---------------------------------------------------------------------- the bus
def parse_bus(spec: str) -> tuple[str, str]:
    """``INTERFACE:CHANNEL`` (``socketcan:can0``, ``virtual:vcan0``, ``pcan:PCAN_USBBUS1``)
    as ``(interface, channel)``."""
    interface, sep, channel = spec.partition(":")
    if not sep or not interface.strip() or not channel.strip():
        raise ConfigError(f"--can {spec!r}: give INTERFACE:CHANNEL, a python-can interface and "
                          "its channel, e.g. socketcan:can0, virtual:vcan0, pcan:PCAN_USBBUS1")
    return interface.strip(), channel.strip()


def open_bus(spec: str, bitrate: int | None = None, **options: Any) -> Any:
    """A ``can.Bus`` for ``INTERFACE:CHANNEL`` (:func:`parse_bus`), at ``bitrate`` bit/s
    where given (else the interface's own setting)."""
    can, _ = _libs()
    interface, channel = parse_bus(spec)
    known = sorted(can.interfaces.VALID_INTERFACES)
    if interface not in known:
        close = _close(interface, known, n=3)
        raise ConfigError(f"--can {spec!r}: python-can has no interface {interface!r}"
                          + (f"; close names: {', '.join(close)}" if close else "")
                          + f"; it knows {', '.join(known)}")
    kw = dict(options)
    if bitrate is not None:
        kw["bitrate"] = bitrate
    try:
        return can.Bus(interface=interface, channel=channel, **kw)
    except (can.CanError, OSError, ImportError, ValueError) as e:
        raise ReaderError(f"--can {spec}: cannot open the bus: {type(e).__name__}: {e}") from None


def receive(bus: Any, *, duration_s: float | None = None, max_frames: int | None = None,
            poll_s: float = 0.2, on_idle: Callable[[float], None] | None = None,
            clock: Callable[[], float] = time.monotonic) -> Iterator[Any]:
    """The frames of ``bus`` as they arrive (``bus.recv``), until ``max_frames`` frames, or
    ``duration_s`` of bus time (frame time stamps since the first) or of wall time since the
    call, whichever comes first. ``on_idle(seconds)`` is called every ``poll_s`` without a
    frame, with the wall time since the last one (or since the start)."""
    start = last = clock()
    first_ts = math.nan
    n = 0
    while max_frames is None or n < max_frames:
        try:
            msg = bus.recv(poll_s)
        except Exception as e:  # python-can raises CanOperationError & co.
            raise ReaderError(f"receiving from the bus failed: {type(e).__name__}: {e}") from None
        now = clock()
        if duration_s is not None and now - start >= duration_s:
            return
        if msg is None:
            if on_idle is not None:
                on_idle(now - last)
            continue
        last = now
        if duration_s is not None:
            if first_ts != first_ts:
                first_ts = msg.timestamp
            elif msg.timestamp - first_ts >= duration_s:
                return
        n += 1
        yield msg


# ---------------------------------------------------------------------- publishing
#: The estimate's fields that can be published, and the unit each must have in the DBC.
PUBLISHED = {"beta": "rad", "sigma": "rad", "valid": ""}


class EstimateMessage:
    """An estimate encoded as a message of the DBC with cantools.

    ``signals`` maps ``beta`` (required), ``sigma`` and ``valid`` to signal names of message
    ``name``. β and σ are sent in their signal's unit (an angle: rad, deg, mrad), clipped to
    the signal's DBC range; σ NaN (no σ) is sent as the range's maximum; ``valid`` as 1 / 0.
    The message's other signals carry their initial value (0 where the DBC states none).
    Refuses a message the DBC lacks, a multiplexed one, a signal it lacks, a β or σ signal
    without an angle unit."""

    def __init__(self, db: Any, dbc: str, name: str, signals: Mapping[str, str]) -> None:
        names = [m.name for m in db.messages]
        if name not in names:
            close = _close(name, names, n=5)
            raise ConfigError(f"{dbc}: no message {name!r} to publish the estimate in"
                              + (f"; close names: {', '.join(close)}" if close else "")
                              + f"; the DBC has {', '.join(names)}")
        msg = db.get_message_by_name(name)
        sig_names = [s.name for s in msg.signals]
        if msg.is_multiplexed():
            raise ConfigError(f"{dbc}: message {name} is multiplexed; publish the estimate in "
                              "a message without a multiplexer")
        bad_keys = [k for k in signals if k not in PUBLISHED]
        if bad_keys or "beta" not in signals:
            raise ConfigError(f"--publish-signals: give beta=SIGNAL and optionally sigma=SIGNAL, "
                              f"valid=SIGNAL (signals of {name}: {', '.join(sig_names)})"
                              + (f"; not known: {', '.join(bad_keys)}" if bad_keys else ""))
        self._scale: dict[str, float] = {}
        self._range: dict[str, tuple[float, float]] = {}
        for key, sig in signals.items():
            if sig not in sig_names:
                close = _close(sig, sig_names, n=3)
                raise ConfigError(f"{dbc}: message {name} has no signal {sig!r} (for {key})"
                                  + (f"; close names: {', '.join(close)}" if close else "")
                                  + f"; its signals: {', '.join(sig_names)}")
            s = msg.get_signal_by_name(sig)
            lo = -math.inf if s.minimum is None else float(s.minimum)
            hi = math.inf if s.maximum is None else float(s.maximum)
            self._range[key] = (lo, hi)
            if PUBLISHED[key] == "rad":
                unit = (s.unit or "").strip()
                try:
                    ok = bool(unit) and si_unit(canonical_unit(unit)) == "rad"
                except UnitError:  # a unit sideslip does not know
                    ok = False
                if not ok:
                    raise ConfigError(f"{dbc}: signal {name}.{sig} (for {key}) is in "
                                      f"{unit or 'no unit'!r}; an angle is published in rad, "
                                      "deg or mrad: set its unit in the DBC")
                self._scale[key] = 1.0 / factor_to_si(canonical_unit(unit))
        self.name, self.signals = name, dict(signals)
        self._msg = msg
        self._base = {s.name: (s.initial if s.initial is not None else 0)
                      for s in msg.signals if s.name not in signals.values()}
        can, _ = _libs()
        self._Message = can.Message

    def values(self, beta_rad: float, sigma_rad: float, valid: bool) -> dict[str, float]:
        """The message's signal values (in their DBC units) for one estimate."""
        out: dict[str, float] = dict(self._base)
        for key, x in (("beta", beta_rad), ("sigma", sigma_rad)):
            if key in self.signals:
                lo, hi = self._range[key]
                v = x * self._scale[key]
                out[self.signals[key]] = hi if v != v else min(max(v, lo), hi)
        if "valid" in self.signals:
            out[self.signals["valid"]] = 1 if valid else 0
        return out

    def message(self, beta_rad: float, sigma_rad: float, valid: bool,
                timestamp: float = 0.0) -> Any:
        """A python-can message of one estimate."""
        data = self._msg.encode(self.values(beta_rad, sigma_rad, valid), strict=False)
        return self._Message(arbitration_id=self._msg.frame_id, data=data,
                             is_extended_id=self._msg.is_extended_frame, timestamp=timestamp)


__all__ = ["AGE_PERIODS", "MIN_AGE_S", "PUBLISHED", "RATE_INTERVALS", "TICK_TOLERANCE_S",
           "UNKNOWN_RATE_AGE_S", "BusSampler", "EstimateMessage", "Stale", "Tick", "open_bus",
           "parse_bus", "receive"]
