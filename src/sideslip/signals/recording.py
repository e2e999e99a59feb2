"""The :class:`Recording`: one uniform time base, schema channels in SI, and metadata.

Everything downstream of the readers and the simulator consumes recordings; nothing downstream
sees a raw column name or a non-SI unit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ChannelMissingError, TimeBaseError, VehicleError
from ..vehicle.presets import PRESETS, VehicleParams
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
    """Descriptive metadata of a recording: strings, numbers and the vehicle's parameters
    (serialisable with :meth:`to_dict`)."""

    name: str = "recording"
    #: Where the data came from: a file path, ``"simulator"``…
    source: str = ""
    #: Name of the vehicle: a preset's (see :mod:`sideslip.vehicle.presets`) or the name inside
    #: the user's vehicle TOML file (set both with :meth:`with_vehicle`).
    vehicle: str = ""
    #: The vehicle's parameters where they are not those of the preset called ``vehicle`` (a
    #: user's vehicle TOML file), else None. Observers are checked against the recording by
    #: these parameters (:meth:`vehicle_parameters`), not by the name.
    vehicle_params: VehicleParams | None = None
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

    def with_vehicle(self, vehicle: VehicleParams) -> RecordingMeta:
        """The metadata of a recording made with ``vehicle``: its name, and its parameters
        unless they are exactly the preset of that name."""
        preset = PRESETS.get(vehicle.name)
        return dataclasses.replace(self, vehicle=vehicle.name,
                                   vehicle_params=None if preset == vehicle else vehicle)

    def vehicle_parameters(self) -> VehicleParams | None:
        """The parameters of the recording's vehicle: :attr:`vehicle_params`, else the preset
        called :attr:`vehicle`; None where neither is known."""
        if self.vehicle_params is not None:
            return self.vehicle_params
        return PRESETS.get(self.vehicle)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["vehicle_params"] = (self.vehicle_params.to_dict() if self.vehicle_params is not None
                               else None)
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
        if kw.get("vehicle_params") is not None:
            kw["vehicle_params"] = VehicleParams.from_dict(dict(kw["vehicle_params"]),
                                                           origin="recording metadata")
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

    def select(self, mask: NDArray[np.bool_]) -> Recording:
        """The samples where ``mask`` is True, in order, as a new recording (same metadata)."""
        return Recording(self.t_s[mask], {k: v[mask] for k, v in self.channels.items()},
                         self.meta)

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


def recorded_vehicle(recordings: Sequence[Recording]) -> VehicleParams | None:
    """The one vehicle that ``recordings`` were made with (:meth:`RecordingMeta.vehicle_parameters`),
    None where none names a vehicle.

    Recordings of files with other names but the same parameters count as one vehicle (the
    first one's is returned). Raises :class:`~sideslip.errors.VehicleError` where a recording
    names a vehicle whose parameters are unknown, or where the parameters differ.
    """
    named = [r.meta for r in recordings if r.meta.vehicle]
    if not named:
        return None
    unknown = sorted({m.vehicle for m in named if m.vehicle_parameters() is None})
    if unknown:
        raise VehicleError(f"the logs name vehicle(s) {', '.join(map(repr, unknown))}: no preset "
                           "of that name and no parameters in the recordings; pass --vehicle "
                           "FILE.toml (or set [log].vehicle in the mapping)")
    first = named[0].vehicle_parameters()
    assert first is not None
    for m in named[1:]:
        other = m.vehicle_parameters()
        assert other is not None
        diffs = first.parameter_differences(other)
        if diffs:
            raise VehicleError(
                f"the logs are from vehicles with different parameters: {named[0].name} "
                f"({first.name!r}) and {m.name} ({other.name!r}) differ in {'; '.join(diffs[:5])}"
                "; evaluate them separately or pass --vehicle")
    return first
