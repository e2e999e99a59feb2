"""The tuning of ``ekf-dbm``: its objective over recordings prepared once (:class:`FitPiece`,
:func:`mean_error`), which recordings fit a sample budget, and the parameter search
(bounded Nelder-Mead from several seeded starting points, each followed by one restart with
a smaller simplex)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from . import kernels as kn
from .layout import LogInputs
from .models import DBM_LOOP

FloatArray = NDArray[np.float64]


class FitPiece(NamedTuple):
    """One recording prepared for any number of filter runs (derived once per recording)."""

    inputs: LogInputs
    #: Samples scored.
    mask: NDArray[np.bool_]
    #: Reference β, rad (None for the NLL objective).
    ref: FloatArray | None


def mean_error(pieces: Sequence[FitPiece], prm: FloatArray) -> float:
    """Mean over the scored samples of |β̂ − β_ref| (rad; pieces with a reference) or of the
    innovation NLL ½(NIS + ln det S) per dynamic sample (pieces without), running the filter
    with the packed parameters ``prm``; NaN when nothing is scored."""
    total, count = 0.0, 0
    for pc in pieces:
        out = DBM_LOOP.run(pc.inputs, prm)
        if pc.ref is not None:
            e = np.abs(out.beta_rad[pc.mask] - pc.ref[pc.mask])
        else:
            sel = out.mode == kn.MODE_DYNAMIC
            e = 0.5 * (out.nis[sel] + out.log_det_s[sel])
        total += float(e.sum())
        count += e.size
    return total / count if count else float("nan")


def spread_within_budget(lengths: Sequence[int], max_samples: int) -> list[int]:
    """Indices of whole pieces (of ``lengths`` samples), evenly spread over the list, taken
    in order until ``max_samples`` would be exceeded (at least one); all when they fit."""
    total = sum(lengths)
    if total <= max_samples:
        return list(range(len(lengths)))
    stride = total / max_samples
    picked: list[int] = []
    budget = 0
    for i in np.unique(np.floor(np.arange(0, len(lengths), stride)).astype(int)):
        if budget + lengths[i] > max_samples and picked:
            break
        picked.append(int(i))
        budget += lengths[i]
    return picked


class SearchResult(NamedTuple):
    """The best point of :func:`multistart_nelder_mead` and how it was found."""

    #: Best point (within the bounds).
    theta: FloatArray
    #: Objective there.
    objective: float
    #: Objective evaluations made by Nelder-Mead (the starting points' own not counted).
    n_evaluations: int
    #: Best objective reached from each starting point, in order.
    objective_per_start: list[float]


def multistart_nelder_mead(objective: Callable[[FloatArray], float], theta0: FloatArray,
                           f0: float, lo: FloatArray, hi: FloatArray, *, starts: int,
                           max_evals: int, seed: int = 0) -> SearchResult:
    """Minimise ``objective`` within ``[lo, hi]`` from ``theta0`` (objective ``f0``) and
    ``starts − 1`` seeded uniform perturbations of it by up to ×/÷ 3 (the coordinates are
    logarithms); the lowest objective over all starts wins.

    From each start: Nelder-Mead with an initial simplex of steps ln 3 (60 % of
    ``max_evals``), then a restart from its best point with steps ln 1.5 (40 %): a restart
    is the standard cure for a simplex that collapsed early in a valley.
    """
    from scipy.optimize import minimize

    n = len(theta0)
    rng = np.random.default_rng(seed)
    points = [theta0] + [np.clip(theta0 + rng.uniform(-math.log(3.0), math.log(3.0), n), lo, hi)
                         for _ in range(starts - 1)]
    best, fbest, nfev = theta0, f0, 0
    per_start = []
    for s0 in points:
        cur, fcur = s0, (f0 if s0 is theta0 else objective(s0))
        for step, share in ((math.log(3.0), 0.6), (math.log(1.5), 0.4)):
            budget = max(1, int(round(share * max_evals)))
            simplex = np.vstack([cur] + [cur + np.eye(n)[i] * step for i in range(n)])
            res = minimize(objective, cur, method="Nelder-Mead",
                           bounds=list(zip(lo, hi, strict=True)),
                           options={"maxfev": budget, "initial_simplex": np.clip(simplex, lo, hi),
                                    "xatol": 1e-3, "fatol": 1e-9})
            nfev += int(res.nfev)
            if res.fun < fcur:
                cur, fcur = np.asarray(res.x, dtype=np.float64), float(res.fun)
        per_start.append(fcur)
        if fcur < fbest:
            best, fbest = cur, fcur
    return SearchResult(best, fbest, nfev, per_start)
