"""Mirror symmetry S: the left–right mirror image of a drive (ISO 8855 axes).

A car turning left is the mirror image of one turning right: mirroring the road in the
vehicle's x–z plane negates every lateral and yaw quantity (ay, yaw rate, steering angle, vy,
β) and swaps the left and right wheels; longitudinal quantities (ax, speeds) are unchanged.
An exact side-slip observer is therefore odd under S: β̂(S·x) = −β̂(x).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .recording import Recording

#: Channels that S negates.
ODD_CHANNELS = frozenset({"ay_mps2", "yaw_rate_radps", "steer_angle_rad", "vy_ref_mps",
                          "beta_ref_rad"})
#: Channel pairs that S swaps (left ↔ right).
SWAPPED_CHANNELS: dict[str, str] = {
    "wheel_speed_fl_mps": "wheel_speed_fr_mps", "wheel_speed_fr_mps": "wheel_speed_fl_mps",
    "wheel_speed_rl_mps": "wheel_speed_rr_mps", "wheel_speed_rr_mps": "wheel_speed_rl_mps",
}


def mirror_columns(names: Sequence[str], odd: frozenset[str] = ODD_CHANNELS
                   ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """(signs, source) such that ``(S·x)[j] = signs[j] · x[source[j]]`` for a row ``x`` with
    columns ``names``; ``odd``: the column names S negates (the channels' by default, a
    caller adds its derived odd features). A swapped channel whose partner is not among
    ``names`` raises ValueError (the mirror image would need it)."""
    index = {n: i for i, n in enumerate(names)}
    signs = np.ones(len(names))
    source = np.arange(len(names))
    for j, n in enumerate(names):
        if n in SWAPPED_CHANNELS:
            partner = SWAPPED_CHANNELS[n]
            if partner not in index:
                raise ValueError(f"mirroring {n} needs {partner}, which is not among the columns")
            source[j] = index[partner]
        if n in odd:
            signs[j] = -1.0
    return signs, source


def mirror_rows(x: NDArray[np.float64], signs: NDArray[np.float64],
                source: NDArray[np.int64]) -> NDArray[np.float64]:
    """S applied to the rows of ``x`` (n, c) with :func:`mirror_columns`' ``signs, source``
    (negation and permutation are exact: S·S·x == x to the bit)."""
    return np.asarray(x)[..., source] * signs


def mirror_recording(recording: Recording) -> Recording:
    """The mirror image of ``recording`` (same time base and metadata)."""
    names = list(recording.channels)
    signs, source = mirror_columns(names)  # raises where a swapped partner is missing
    out = {n: signs[j] * np.asarray(recording[names[source[j]]]) for j, n in enumerate(names)}
    return Recording(recording.t_s.copy(), out, recording.meta)
