"""The :class:`Recording`: one uniform time base, schema channels in SI, and metadata.

Everything downstream of the readers and the simulator consumes recordings; nothing downstream
sees a raw column name or a non-SI unit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ChannelMissingError, TimeBaseError
from .schema import CHANNELS, OBSERVER_RATE_HZ, WHEEL_SPEEDS

FloatArray = NDArray[np.float64]


def time_stamp_problem(t_s: NDArray[np.float64]) -> tuple[str, int, int] | None:
    """The first problem of a time base, or None: ``(kind, index, count)``.

    ``kind`` is ``"non-finite"`` (``t[index]`` is NaN/inf), ``"duplicate"`` or
    ``"decreasing"`` (between ``t[index]`` and ``t[index + 1]``); ``count`` is how many
    such samples or steps there are. The one home of this check for the Recording and every
    reader (each words its own message with the file, column and row).
    """
    t = np.asarray(t_s, dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        return "non-finite", int(bad[0]), int(bad.size)
    if t.size < 2:
        return None
    dt = np.diff(t)
    bad = np.flatnonzero(~(dt > 0))
    if bad.size:
        i = int(bad[0])
        return ("duplicate" if dt[i] == 0 else "decreasing"), i, int(bad.size)
    return None


@dataclass(frozen=True)
class RecordingMeta:
    """Descriptive metadata of a recording. Strings and numbers only (serialisable)."""

    name: str = "recording"
    #: Where the data came from: a file path, ``"simulator"``…
    source: str = ""
    #: Name of the vehicle preset (see :mod:`sideslip.vehicle.presets`) or of a user TOML file.
    vehicle: str = ""
    #: Nominal sample rate of the time base, Hz.
    rate_hz: float = OBSERVER_RATE_HZ
    #: Scenario label (``"city"``, ``"iso4138-circle"``…), empty when unknown.
    scenario: str = ""
    #: Road friction coefficient where known (simulation), else NaN.
    mu: float = float("nan")
    #: Index of this piece when a log was split into segments (e.g. at time gaps).
    segment: int = 0
    #: Where ``speed_mps`` comes from when present (e.g. ``"reference vx (INS)"``).
    speed_source: str = ""
    #: Repairs and decisions a reader or resampler took, in words (reported to the user).
    notes: tuple[str, ...] = ()
    #: Free-form string-valued extras (format-specific).
    extra: tuple[tuple[str, str], ...] = ()
    #: Time spans ``(t0, t1)`` (s, inclusive) whose samples a reader interpolated on request
    #: (NaN runs); every observer flags the samples in them invalid.
    filled_spans: tuple[tuple[float, float], ...] = ()

    def replace(self, **changes: Any) -> RecordingMeta:
        return dataclasses.replace(self, **changes)

    def filled_mask(self, t_s: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Samples of ``t_s`` inside :attr:`filled_spans`."""
        t = np.asarray(t_s, dtype=np.float64)
        m = np.zeros(t.shape, dtype=bool)
        for a, b in self.filled_spans:
            m |= (t >= a - 1e-9) & (t <= b + 1e-9)
        return m

    def with_note(self, note: str) -> RecordingMeta:
        return dataclasses.replace(self, notes=(*self.notes, note))

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["notes"] = list(self.notes)
        d["extra"] = dict(self.extra)
        d["filled_spans"] = [list(sp) for sp in self.filled_spans]
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RecordingMeta:
        known = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in known}
        kw["notes"] = tuple(kw.get("notes", ()))
        kw["extra"] = tuple(sorted(dict(kw.get("extra", {})).items()))
        kw["filled_spans"] = tuple((float(a), float(b)) for a, b in kw.get("filled_spans", ()))
        if kw.get("mu") is None:
            kw["mu"] = float("nan")
        return cls(**kw)


@dataclass(frozen=True, eq=False)
class Recording:
    """Channels of the schema on one strictly increasing time base, SI units.

    Parameters
    ----------
    t_s:
        Time stamps, s, strictly increasing.
    channels:
        Channel name (from :data:`sideslip.signals.schema.CHANNELS`) -> values, same length as
        ``t_s``. Stored as read-only float64 arrays.
    meta:
        :class:`RecordingMeta`.
    """

    t_s: FloatArray
    channels: Mapping[str, FloatArray]
    meta: RecordingMeta = field(default_factory=RecordingMeta)

    def __post_init__(self) -> None:
        t = np.array(self.t_s, dtype=np.float64, copy=True)
        if t.ndim != 1:
            raise TimeBaseError(f"{self.meta.name}: t_s must be 1-D, got shape {t.shape}")
        chans: dict[str, FloatArray] = {}
        for name, values in self.channels.items():
            if name == "t_s":
                continue
            if name not in CHANNELS:
                from .schema import channel

                channel(name)  # raises with suggestions
            v = np.array(values, dtype=np.float64, copy=True)
            if v.shape != t.shape:
                raise TimeBaseError(
                    f"{self.meta.name}: channel {name} has {v.shape[0] if v.ndim else 0} samples "
                    f"but t_s has {t.shape[0]}"
                )
            v.setflags(write=False)
            chans[name] = v
        problem = time_stamp_problem(t)
        if problem is not None:
            kind, i, count = problem
            if kind == "non-finite":
                raise TimeBaseError(f"{self.meta.name}: t_s[{i}] is {t[i]} ({count} non-finite "
                                    "time stamps); every sample needs a time")
            raise TimeBaseError(
                f"{self.meta.name}: t_s is not strictly increasing: {kind} timestamps at "
                f"t={t[i]:.6g} s -> {t[i + 1]:.6g} s (index {i}; {count} such steps). "
                "Sort or de-duplicate the log, or split it into segments."
            )
        t.setflags(write=False)
        # ordered as in the schema, for reproducible iteration
        ordered = {n: chans[n] for n in CHANNELS if n in chans}
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "channels", ordered)

    # ----------------------------------------------------------------- access
    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def __contains__(self, name: object) -> bool:
        return name == "t_s" or name in self.channels

    def __getitem__(self, name: str) -> FloatArray:
        if name == "t_s":
            return self.t_s
        try:
            return self.channels[name]
        except KeyError:
            have = ", ".join(self.channels) or "none"
            raise ChannelMissingError(
                f"{self.meta.name}: channel {name!r} is missing (source {self.meta.source or '?'}; "
                f"channels present: {have})"
            ) from None

    def has(self, *names: str) -> bool:
        return all(n in self for n in names)

    def require(self, *names: str) -> None:
        missing = [n for n in names if n not in self]
        if missing:
            have = ", ".join(self.channels) or "none"
            raise ChannelMissingError(
                f"{self.meta.name}: missing channel(s) {', '.join(missing)} (source "
                f"{self.meta.source or '?'}; present: {have})"
            )

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.channels)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self) else 0.0

    @property
    def dt_s(self) -> float:
        return 1.0 / self.meta.rate_hz

    @property
    def has_reference(self) -> bool:
        return "beta_ref_rad" in self.channels

    @property
    def has_wheel_speeds(self) -> bool:
        return self.has(*WHEEL_SPEEDS)

    # ----------------------------------------------------------------- derive
    def slice(self, start: int, stop: int, **meta_changes: Any) -> Recording:
        """Samples ``start:stop`` as a new recording (metadata updated with ``meta_changes``)."""
        sl = slice(start, stop)
        return Recording(
            self.t_s[sl], {k: v[sl] for k, v in self.channels.items()},
            self.meta.replace(**meta_changes) if meta_changes else self.meta,
        )

    def with_channels(self, meta: RecordingMeta | None = None, **channels: FloatArray) -> Recording:
        """A copy with channels added or replaced (``None`` removes one)."""
        new = dict(self.channels)
        for k, v in channels.items():
            if v is None:
                new.pop(k, None)
            else:
                new[k] = v
        return Recording(self.t_s, new, meta or self.meta)

    def without(self, *names: str) -> Recording:
        return Recording(self.t_s, {k: v for k, v in self.channels.items() if k not in names},
                         self.meta)

    def with_meta(self, **changes: Any) -> Recording:
        return Recording(self.t_s, self.channels, self.meta.replace(**changes))

    def sample(self, i: int) -> dict[str, float]:
        """Sample ``i`` as a ``{channel: value}`` dict including ``t_s`` (for streaming)."""
        s = {"t_s": float(self.t_s[i])}
        s.update({k: float(v[i]) for k, v in self.channels.items()})
        return s

    def samples(self) -> Iterator[dict[str, float]]:
        """Iterate over samples as dicts, as a streaming observer would receive them."""
        cols = [("t_s", self.t_s), *self.channels.items()]
        for i in range(len(self)):
            yield {k: float(v[i]) for k, v in cols}

    def matrix(self, names: tuple[str, ...] | list[str]) -> FloatArray:
        """Stack the named channels as columns, shape (n, len(names))."""
        self.require(*names)
        return np.column_stack([self[n] for n in names]) if names else np.empty((len(self), 0))

    def __repr__(self) -> str:
        return (f"Recording({self.meta.name!r}, n={len(self)}, {self.duration_s:.1f} s at "
                f"{self.meta.rate_hz:g} Hz, channels={list(self.channels)})")

    def equals(self, other: Recording) -> bool:
        """Exact equality of time base, channels and metadata (NaN == NaN)."""
        if self.names != other.names or len(self) != len(other):
            return False
        if not np.array_equal(self.t_s, other.t_s):
            return False
        if any(not np.array_equal(self[n], other[n], equal_nan=True) for n in self.names):
            return False
        a, b = self.meta.to_dict(), other.meta.to_dict()
        mu_a, mu_b = a.pop("mu"), b.pop("mu")
        same_mu = (np.isnan(mu_a) and np.isnan(mu_b)) or mu_a == mu_b
        return same_mu and a == b
