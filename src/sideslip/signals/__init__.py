"""Signals: the channel schema, :class:`Recording`, validation and resampling."""

from .derived import (
    MIN_SPEED_MPS,
    reference_speed,
    smoothed_abs_ay,
    usable_reference,
    vehicle_speed,
    with_reference_sideslip,
)
from .recording import Recording, RecordingMeta, recorded_vehicle
from .resample import align_channels, lowpass, resample_recording, to_uniform_grid
from .schema import (
    CHANNELS,
    IN_CAR,
    OBSERVER_RATE_HZ,
    PAPER_INPUTS,
    PAPER_INPUTS_SPEED,
    REFERENCE,
    WHEEL_SPEEDS,
    Channel,
    input_channels,
)
from .validation import (
    check_consistency,
    check_finite,
    check_ranges,
    check_rate,
    check_reference,
    check_steering_scale,
    check_time_base,
    find_gaps,
    runs,
    split_at_gaps,
    validate,
)

__all__ = [
    "CHANNELS", "IN_CAR", "MIN_SPEED_MPS", "OBSERVER_RATE_HZ", "PAPER_INPUTS",
    "PAPER_INPUTS_SPEED", "REFERENCE", "WHEEL_SPEEDS", "Channel", "Recording", "RecordingMeta",
    "align_channels", "check_consistency", "check_finite", "check_ranges", "check_rate",
    "check_reference", "check_steering_scale", "check_time_base", "find_gaps", "input_channels", "lowpass",
    "recorded_vehicle", "reference_speed", "resample_recording", "runs", "smoothed_abs_ay", "split_at_gaps",
    "to_uniform_grid", "usable_reference", "validate", "vehicle_speed",
    "with_reference_sideslip",
]
