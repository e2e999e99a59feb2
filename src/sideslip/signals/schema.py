"""The channel schema: the one list of channels, their SI units and their meaning.

Names carry the unit (``ay_mps2``). Frames follow ISO 8855 (see :mod:`sideslip.frames`).
In-car channels are what a series car measures and what observers may use as inputs;
reference channels come from a reference sensor (INS/GNSS, optical) and are used only as
training targets and for evaluation.
"""

from __future__ import annotations

from collections.abc import Iterable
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


#: What every learned observer's inputs must hold: the steering angle (β_kin) and a speed.
SPEED_SOURCES = "the four wheel speeds (" + ", ".join(WHEEL_SPEEDS) + ") or speed_mps"


def speed_inputs(available: Iterable[str]) -> tuple[str, ...]:
    """The speed channels of ``available`` an observer reads: the four wheel speeds where all
    four are there, else ``speed_mps``, else ()."""
    avail = set(available)
    if avail.issuperset(WHEEL_SPEEDS):
        return WHEEL_SPEEDS
    return ("speed_mps",) if "speed_mps" in avail else ()


def input_channels(available: Iterable[str]) -> tuple[str, ...]:
    """The learned observers' automatic input vector for a log that has ``available``.

    The paper's measurement vector (:data:`PAPER_INPUTS`; with ``speed_mps`` instead of the
    wheel speeds where a log lacks one of them, :data:`PAPER_INPUTS_SPEED`) where the log has
    it; else that vector restricted to the channels the log has (a log without ``ax_mps2``:
    ay, yaw rate, speed, δ). It always holds ``steer_angle_rad`` and a speed
    (:func:`speed_inputs`); a log without them raises
    :class:`~sideslip.errors.ChannelMissingError`. Wheel speeds count as a set of four: with
    fewer, ``speed_mps`` is the speed and the single wheels are not inputs.
    """
    from ..errors import ChannelMissingError

    avail = set(available)
    for candidate in (PAPER_INPUTS, PAPER_INPUTS_SPEED):
        if avail.issuperset(candidate):
            return candidate
    speed = speed_inputs(avail)
    if "steer_angle_rad" not in avail or not speed:
        missing = [*(() if "steer_angle_rad" in avail else ("steer_angle_rad",)),
                   *(() if speed else ("a speed: " + SPEED_SOURCES,))]
        raise ChannelMissingError(
            f"the observer inputs need steer_angle_rad and {SPEED_SOURCES} (the paper's set "
            f"is {', '.join(PAPER_INPUTS)}); missing: {'; '.join(missing)}; present: "
            f"{', '.join(sorted(avail & set(IN_CAR))) or 'no in-car channel'}")
    return tuple(c for c in ("ax_mps2", "ay_mps2", "yaw_rate_radps", *speed, "steer_angle_rad")
                 if c in avail)


def check_inputs(names: object, required: tuple[str, ...] = ()) -> tuple[str, ...]:
    """An explicit input list, validated: distinct in-car channels of the schema that hold
    ``steer_angle_rad``, a speed (:func:`speed_inputs`) and every channel of ``required``;
    returned as a tuple in the given order. Raises :class:`~sideslip.errors.ConfigError`
    naming what is wrong."""
    from ..errors import ConfigError

    if isinstance(names, str) or not isinstance(names, list | tuple):
        raise ConfigError(f"inputs must be a list of channel names (e.g. ['ay_mps2', "
                          f"'yaw_rate_radps', 'speed_mps', 'steer_angle_rad']), got {names!r}")
    chosen = tuple(names)
    problems = []
    for n in chosen:
        if not isinstance(n, str):
            problems.append(f"{n!r} is not a channel name")
        elif n not in CHANNELS:
            import difflib

            close = difflib.get_close_matches(n, IN_CAR, n=2)
            problems.append(f"{n!r} is not a channel of the schema"
                            + (f" (did you mean {' or '.join(close)}?)" if close else ""))
        elif CHANNELS[n].kind != "in_car":
            problems.append(f"{n!r} is a {CHANNELS[n].kind} channel, not an in-car measurement "
                            "(observers may not read it)")
    dup = sorted({n for n in chosen if chosen.count(n) > 1}, key=str)
    if dup:
        problems.append(f"{', '.join(map(str, dup))} given more than once")
    have = {n for n in chosen if isinstance(n, str)}
    lacking = [c for c in dict.fromkeys(("steer_angle_rad", *required)) if c not in have]
    if lacking:
        problems.append(f"{', '.join(lacking)} missing")
    if not speed_inputs(have):
        problems.append(f"no speed: needs {SPEED_SOURCES}")
    if problems:
        raise ConfigError(f"inputs {list(chosen)}: {'; '.join(problems)}. In-car channels: "
                          f"{', '.join(IN_CAR)}")
    return chosen
