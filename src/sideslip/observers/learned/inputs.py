"""The input channels a learned observer trains on: configured, or chosen from what every
training log has (:mod:`.common`'s **Inputs**)."""

from __future__ import annotations

from collections.abc import Collection, Sequence

from ...errors import ChannelMissingError, ConfigError
from ...signals.recording import Recording
from ...signals.schema import IN_CAR, PAPER_INPUTS, PAPER_INPUTS_SPEED
from ...signals.schema import input_channels as schema_input_channels

__all__ = ["inputs_of_channel_sets", "training_inputs"]


def training_inputs(recordings: Sequence[Recording],
                    inputs: tuple[str, ...] | None = None) -> tuple[tuple[str, ...], str]:
    """The input channels to train on and a sentence saying how they were chosen
    (:func:`inputs_of_channel_sets` of the recordings' names and channels)."""
    return inputs_of_channel_sets([(r.meta.name, frozenset(r.names)) for r in recordings],
                                  inputs)


def inputs_of_channel_sets(channel_sets: Sequence[tuple[str, Collection[str]]],
                           inputs: tuple[str, ...] | None = None
                           ) -> tuple[tuple[str, ...], str]:
    """The input channels to train on, from each training recording's (name, channels), and a
    sentence saying how they were chosen.

    ``inputs`` given: those, which every recording must have (else
    :class:`~sideslip.errors.ChannelMissingError` naming recording and channels). None: the
    automatic rule (:func:`~sideslip.signals.schema.input_channels`) over the in-car channels
    all recordings have."""
    if not channel_sets:
        raise ConfigError("no training recordings")
    if inputs is not None:
        lacking = {n: [c for c in inputs if c not in have] for n, have in channel_sets}
        lacking = {n: m for n, m in lacking.items() if m}
        if lacking:
            detail = "; ".join(f"{n} lacks {', '.join(m)}" for n, m in list(lacking.items())[:6])
            raise ChannelMissingError(f"training recordings lack configured inputs: {detail} "
                                      f"(inputs {', '.join(inputs)}); choose inputs that "
                                      "every training log has, or inputs=None (automatic)")
        return inputs, "explicit (configuration key inputs)"
    common = [c for c in IN_CAR if all(c in have for _, have in channel_sets)]
    try:
        chosen = schema_input_channels(common)
    except ChannelMissingError:
        sets = {}
        for n, have in channel_sets:
            try:
                sets[n] = schema_input_channels(have)
            except ChannelMissingError as e:
                raise ChannelMissingError(f"{n}: cannot train on it: {e}") from None
        detail = "; ".join(f"{n}: {', '.join(c)}" for n, c in list(sets.items())[:6])
        raise ConfigError("training recordings have different input channel sets (some with "
                          "wheel speeds, some with speed_mps only) and no speed in common: "
                          f"{detail}. Train one model per channel set, or give inputs "
                          "explicitly.") from None
    if chosen in (PAPER_INPUTS, PAPER_INPUTS_SPEED):
        return chosen, "automatic: the paper's measurement vector"
    absent = [c for c in PAPER_INPUTS if c not in chosen and not
              (c.startswith("wheel_speed") and "speed_mps" in chosen)]
    where = [n for n, have in channel_sets if any(c not in have for c in absent)]
    return chosen, (f"automatic: the paper's measurement vector without {', '.join(absent)} "
                    + ("(not in the training logs)" if len(where) == len(channel_sets) else
                       f"(missing in {len(where)} of {len(channel_sets)} training recordings: "
                       f"{', '.join(where[:3])}{' …' if len(where) > 3 else ''})"))
