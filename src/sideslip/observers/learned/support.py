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

**The physics core of every hybrid.** The hybrid TCN corrects the EKF-DBM it runs alongside
(its filter features). The hybrid MLP and GRU estimate β itself (their model part is β_kin or
β̇_kin, far from a filter); with ``physics_core="ekf-dbm"`` they run an EKF-DBM beside the
network, fitted on the same training recordings, and the network's departure from it is the
correction, Δ̂ = β̂_net − β̂_EKF, shrunk by the same gain: β̂ = β̂_EKF + g·(β̂_net − β̂_EKF).
:func:`choose_gain` is the one rule for all of them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ...errors import ConfigError
from ...signals.recording import Recording
from ..uncertainty import MIN_HELD_OUT_SAMPLES

if TYPE_CHECKING:
    from .common import LearnedObserver

#: Step of the grid of gains searched by :func:`best_gain`.
GAIN_STEP = 0.05
#: "auto" gain: cross-fitted on folds of whole drives up to this many training samples (k
#: more trainings; beyond, the paper twin's benchmark keeps its time), else on validation.
CROSSFIT_MAX_SAMPLES = 300_000
CROSSFIT_FOLDS = 3
#: The physics cores a hybrid MLP or GRU can fall back to (configuration ``physics_core``).
PHYSICS_CORES = (None, "ekf-dbm")


def drive_of(recording: Recording) -> str:
    """The drive a recording (or a piece of one: ``name[train@12.0s]``) comes from."""
    return recording.meta.name.split("[", 1)[0]


#: ``RecordingMeta.extra`` key of the car a simulated twin's recording was driven by
#: (:mod:`sideslip.commands.pretrain`, several randomised cars).
TWIN_CAR_KEY = "twin_car"


def held_out_unit(recording: Recording) -> str:
    """What is held out whole when choosing on held-out data: the drive
    (:func:`drive_of`), or, in a twin of several randomised cars, the car
    (``extra[TWIN_CAR_KEY]``): its drives share its plant, so a gain chosen on drives of
    cars seen in training would not say how the correction carries to another car."""
    car = dict(recording.meta.extra).get(TWIN_CAR_KEY)
    return drive_of(recording) if car is None else f"car {car}"


def drive_folds(pieces: Sequence[Recording], k: int) -> list[list[int]]:
    """The indices of ``pieces`` in ``k`` folds of whole drives (of whole cars of a twin:
    :func:`held_out_unit`; fewer folds where there are fewer), balanced by sample count: the
    units, largest first (ties by name), each to the fold with the fewest samples so far.
    Deterministic."""
    drives: dict[str, list[int]] = {}
    for i, p in enumerate(pieces):
        drives.setdefault(held_out_unit(p), []).append(i)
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


def check_gain(name: str, gain: object) -> None:
    """ConfigError unless ``gain`` is ``"auto"`` or a number in [0, 1]."""
    if gain != "auto" and not (isinstance(gain, int | float) and not isinstance(gain, bool)
                               and 0.0 <= gain <= 1.0):
        raise ConfigError(f"{name}: correction_gain must be 'auto' or a number in [0, 1], "
                          f"got {gain!r}")


def check_core(name: str, core: object) -> None:
    """ConfigError unless ``core`` is one of :data:`PHYSICS_CORES`."""
    if core not in PHYSICS_CORES:
        raise ConfigError(f"{name}: physics_core must be None (no fallback: the network alone) "
                          f"or 'ekf-dbm', got {core!r}")


#: A cross-fit's best gain and its copies, each with the pieces it held out.
Crossfitted = tuple[float, list[tuple[Any, list[Recording]]]]


def crossfit_folds(train: Sequence[Recording]) -> tuple[list[Recording], list[list[int]]]:
    """The labelled training pieces and their :data:`CROSSFIT_FOLDS` folds of whole drives."""
    pieces = [r for r in train if "beta_ref_rad" in r and len(r) >= 2]
    return pieces, drive_folds(pieces, CROSSFIT_FOLDS)


def crossfit(obs: LearnedObserver[Any], config: dict[str, Any], pieces: Sequence[Recording],
             folds: Sequence[Sequence[int]]
             ) -> tuple[NDArray[np.float64], NDArray[np.float64],
                        list[tuple[Any, list[Recording]]]]:
    """Out-of-fold (Δ, Δ̂) of copies of ``obs``'s class configured by ``config``, each fitted
    through its public :meth:`~sideslip.observers.Observer.fit` on the other folds of
    ``pieces`` (no σ; the input monitor's limits ``obs`` fitted on all its training drives, as
    σ's own out-of-fold copies keep them) and scored on the fold it did not see
    (:meth:`~.common.LearnedObserver.correction_deltas`), and the copies with the pieces each
    held out."""
    true, hat, copies = [], [], []
    for k, fold in enumerate(folds):
        copy = type(obs)(obs.vehicle, **config)
        copy.fit([pieces[i] for j, f in enumerate(folds) if j != k for i in f], None,
                 calibrate=False, monitor_thresholds=obs.monitor_thresholds)
        held = [pieces[i] for i in fold]
        for t, h in (copy.correction_deltas(r) for r in held):
            true.append(t)
            hat.append(h)
        copies.append((copy, held))
    return np.concatenate(true), np.concatenate(hat), copies


def choose_capacity(obs: LearnedObserver[Any], train: Sequence[Recording], n_train: int,
                    candidates: dict[str, dict[str, Any]]
                    ) -> tuple[str | None, str, Crossfitted | None]:
    """The network size of ``candidates`` (name -> configuration keys) whose cross-fitted
    copies (:func:`crossfit`, the folds of :func:`choose_gain`) give the lowest out-of-fold
    mean |Δ − g·Δ̂| at their best gain g (ties: the first, the smallest), how it was chosen,
    and that size's (g, copies) for :func:`choose_gain` to reuse. None where there are not
    ≥ 2 drives and ≤ :data:`CROSSFIT_MAX_SAMPLES` samples to cross-fit on, with the reason."""
    pieces, folds = crossfit_folds(train)
    if len(folds) < 2 or n_train > CROSSFIT_MAX_SAMPLES:
        return None, (f"not chosen: {len(folds)} drive fold(s), {n_train} samples (cross-fit "
                      f"needs ≥ 2 drives and ≤ {CROSSFIT_MAX_SAMPLES} samples)"), None
    scores = {}
    best: tuple[float, str, float, list[Any]] | None = None
    for name, keys in candidates.items():
        config = {**obs.get_config(), **keys, "capacity": None, "correction_gain": 1.0}
        true, hat, copies = crossfit(obs, config, pieces, folds)
        g = best_gain(true, hat)
        err = float(np.mean(np.abs(true - g * hat)))
        scores[name] = f"{1e3 * err:.3f} mrad at g {g:.2f}"
        if best is None or err < best[0]:
            best = (err, name, g, copies)
    assert best is not None
    return best[1], (f"cross-fitted on {len(folds)} folds of whole drives, out-of-fold MAE "
                     + ", ".join(f"{k} {v}" for k, v in scores.items())), (best[2], best[3])


def choose_gain(obs: LearnedObserver[Any], train: Sequence[Recording],
                validation: Sequence[Recording] | None, n_train: int,
                crossfitted: Crossfitted | None = None
                ) -> tuple[float, str, list[tuple[Any, list[Recording]]]]:
    """g of β̂ = β̂_core + g·Δ̂ for the just-trained ``obs``, how it was chosen, and the
    cross-fitted copies with the whole drives each held out (σ's out-of-fold residuals reuse
    them; empty where it was not cross-fitted). ``crossfitted``: the (g, copies) of a
    cross-fit of this configuration already run (:func:`choose_capacity`), reused.

    A configured number is taken as it is. ``"auto"``: where the training recordings come
    from ≥ 2 drives and hold ≤ :data:`CROSSFIT_MAX_SAMPLES` samples, cross-fitted on
    :data:`CROSSFIT_FOLDS` folds of whole drives (:func:`drive_folds`; k more trainings of a
    copy at gain 1, each scoring the fold it did not see); else on the validation part where
    it holds ≥ :data:`~sideslip.observers.uncertainty.MIN_HELD_OUT_SAMPLES` reference
    samples; else 1."""
    gain = obs.configured_gain
    if not obs.has_physics_core:
        return 1.0, "1: no physics core to fall back to", []
    if gain != "auto":
        return float(gain), "configured (correction_gain)", []
    pieces, folds = crossfit_folds(train)
    if len(folds) >= 2 and n_train <= CROSSFIT_MAX_SAMPLES:
        if crossfitted is None:
            true, hat, copies = crossfit(obs, {**obs.get_config(), "correction_gain": 1.0},
                                         pieces, folds)
            g = best_gain(true, hat)
        else:
            g, copies = crossfitted
        for copy, _ in copies:
            copy._gain = g
        units = {held_out_unit(p) for p in pieces}
        what = ("twin cars" if all(TWIN_CAR_KEY in dict(p.meta.extra) for p in pieces)
                else "training drives")
        return g, (f"cross-fitted: {len(folds)} folds of whole {what} ({len(units)}), each "
                   "estimated by a copy trained on the others"), copies
    val = [obs.correction_deltas(r) for r in obs._usable(validation)]
    if sum(t.size for t, _ in val) >= MIN_HELD_OUT_SAMPLES:
        return best_gain(np.concatenate([t for t, _ in val]),
                         np.concatenate([h for _, h in val])), (
            "chosen on the validation part (blocks of the training drives)"), []
    return 1.0, "1: too few drives and validation samples to choose it on held-out data", []
