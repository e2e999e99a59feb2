"""The tuning of ``ekf-dbm``: its objective over recordings prepared once (:class:`FitPiece`,
:func:`mean_error`), which recordings fit a sample budget, and the parameter search
(bounded Nelder-Mead from several seeded starting points, each followed by one restart with
a smaller simplex), and the memo of its results.

**The memo.** A search is a deterministic function of the recordings it scores, the filter's
packed parameters at the start, the tuned names, the start point, the bounds and the search
settings, so its result can be reused wherever the same search comes again: the hybrid TCN
tunes the very EKF-DBM the benchmark tunes beside it, on the same training split, once per
training seed (with one start: the first of the benchmark's EKF-DBM's three).
:func:`multistart_nelder_mead` keys the search from each start by a SHA-256 of all of those
inputs (:func:`search_key`: array bytes, dtypes and shapes included) and keeps its end in
this process;
:func:`memo_entries` and :func:`add_memo_entries` carry results between the benchmark's worker
processes. A key that differs in any input is another search: a hit returns exactly what the
search would have returned, so the memo changes the time of a fit, never its numbers. It holds
only what this process computed or was handed (nothing on disk: a new code version cannot be
served an old result).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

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
    #: Objective at the first starting point (``f0``).
    objective_start: float


def multistart_nelder_mead(objective: Callable[[FloatArray], float], theta0: FloatArray,
                           f0: float, lo: FloatArray, hi: FloatArray, *, starts: int,
                           max_evals: int, seed: int = 0, memo_key: str | None = None
                           ) -> SearchResult:
    """Minimise ``objective`` within ``[lo, hi]`` from ``theta0`` (objective ``f0``) and
    ``starts − 1`` seeded uniform perturbations of it by up to ×/÷ 3 (the coordinates are
    logarithms); the lowest objective over all starts wins.

    From each start: Nelder-Mead with an initial simplex of steps ln 3 (60 % of
    ``max_evals``), then a restart from its best point with steps ln 1.5 (40 %): a restart
    is the standard cure for a simplex that collapsed early in a valley.

    The starts are drawn one after the other, so the first ``k`` starts of a search with
    more are those of a search with ``k``. With ``memo_key`` (:func:`search_key` of the
    objective and the bounds) the search from each start is memoised (module docstring):
    a search with 1 start reuses the first start of one with 3.
    """
    from scipy.optimize import minimize

    n = len(theta0)
    rng = np.random.default_rng(seed)
    points = [theta0] + [np.clip(theta0 + rng.uniform(-math.log(3.0), math.log(3.0), n), lo, hi)
                         for _ in range(starts - 1)]

    def from_start(s0: FloatArray) -> _Local:
        cur, fcur = s0, (f0 if s0 is theta0 else objective(s0))
        nfev = 0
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
        return _Local(np.array(cur, dtype=np.float64), fcur, nfev)

    best, fbest, nfev = theta0, f0, 0
    per_start = []
    for s0 in points:
        if memo_key is None:
            local = from_start(s0)
        else:
            k = search_key((), {"search": memo_key, "max_evals": max_evals, "f0": repr(f0)},
                           s0, lo, hi)
            if k not in _MEMO:
                _MEMO[k] = from_start(s0)
            local = _MEMO[k]
        nfev += local.n_evaluations
        per_start.append(local.objective)
        if local.objective < fbest:
            best, fbest = local.theta.copy(), local.objective
    return SearchResult(best, fbest, nfev, per_start, f0)


class _Local(NamedTuple):
    """The end of the search from one start: its best point, objective, evaluations."""

    theta: FloatArray
    objective: float
    n_evaluations: int


#: Searches from one start in this process, by key (module docstring).
_MEMO: dict[str, _Local] = {}


def search_key(pieces: Sequence[FitPiece], context: Mapping[str, Any], *arrays: FloatArray) -> str:
    """SHA-256 of everything a search depends on: the scored ``pieces`` (every array's dtype,
    shape and bytes), ``context`` (JSON: the filter's configuration, packed start, tuned
    names, search settings) and ``arrays`` (start point, bounds)."""
    h = hashlib.sha256(json.dumps(context, sort_keys=True, default=repr).encode())

    def add(a: Any) -> None:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())

    for pc in pieces:
        h.update(b"piece")
        for a in pc.inputs:
            add(a)
        add(pc.mask)
        if pc.ref is not None:
            add(pc.ref)
    for a in arrays:
        h.update(b"array")
        add(a)
    return h.hexdigest()


def memo_entries() -> dict[str, Any]:
    """The memo's searches held by this process (to hand to another process)."""
    return dict(_MEMO)


def add_memo_entries(entries: Mapping[str, Any]) -> None:
    """Take searches computed by another process (:func:`memo_entries`)."""
    _MEMO.update(entries)


def clear_memo() -> None:
    """Forget every memoised search (tests)."""
    _MEMO.clear()
