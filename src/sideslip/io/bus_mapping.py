"""The parts of a mapping file that name a signal on a CAN bus or a field of a ROS 2 topic.

A channel of a mapping (:mod:`sideslip.io.mapping`) comes from a log column (``column``), a
DBC signal of a CAN log (``signal``, :class:`CanSignal`) or a field of a ROS 2 bag's topic
(``topic`` and ``field``, :class:`RosField`)::

    [log]
    dbc = "car.dbc"              # CAN logs: the DBC file, relative to the mapping file

    [channels.yaw_rate_radps]    # a CAN signal: unit and scaling from the DBC
    message = "ESP_21"           # optional where the signal name is unique in the DBC
    signal = "YawRate"
    sign_signal = "YawRate_Sign" # optional: magnitude + direction bit (same message)
    sign_negative = 1            # the direction signal's value that means negative
    mux = 2                      # a multiplexed signal: the multiplexer value it is sent with
    frame_id = 0x101             # where the message name occurs on several IDs

    [channels.ay_mps2]           # a ROS 2 field: topic + field path
    topic = "/imu/data"
    field = "linear_acceleration.y"   # indices as in "speeds[2]"
    unit = "m/s^2"
    frame = "flu"                # REP 103 (x forward, y left, z up) = ISO 8855; "frd" flips y/z

``frame`` (per channel, or in ``[log]`` for all) states the axes the field is expressed in:
``flu`` (REP 103 ``base_link``, ISO 8855: the default) or ``frd`` (x forward, y right, z
down, as many IMUs and NED-based stacks report): there the y quantities (ay, vy) and the
rotations about z (yaw rate, steering angle, β) change sign (:func:`frame_sign`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..errors import MappingError

CAN_KEYS = ("message", "signal", "frame_id", "mux", "sign_signal", "sign_negative")
ROS_KEYS = ("topic", "field", "stamp")
#: Time stamps of a ROS message: the header's (where the message has one) or the log's.
STAMPS = ("header", "log")
#: Axis conventions a field may be expressed in (see the module docstring).
FRAMES = {"flu": 1.0, "rep103": 1.0, "iso8855": 1.0, "frd": -1.0}
#: Channels that change sign between FLU and FRD axes: along y, or a rotation about z.
FLIPPED_IN_FRD = ("ay_mps2", "vy_ref_mps", "yaw_rate_radps", "steer_angle_rad", "beta_ref_rad")

_FIELD_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


@dataclass(frozen=True)
class CanSignal:
    """Where a channel comes from in a CAN log: a signal of a DBC message."""

    signal: str
    #: The DBC message (None: the one message that carries ``signal``).
    message: str | None = None
    #: The frame ID, where the message (or signal) occurs on several IDs.
    frame_id: int | None = None
    #: The multiplexer value the (multiplexed) signal is sent with.
    mux: int | None = None
    #: A signal of the same message that holds the direction of a magnitude ``signal``.
    sign_signal: str | None = None
    #: The value of ``sign_signal`` that means negative (any other: positive).
    sign_negative: float = 1.0

    def describe(self) -> str:
        s = f"{self.message}.{self.signal}" if self.message else self.signal
        if self.frame_id is not None:
            s += f" (ID 0x{self.frame_id:X})"
        if self.mux is not None:
            s += f" (mux {self.mux})"
        if self.sign_signal:
            s += f" with sign from {self.sign_signal} (= {self.sign_negative:g}: negative)"
        return s


@dataclass(frozen=True)
class RosField:
    """Where a channel comes from in a ROS 2 bag: a field of a topic's messages."""

    topic: str
    #: Dotted field path, with indices: ``twist.twist.linear.x``, ``speeds[2]``.
    field: str
    #: ``header`` (default: the message's header stamp where it has one, else the log time)
    #: or ``log`` (the time the recorder received it).
    stamp: str = "header"

    def parts(self) -> tuple[str | int, ...]:
        """The field path as attribute names and indices: ``a.b[2]`` -> ``("a", "b", 2)``."""
        out: list[str | int] = []
        for part in self.field.split("."):
            m = _FIELD_PART.match(part)
            assert m is not None  # checked by parse_ros
            out.append(m.group(1))
            out.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
        return tuple(out)

    def describe(self) -> str:
        return f"{self.topic}: {self.field}" + (" (log time)" if self.stamp == "log" else "")


def frame_sign(channel: str, frame: str, where: str, origin: str) -> float:
    """+1 or -1: the factor that brings ``channel`` from axes ``frame`` to ISO 8855."""
    f = frame.lower().replace(" ", "").replace("_", "")
    if f not in FRAMES:
        raise MappingError(f"{origin}: {where}.frame {frame!r} is not known; use one of "
                           f"{', '.join(FRAMES)} (flu = REP 103 = ISO 8855)")
    return FRAMES[f] if channel in FLIPPED_IN_FRD else 1.0


def _int(v: Any, key: str, where: str, origin: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise MappingError(f"{origin}: {where}.{key} must be an integer ≥ 0 (e.g. 0x1A0), "
                           f"got {v!r}")
    return v


def _name(v: Any, key: str, where: str, origin: str) -> str:
    if not isinstance(v, str) or not v.strip():
        raise MappingError(f"{origin}: {where}.{key} must be a non-empty string, got {v!r}")
    return v.strip()


def parse_can(t: Mapping[str, Any], where: str, origin: str) -> CanSignal:
    """The :class:`CanSignal` of a channel table that names ``signal``."""
    neg = t.get("sign_negative", 1)
    if isinstance(neg, bool) or not isinstance(neg, int | float) or not math.isfinite(neg):
        raise MappingError(f"{origin}: {where}.sign_negative must be a number (the direction "
                           f"signal's value that means negative), got {neg!r}")
    if "sign_negative" in t and "sign_signal" not in t:
        raise MappingError(f"{origin}: {where}.sign_negative given without sign_signal")
    return CanSignal(
        signal=_name(t["signal"], "signal", where, origin),
        message=_name(t["message"], "message", where, origin) if "message" in t else None,
        frame_id=_int(t["frame_id"], "frame_id", where, origin) if "frame_id" in t else None,
        mux=_int(t["mux"], "mux", where, origin) if "mux" in t else None,
        sign_signal=(_name(t["sign_signal"], "sign_signal", where, origin)
                     if "sign_signal" in t else None),
        sign_negative=float(neg))


def parse_ros(t: Mapping[str, Any], where: str, origin: str, default_stamp: str) -> RosField:
    """The :class:`RosField` of a channel table that names ``topic``."""
    if "field" not in t:
        raise MappingError(f"{origin}: {where} names a topic but no field (e.g. field = "
                           "\"linear_acceleration.y\")")
    topic = _name(t["topic"], "topic", where, origin)
    field = _name(t["field"], "field", where, origin)
    bad = [p for p in field.split(".") if not _FIELD_PART.match(p)]
    if bad:
        raise MappingError(f"{origin}: {where}.field {field!r}: {bad[0]!r} is not a field name "
                           "(a path such as twist.twist.linear.x or speeds[2])")
    stamp = t.get("stamp", default_stamp)
    if stamp not in STAMPS:
        raise MappingError(f"{origin}: {where}.stamp must be one of {', '.join(STAMPS)} (header: "
                           f"the message's header stamp; log: the receive time), got {stamp!r}")
    return RosField(topic=topic if topic.startswith("/") else "/" + topic, field=field,
                    stamp=stamp)


__all__ = ["CAN_KEYS", "FLIPPED_IN_FRD", "FRAMES", "ROS_KEYS", "STAMPS", "CanSignal", "RosField",
           "frame_sign", "parse_can", "parse_ros"]
