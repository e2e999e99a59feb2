"""Calibrations a vehicle file carries, applied to a recording's channels: the one home.

:func:`apply_steer_offset` makes a recording's ``steer_angle_rad`` the road-wheel angle about
the straight-ahead position of the vehicle's wheels,

    δ = δ_logged − δ_0,      δ_0 = ``VehicleParams.steer_offset_rad``

and records the offset it applied in the metadata (``extra["steer_offset_applied_rad"]`` and a
note), so that applying it again, or applying another vehicle's offset, corrects by exactly the
difference: the result is always "logged angle minus the vehicle's offset", whatever was applied
before. Everything that hands recordings to observers (the commands, the evaluation of a log
against a vehicle file) calls it once with the vehicle it runs; the observers themselves use
``steer_angle_rad`` as they receive it. A stream of samples (the live bus) is corrected sample
by sample by :func:`apply_steer_offset_sample`, with the same arithmetic.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from ..errors import ConfigError, SideslipError
from ..vehicle.presets import VehicleParams
from .recording import Recording

#: ``RecordingMeta.extra`` key holding the steering offset already subtracted, rad (repr).
STEER_OFFSET_KEY = "steer_offset_applied_rad"


def steer_offset_applied_rad(recording: Recording) -> float:
    """The offset (rad) that :func:`apply_steer_offset` has subtracted from this recording's
    ``steer_angle_rad``; 0 for a recording as read."""
    return float(dict(recording.meta.extra).get(STEER_OFFSET_KEY, "0.0"))


def check_steer_offset(recording: Recording, expected_rad: float, who: str,
                       error: type[SideslipError] = ConfigError) -> None:
    """``error`` unless ``recording``'s ``steer_angle_rad`` has had exactly ``expected_rad``
    (the steering zero offset of ``who``'s vehicle) subtracted, as the reader does when given
    the vehicle file (:func:`apply_steer_offset`): fitted on corrected angles, an observer fed
    the logged ones would be off by the offset. Nothing where the recording has no steering."""
    if "steer_angle_rad" not in recording:
        return
    applied = steer_offset_applied_rad(recording)
    if abs(applied - expected_rad) > 1e-12:
        raise error(
            f"{recording.meta.name}: {who} has a steering zero offset of {expected_rad!r} rad, "
            f"but this recording's steer_angle_rad has had {applied!r} rad subtracted; read the "
            "log with the vehicle file (sideslip.io.load(path, mapping=..., vehicle='car.toml') "
            "applies its offset, as the sideslip commands do), or apply it with "
            "sideslip.signals.calibration.apply_steer_offset(recording, vehicle)")


def apply_steer_offset(recording: Recording, vehicle: VehicleParams) -> Recording:
    """``recording`` with ``steer_angle_rad`` = logged angle − ``vehicle.steer_offset_rad``.

    A recording without a steering channel, or one already corrected by this offset, is returned
    unchanged. The note says which offset was applied (in degrees, for people).
    """
    if "steer_angle_rad" not in recording:
        return recording
    done = steer_offset_applied_rad(recording)
    want = float(vehicle.steer_offset_rad)
    if want == done:
        return recording
    extra = dict(recording.meta.extra)
    extra[STEER_OFFSET_KEY] = repr(want)
    meta = recording.meta.replace(extra=tuple(sorted(extra.items()))).with_note(
        f"steer_angle_rad: subtracted the steering zero offset {math.degrees(want):+.3f}° "
        f"(road wheel) of vehicle {vehicle.name!r}"
        + (f", replacing {math.degrees(done):+.3f}° applied before" if done else ""))
    return recording.with_channels(meta, steer_angle_rad=recording["steer_angle_rad"] - (want - done))


def apply_steer_offset_sample(sample: Mapping[str, float], vehicle: VehicleParams
                              ) -> dict[str, float]:
    """A streaming sample ``{channel: value}`` as read, with ``steer_angle_rad`` = logged
    angle − ``vehicle.steer_offset_rad`` (the numbers :func:`apply_steer_offset` gives a
    recording as read); a copy, unchanged where the sample has no steering angle."""
    out = dict(sample)
    if "steer_angle_rad" in out:
        out["steer_angle_rad"] = out["steer_angle_rad"] - float(vehicle.steer_offset_rad)
    return out
