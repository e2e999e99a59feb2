"""The channel schema: the one list of channels, their SI units and their meaning.

Names carry the unit (``ay_mps2``). Frames follow ISO 8855 (see :mod:`sideslip.frames`).
In-car channels are what a series car measures and what observers may use as inputs;
reference channels come from a reference sensor (INS/GNSS, optical) and are used only as
training targets and for evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Kind = Literal["time", "in_car", "reference"]

#: The rate the observers run at, in Hz: every recording an observer sees is sampled on this
#: grid (the paper's in-car sensors are sampled at 50 Hz).
OBSERVER_RATE_HZ = 50.0


@dataclass(frozen=True)
class Channel:
    """One channel of the schema."""

    name: str
    unit: str  # SI unit, spelled as in :mod:`sideslip.units`
    kind: Kind
    description: str
    #: Largest magnitude that is physically plausible for a road vehicle in this unit; a larger
    #: value means the data are in another unit (degrees, km/h, g…) or corrupt.
    plausible_max: float


TIME = Channel("t_s", "s", "time", "time since the start of the log", float("inf"))

CHANNELS: dict[str, Channel] = {
    c.name: c
    for c in (
        TIME,
        Channel("ax_mps2", "m/s^2", "in_car", "longitudinal acceleration at the CoG, x forward", 30.0),
        Channel("ay_mps2", "m/s^2", "in_car", "lateral acceleration at the CoG, y left", 30.0),
        Channel("yaw_rate_radps", "rad/s", "in_car", "yaw rate, positive counter-clockwise", 3.5),
        Channel("wheel_speed_fl_mps", "m/s", "in_car", "front-left wheel speed (ω·R)", 110.0),
        Channel("wheel_speed_fr_mps", "m/s", "in_car", "front-right wheel speed (ω·R)", 110.0),
        Channel("wheel_speed_rl_mps", "m/s", "in_car", "rear-left wheel speed (ω·R)", 110.0),
        Channel("wheel_speed_rr_mps", "m/s", "in_car", "rear-right wheel speed (ω·R)", 110.0),
        Channel("steer_angle_rad", "rad", "in_car", "front road-wheel steering angle, left positive",
                1.2),
        Channel("speed_mps", "m/s", "in_car",
                "vehicle speed, only where a log has no wheel speeds (origin in metadata)", 110.0),
        Channel("vx_ref_mps", "m/s", "reference", "longitudinal velocity at the CoG (reference)",
                110.0),
        Channel("vy_ref_mps", "m/s", "reference", "lateral velocity at the CoG (reference)", 40.0),
        Channel("beta_ref_rad", "rad", "reference", "side-slip angle at the CoG (reference)", 1.0),
    )
}

WHEEL_SPEEDS: tuple[str, ...] = (
    "wheel_speed_fl_mps", "wheel_speed_fr_mps", "wheel_speed_rl_mps", "wheel_speed_rr_mps",
)
IN_CAR: tuple[str, ...] = tuple(n for n, c in CHANNELS.items() if c.kind == "in_car")
REFERENCE: tuple[str, ...] = tuple(n for n, c in CHANNELS.items() if c.kind == "reference")

#: The paper's measurement vector at step k (Section V-B): ax, ay, yaw rate, the four wheel
#: speeds and the steering angle.
PAPER_INPUTS: tuple[str, ...] = (
    "ax_mps2", "ay_mps2", "yaw_rate_radps", *WHEEL_SPEEDS, "steer_angle_rad",
)
#: The same where a log has no wheel speeds: its speed channel instead.
PAPER_INPUTS_SPEED: tuple[str, ...] = ("ax_mps2", "ay_mps2", "yaw_rate_radps", "speed_mps",
                                       "steer_angle_rad")


def channel(name: str) -> Channel:
    """Look a channel up by name, with a helpful error for typos."""
    from ..errors import ChannelMissingError

    try:
        return CHANNELS[name]
    except KeyError:
        import difflib

        close = difflib.get_close_matches(name, CHANNELS, n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise ChannelMissingError(
            f"{name!r} is not a channel of the schema{hint} Known: {', '.join(CHANNELS)}"
        ) from None


def input_channels(available: tuple[str, ...] | list[str] | set[str]) -> tuple[str, ...]:
    """The paper's input vector for a log: wheel speeds if all four exist, else ``speed_mps``."""
    from ..errors import ChannelMissingError

    avail = set(available)
    for candidate in (PAPER_INPUTS, PAPER_INPUTS_SPEED):
        if avail.issuperset(candidate):
            return candidate
    missing = sorted(set(PAPER_INPUTS_SPEED) - avail)
    raise ChannelMissingError(
        f"the observer inputs need {', '.join(PAPER_INPUTS)} (or speed_mps instead of the four "
        f"wheel speeds); missing: {', '.join(missing)}"
    )
