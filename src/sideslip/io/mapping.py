"""User mapping files: which column of a log is which channel, in which unit, with which sign.

A mapping is a small TOML file (a documented example: ``examples/mapping-example.toml``)::

    [log]
    vehicle = "stadtpilot-a6"                 # preset, or a vehicle TOML (path beside this file)
    time = { column = "Time", unit = "s" }    # or unit = "ms"; scale and offset allowed
    rate_hz = 100.0                           # optional: grid rate (default: the log's own)

    [channels.ay_mps2]
    column = "LatAcc"
    unit = "g"
    sign = 1          # optional, +1 or -1 (ISO 8855: y left, yaw counter-clockwise)
    scale = 1.0       # optional
    offset = 0.0      # optional, in the column's unit (after scale)

    [channels.steer_angle_rad]
    column = "SteeringWheelAngle"
    unit = "deg"
    steering_wheel = true    # divided by the vehicle's steering_ratio (or steering_ratio = ...)

    [channels.speed_mps]
    column = "VehSpd"
    unit = "km/h"
    source = "ESC vehicle speed"   # recorded as RecordingMeta.speed_source

CAN logs (a DBC names each signal) and ROS 2 bags (a topic and a field path) are mapped with
the same tables, naming ``signal`` or ``topic`` + ``field`` instead of ``column``
(:mod:`sideslip.io.bus_mapping`); ``[log].dbc`` is the DBC file, relative to the mapping file.

The conversion of a column to its channel, in SI (:func:`ColumnSpec.apply`):

    x_SI = sign · f_unit · (x_raw · scale + offset)     [ / i_s for a steering-wheel angle ]

where f_unit is the factor of :func:`sideslip.units.to_si` and i_s the
vehicle's steering ratio. Everything unknown is an error that says what is known: a channel
name (with close matches), a unit, a unit that does not fit the channel (``deg`` for a speed),
a key of the TOML file. A column that is not in the log is reported by the reader with the
file's close column names (:func:`missing_column_error`).
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import MappingError, UnitError, VehicleError
from ..signals.schema import CHANNELS
from ..units import canonical_unit, si_unit, to_si, units_for
from .bus_mapping import CAN_KEYS, ROS_KEYS, CanSignal, RosField, frame_sign, parse_can, parse_ros

#: Keys allowed in each table of a mapping file.
LOG_KEYS = ("vehicle", "time", "rate_hz", "scenario", "name", "delimiter", "decimal", "dbc",
            "stamp", "frame")
TIME_KEYS = ("column", "unit", "scale", "offset")
CHANNEL_KEYS = ("column", "unit", "sign", "scale", "offset", "steering_wheel", "steering_ratio",
                "source", "group", "frame", *CAN_KEYS, *ROS_KEYS)
TOP_KEYS = ("log", "channels")


def _close(word: str, options: Iterable[str], n: int = 3) -> list[str]:
    opts = list(options)
    close = difflib.get_close_matches(word, opts, n=n, cutoff=0.5)
    if not close:  # case-insensitive substring matches help with e.g. "ay" vs "ayCG"
        lw = word.lower()
        close = [o for o in opts if lw and (lw in o.lower() or o.lower() in lw)][:n]
    return close


def _did_you_mean(word: str, options: Iterable[str]) -> str:
    close = _close(word, options)
    return f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""


def _check_keys(table: Mapping[str, Any], allowed: tuple[str, ...], where: str,
                origin: str) -> None:
    for k in table:
        if k not in allowed:
            raise MappingError(f"{origin}: unknown key {k!r} in {where}{_did_you_mean(k, allowed)}"
                               f" Allowed keys: {', '.join(allowed)}")


def _number(v: Any, key: str, where: str, origin: str, *, nonzero: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise MappingError(f"{origin}: {where}.{key} must be a finite number, got {v!r}")
    if nonzero and v == 0:
        raise MappingError(f"{origin}: {where}.{key} must not be 0")
    return float(v)


def _column(v: Any, where: str, origin: str) -> str:
    if not isinstance(v, str) or not v.strip():
        raise MappingError(f"{origin}: {where}.column must be a non-empty string (the column, "
                           f"variable or MDF channel name in the log), got {v!r}")
    return v


@dataclass(frozen=True)
class TimeSpec:
    """The time column: ``t_s = f_unit · (raw · scale + offset)``, s."""

    column: str
    unit: str = "s"
    scale: float = 1.0
    #: Added to the raw value after ``scale``, in ``unit``.
    offset: float = 0.0

    def __post_init__(self) -> None:
        _validate_unit(self.unit, "s", "time", "mapping")

    def apply(self, raw: ArrayLike) -> NDArray[np.float64]:
        """Time stamps in s."""
        return to_si(np.asarray(raw, dtype=np.float64) * self.scale + self.offset, self.unit, "s")


@dataclass(frozen=True)
class ColumnSpec:
    """How one column of a log becomes one channel of the schema."""

    #: Column, MATLAB variable (``struct.field`` for struct fields) or MDF channel name.
    column: str
    #: Unit of the column's values after ``scale`` and ``offset`` (see :mod:`sideslip.units`).
    unit: str
    #: +1 or -1: -1 where the log's axis points the other way than ISO 8855.
    sign: float = 1.0
    #: Raw value multiplier (e.g. a CAN factor), applied first.
    scale: float = 1.0
    #: Added after ``scale``, in ``unit`` (e.g. a sensor zero offset).
    offset: float = 0.0
    #: The column is a steering-wheel angle: divided by the steering ratio (road-wheel angle).
    steering_wheel: bool = False
    #: Steering ratio for ``steering_wheel`` (default: the vehicle's ``steering_ratio``).
    steering_ratio: float | None = None
    #: Where the signal comes from, in words (``speed_mps``: recorded as ``speed_source``).
    source: str = ""
    #: MDF only: the data group to take the channel from where its name occurs in several.
    group: int | None = None
    #: CAN and ROS 2 logs: the DBC signal or the topic field (``column`` then describes it).
    #: A CAN signal's ``unit`` may be "" in the file: the DBC's unit is used.
    bus: CanSignal | RosField | None = None

    def describe(self) -> str:
        where = f"column {self.column!r}" if self.bus is None else \
            f"{'signal' if isinstance(self.bus, CanSignal) else 'topic'} {self.bus.describe()}"
        s = f"{where} [{self.unit or 'unit of the DBC'}]"
        if self.scale != 1.0 or self.offset != 0.0:
            s += f" (raw·{self.scale:g}{self.offset:+g})"
        if self.sign < 0:
            s += ", sign flipped"
        if self.steering_wheel:
            s += ", steering wheel / ratio"
        return s

    def apply(self, raw: ArrayLike, channel: str, steering_ratio: float | None = None
              ) -> NDArray[np.float64]:
        """The channel's values in SI from the raw column (equation in the module docstring)."""
        expected = CHANNELS[channel].unit
        v = to_si(np.asarray(raw, dtype=np.float64) * self.scale + self.offset, self.unit,
                  expected) * self.sign
        if self.steering_wheel:
            ratio = self.steering_ratio if self.steering_ratio is not None else steering_ratio
            if ratio is None:
                raise MappingError(f"channel {channel}: steering_wheel = true needs a steering "
                                   "ratio: set [log].vehicle or steering_ratio for the channel")
            v = v / ratio
        return v


def _validate_unit(unit: Any, expected_si: str, channel: str, origin: str) -> str:
    if not isinstance(unit, str):
        raise MappingError(f"{origin}: channel {channel}: unit must be a string such as "
                           f"{expected_si!r}, got {unit!r}")
    try:
        u = canonical_unit(unit)
    except UnitError as e:
        raise UnitError(f"{origin}: channel {channel}: {e}") from None
    if si_unit(u) != expected_si:
        fits = sorted(units_for(expected_si))
        raise UnitError(f"{origin}: channel {channel}: unit {unit!r} is a {si_unit(u)!r} unit but "
                        f"{channel} is in {expected_si!r}; use one of {', '.join(fits)}")
    return u


@dataclass(frozen=True)
class ColumnMapping:
    """A validated mapping: log columns -> schema channels (see the module docstring)."""

    channels: Mapping[str, ColumnSpec]
    #: The time column; ``None`` only for MDF logs (each MDF signal has its own time base).
    time: TimeSpec | None = None
    #: Vehicle preset name or path of a vehicle TOML file; the recordings' metadata carry the
    #: vehicle's name and, for a file, its parameters (:meth:`RecordingMeta.with_vehicle`).
    vehicle: str = ""
    #: Grid rate, Hz; ``None``: the log's own rate (MDF: the fastest mapped channel's).
    rate_hz: float | None = None
    scenario: str = ""
    #: Recording name (default: the log's file name without suffix).
    name: str = ""
    #: CSV field separator and decimal mark.
    delimiter: str = ","
    decimal: str = "."
    #: Where the mapping came from (a file path, or "mapping").
    origin: str = "mapping"
    #: CAN logs: the DBC file (resolved against the mapping file's folder).
    dbc: str = ""

    def __post_init__(self) -> None:
        o = self.origin
        if not self.channels:
            raise MappingError(f"{o}: the mapping has no [channels.*] table; map at least one "
                               f"channel of {', '.join(n for n in CHANNELS if n != 't_s')}")
        chans: dict[str, ColumnSpec] = {}
        for name, spec in self.channels.items():
            if name not in CHANNELS or name == "t_s":
                self._reject_channel(name, o)
            if not isinstance(spec, ColumnSpec):
                raise MappingError(f"{o}: channel {name}: expected a ColumnSpec, got {spec!r}")
            if spec.unit or not isinstance(spec.bus, CanSignal):
                _validate_unit(spec.unit, CHANNELS[name].unit, name, o)
            if spec.sign not in (1, -1):
                raise MappingError(f"{o}: channel {name}: sign must be +1 or -1, got {spec.sign!r}"
                                   " (use scale for other factors)")
            if spec.steering_wheel and name != "steer_angle_rad":
                raise MappingError(f"{o}: channel {name}: steering_wheel = true is only for "
                                   "steer_angle_rad")
            if spec.steering_ratio is not None and not spec.steering_wheel:
                raise MappingError(f"{o}: channel {name}: steering_ratio given but "
                                   "steering_wheel is not true")
            if spec.steering_ratio is not None and not (
                    math.isfinite(spec.steering_ratio) and 3.0 < spec.steering_ratio < 40.0):
                raise MappingError(f"{o}: channel {name}: steering_ratio {spec.steering_ratio!r} "
                                   "is implausible (a car's is about 10-25)")
            chans[name] = spec
        kinds = {self._kind_of(sp) for sp in chans.values()}
        if len(kinds) > 1:
            raise MappingError(f"{o}: the channels mix {' and '.join(sorted(kinds))}; one mapping "
                               "reads one kind of log")
        wheels = [n for n in chans if n.startswith("wheel_speed_")]
        if "speed_mps" in chans and len(wheels) == 4:
            raise MappingError(f"{o}: map speed_mps only where the log has no wheel speeds; this "
                               "mapping has all four wheel speeds (the observers use those)")
        if self.rate_hz is not None and not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise MappingError(f"{o}: [log].rate_hz must be a positive number, got {self.rate_hz}")
        if self.vehicle:
            try:
                vp = self.vehicle_params()
            except VehicleError as e:
                raise MappingError(f"{o}: [log].vehicle: {e}") from None
        else:
            vp = None
        s = chans.get("steer_angle_rad")
        if s is not None and s.steering_wheel and s.steering_ratio is None and vp is None:
            raise MappingError(f"{o}: channel steer_angle_rad: steering_wheel = true needs the "
                               "steering ratio: set [log].vehicle (a preset or a vehicle TOML) or "
                               "steering_ratio in [channels.steer_angle_rad]")
        object.__setattr__(self, "channels", {n: chans[n] for n in CHANNELS if n in chans})

    # ------------------------------------------------------------------ use
    @staticmethod
    def _kind_of(spec: ColumnSpec) -> str:
        return ("CAN signals" if isinstance(spec.bus, CanSignal) else
                "ROS topics" if isinstance(spec.bus, RosField) else "log columns")

    @property
    def kind(self) -> str:
        """``columns``, ``can`` (DBC signals) or ``ros`` (ROS 2 topic fields)."""
        bus = next(iter(self.channels.values())).bus
        return "can" if isinstance(bus, CanSignal) else "ros" if isinstance(bus, RosField) \
            else "columns"

    def vehicle_params(self):  # -> VehicleParams (import kept lazy: vehicle sits beside io)
        from ..vehicle.presets import get_vehicle

        return get_vehicle(self.vehicle)

    @property
    def steering_ratio(self) -> float | None:
        s = self.channels.get("steer_angle_rad")
        if s is None or not s.steering_wheel:
            return None
        if s.steering_ratio is not None:
            return s.steering_ratio
        return float(self.vehicle_params().steering_ratio)

    def columns(self) -> list[str]:
        """Every column the mapping reads (time first, where there is one)."""
        cols = [self.time.column] if self.time is not None else []
        cols += [s.column for s in self.channels.values() if s.column not in cols]
        return cols

    def describe(self) -> str:
        """One line per mapped channel, for the recordings' notes."""
        return "; ".join(f"{n} <- {s.describe()}" for n, s in self.channels.items())

    # ------------------------------------------------------------------ parse
    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, origin: str = "mapping",
                  base_dir: Path | None = None) -> ColumnMapping:
        """Build from the parsed TOML; ``base_dir`` resolves a relative vehicle TOML path."""
        o = origin
        if not isinstance(data, Mapping):
            raise MappingError(f"{o}: expected tables [log] and [channels.*]")
        _check_keys(data, TOP_KEYS, "the top level", o)
        log = data.get("log", {})
        if not isinstance(log, Mapping):
            raise MappingError(f"{o}: [log] must be a table")
        _check_keys(log, LOG_KEYS, "[log]", o)
        time = None
        if "time" in log:
            tt = log["time"]
            if isinstance(tt, str):  # time = "Time": seconds
                tt = {"column": tt}
            if not isinstance(tt, Mapping):
                raise MappingError(f"{o}: [log].time must be a table such as "
                                   "{ column = \"Time\", unit = \"s\" }")
            _check_keys(tt, TIME_KEYS, "[log].time", o)
            if "column" not in tt:
                raise MappingError(f"{o}: [log].time needs a column")
            unit = tt.get("unit", "s")
            _validate_unit(unit, "s", "time", o)
            time = TimeSpec(column=_column(tt["column"], "[log].time", o), unit=unit,
                            scale=_number(tt.get("scale", 1.0), "scale", "[log].time", o,
                                          nonzero=True),
                            offset=_number(tt.get("offset", 0.0), "offset", "[log].time", o))
        vehicle = log.get("vehicle", "")
        if not isinstance(vehicle, str):
            raise MappingError(f"{o}: [log].vehicle must be a preset name or a path, got "
                               f"{vehicle!r}")
        if vehicle and base_dir is not None and vehicle.endswith(".toml"):
            p = Path(vehicle)
            # relative to the mapping file, like every path in it (else to the working folder)
            if not p.is_absolute() and (base_dir / p).exists():
                vehicle = str((base_dir / p).resolve())
        rate = log.get("rate_hz")
        if rate is not None:
            rate = _number(rate, "rate_hz", "[log]", o)
        strs = {}
        for k, default in (("scenario", ""), ("name", ""), ("delimiter", ","), ("decimal", ".")):
            v = log.get(k, default)
            if not isinstance(v, str) or (k in ("delimiter", "decimal") and not v):
                raise MappingError(f"{o}: [log].{k} must be a string, got {v!r}")
            strs[k] = v
        chans_t = data.get("channels", {})
        if not isinstance(chans_t, Mapping):
            raise MappingError(f"{o}: channels must be tables [channels.<name>]")
        chans: dict[str, ColumnSpec] = {}
        for name, t in chans_t.items():
            where = f"[channels.{name}]"
            if name not in CHANNELS or name == "t_s":
                cls._reject_channel(name, o)
            if not isinstance(t, Mapping):
                raise MappingError(f"{o}: {where} must be a table with column and unit")
            _check_keys(t, CHANNEL_KEYS, where, o)
            column, unit, bus = _source(t, name, where, o, log)
            sw = t.get("steering_wheel", False)
            if not isinstance(sw, bool):
                raise MappingError(f"{o}: {where}.steering_wheel must be true or false")
            ratio = t.get("steering_ratio")
            if ratio is not None:
                ratio = _number(ratio, "steering_ratio", where, o)
            src = t.get("source", "")
            if not isinstance(src, str):
                raise MappingError(f"{o}: {where}.source must be a string")
            grp = t.get("group")
            if grp is not None and (isinstance(grp, bool) or not isinstance(grp, int) or grp < 0):
                raise MappingError(f"{o}: {where}.group must be a data-group index ≥ 0")
            sign = _number(t.get("sign", 1), "sign", where, o)
            frame = t.get("frame", log.get("frame", "flu"))
            if not isinstance(frame, str):
                raise MappingError(f"{o}: {where}.frame must be a string such as \"flu\"")
            chans[name] = ColumnSpec(
                column=column, unit=unit, bus=bus,
                sign=sign * frame_sign(name, frame, where if "frame" in t else "[log]", o),
                scale=_number(t.get("scale", 1.0), "scale", where, o, nonzero=True),
                offset=_number(t.get("offset", 0.0), "offset", where, o),
                steering_wheel=sw, steering_ratio=ratio, source=src, group=grp)
        dbc = log.get("dbc", "")
        if not isinstance(dbc, str):
            raise MappingError(f"{o}: [log].dbc must be the path of a DBC file, got {dbc!r}")
        if dbc and base_dir is not None and not Path(dbc).is_absolute():
            dbc = str((base_dir / dbc).resolve())  # relative to the mapping file
        return cls(channels=chans, time=time, vehicle=vehicle, rate_hz=rate, origin=o, dbc=dbc,
                   **strs)

    @staticmethod
    def _reject_channel(name: str, origin: str) -> None:
        if name == "t_s":
            raise MappingError(f"{origin}: the time column goes into [log].time = {{ column = ..., "
                               "unit = ... }}, not [channels.t_s]")
        raise MappingError(f"{origin}: [channels.{name}]: {name!r} is not a channel of the schema"
                           f"{_did_you_mean(name, CHANNELS)} Known: "
                           f"{', '.join(n for n in CHANNELS if n != 't_s')}")


def _source(t: Mapping[str, Any], name: str, where: str, o: str, log: Mapping[str, Any]
            ) -> tuple[str, str, CanSignal | RosField | None]:
    """``(column, unit, bus)`` of a channel table: a log column, a DBC signal (its unit may be
    left to the DBC) or a ROS field (unit default: the channel's SI unit, as REP 103 states)."""
    kinds = [k for k in ("column", "signal", "topic") if k in t]
    if not kinds:
        raise MappingError(f"{o}: {where} needs 'column' (a log column), or 'signal' (a DBC "
                           "signal of a CAN log), or 'topic' and 'field' (a ROS 2 bag)")
    if len(kinds) > 1:
        raise MappingError(f"{o}: {where} names {' and '.join(kinds)}: give only one of them")
    stray = [k for k in (*CAN_KEYS, *ROS_KEYS) if k in t
             and k not in (CAN_KEYS if kinds[0] == "signal" else ROS_KEYS if kinds[0] == "topic"
                           else ())]
    if stray:
        raise MappingError(f"{o}: {where}.{stray[0]} does not go with {kinds[0]} (CAN keys: "
                           f"{', '.join(CAN_KEYS)}; ROS keys: {', '.join(ROS_KEYS)})")
    bus: CanSignal | RosField | None
    if kinds[0] == "signal":
        bus = parse_can(t, where, o)
        return bus.describe(), t.get("unit", ""), bus
    if kinds[0] == "topic":
        stamp = log.get("stamp", "header")
        bus = parse_ros(t, where, o, stamp if isinstance(stamp, str) else "")
        return bus.describe(), t.get("unit", CHANNELS[name].unit), bus
    if "unit" not in t:
        raise MappingError(f"{o}: {where} needs 'unit' (the channel's unit is "
                           f"{CHANNELS[name].unit!r}; say which unit the column is in)")
    return _column(t["column"], where, o), t["unit"], None


def parse_mapping(text: str, *, origin: str = "mapping",
                  base_dir: Path | None = None) -> ColumnMapping:
    """Parse mapping TOML text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise MappingError(f"{origin}: not valid TOML: {e}") from None
    return ColumnMapping.from_dict(data, origin=origin, base_dir=base_dir)


def load_mapping(path: str | Path) -> ColumnMapping:
    """Read and validate a mapping TOML file (a relative vehicle TOML is found beside it)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise MappingError(f"cannot read mapping file {p}: {e.strerror or e}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise MappingError(f"{p}: a mapping file must be UTF-8 text (TOML)") from None
    return parse_mapping(text, origin=str(p), base_dir=p.parent)


def as_mapping(mapping: str | Path | ColumnMapping) -> ColumnMapping:
    """A :class:`ColumnMapping` from a mapping or the path of a mapping file."""
    if isinstance(mapping, ColumnMapping):
        return mapping
    if isinstance(mapping, str | Path):
        return load_mapping(mapping)
    raise MappingError(f"mapping must be a path to a TOML file or a ColumnMapping, got "
                       f"{type(mapping).__name__}")


def missing_column_error(path: Path | str, column: str, what: str,
                         available: Iterable[str]) -> MappingError:
    """The error for a mapped column that the log lacks: file, column, close names."""
    avail = list(available)
    close = _close(column, avail, n=5)
    hint = f" Close names in the file: {', '.join(repr(c) for c in close)}." if close else ""
    listing = (f" The file has {len(avail)} columns: {', '.join(repr(a) for a in avail[:30])}"
               f"{' …' if len(avail) > 30 else ''}.") if avail else " The file has no columns."
    return MappingError(f"{path}: {what} column {column!r} is not in the log.{hint}{listing}")


__all__ = ["ColumnMapping", "ColumnSpec", "TimeSpec", "as_mapping", "load_mapping",
           "missing_column_error", "parse_mapping"]
