"""How much of a learned correction of the physics core to trust: its gain, chosen on whole
held-out drives.

A hybrid that corrects a physics filter (β̂ = β̂_core + Δ̂) can only be as good as the support
its training data give Δ̂. Where the labelled data are a few minutes of one or two drives, Δ̂
learns those drives, and on the next drive it adds error to the filter instead of removing
it. The gain g ∈ [0, 1] in

    β̂ = β̂_core + g·Δ̂

is the shrinkage of the correction toward the physics core (g = 0: the filter alone; g = 1:
the correction as trained). It is chosen where the network cannot have seen the data: on
**whole drives held out of training** (blocks of one drive share its driver, day, tyres and
sensor offsets, so a block of a training drive is not "unseen"). The training drives are cut
into ``k`` folds of whole drives (:func:`drive_folds`). A copy of the observer trained on the
other folds estimates each fold, and ``g`` minimises the mean absolute error of
β̂_core + g·Δ̂ against the reference over all out-of-fold samples (:func:`best_gain`, a grid of
step :data:`GAIN_STEP`). Each copy learned from (k − 1)/k of the drives, so the gain is, if
anything, conservative for the model trained on all of them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ...signals.recording import Recording

#: Step of the grid of gains searched by :func:`best_gain`.
GAIN_STEP = 0.05


def drive_of(recording: Recording) -> str:
    """The drive a recording (or a piece of one: ``name[train@12.0s]``) comes from."""
    return recording.meta.name.split("[", 1)[0]


def drive_folds(pieces: Sequence[Recording], k: int) -> list[list[int]]:
    """The indices of ``pieces`` in ``k`` folds of whole drives (fewer where there are fewer
    drives), balanced by sample count: the drives, largest first (ties by name), each to the
    fold with the fewest samples so far. Deterministic."""
    drives: dict[str, list[int]] = {}
    for i, p in enumerate(pieces):
        drives.setdefault(drive_of(p), []).append(i)
    sizes = {d: sum(len(pieces[i]) for i in idx) for d, idx in drives.items()}
    n = min(k, len(drives))
    folds: list[list[int]] = [[] for _ in range(n)]
    load = [0] * n
    for d in sorted(drives, key=lambda d: (-sizes[d], d)):
        j = int(np.argmin(load))
        folds[j] += drives[d]
        load[j] += sizes[d]
    return [sorted(f) for f in folds]


def best_gain(delta_true: NDArray[np.float64], delta_hat: NDArray[np.float64]) -> float:
    """The gain g on the grid 0, :data:`GAIN_STEP`, …, 1 that minimises mean |Δ − g·Δ̂| (Δ the
    reference's residual against the physics core, Δ̂ the learned correction, on held-out
    samples); ties go to the smaller gain (the physics core)."""
    grid = np.round(np.arange(0.0, 1.0 + GAIN_STEP / 2, GAIN_STEP), 10)
    err = [float(np.mean(np.abs(delta_true - g * delta_hat))) for g in grid]
    return float(grid[int(np.argmin(err))])
