"""Grid search over layer sizes (paper Section V-B: "A grid search was performed to choose the
sizes of the layers"), selected on the validation part of the training split only.

Each grid point trains a fresh observer on ``train`` and scores the MAE of its monitored β̂
(:class:`~sideslip.observers.Monitored`, as the evaluation protocol scores it) on the usable
samples (reference speed ≥ ``MIN_SPEED_MPS``) of ``validation``; the lowest wins. The test split is never
seen. Backends:

* ``"sequential"`` (default): one point after the other in this process.
* ``"optuna"``: an optuna study with a :class:`optuna.samplers.GridSampler`. With
  ``storage="postgresql://…"`` (or ``sqlite:///file.db``) and a shared ``study_name``, several
  machines running the same call share one study and split the grid between them; the result
  lists every completed trial in the study.

The paper does not publish its grid; :data:`~sideslip.observers.learned_presets.PAPER_GRID`
spans its chosen sizes with smaller, larger and shallower alternatives. Each observer's default
grid is named in its registry traits (:func:`default_grid`).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..observers import Monitored, Observer, make_observer, observer_names, observer_traits
from ..signals.derived import MIN_SPEED_MPS, usable_reference
from ..signals.recording import Recording
from ..vehicle.presets import VehicleParams, get_vehicle


def default_grid(observer: str) -> dict[str, list[Any]]:
    """The default tuning grid of ``observer`` (its registry traits' ``grid``: the paper's
    layer sizes for the MLPs, the recurrent size of the GRU, the width and the receptive
    field of the TCN); ConfigError for one without a grid."""
    grid = observer_traits(observer).grid
    if not grid:
        have = [n for n in observer_names() if observer_traits(n).grid_target]
        raise ConfigError(f"no default grid for {observer!r}: give one (--grid KEY=V1,V2;…), "
                          f"defaults exist for {', '.join(have)}")
    return grid


@dataclass(frozen=True)
class Trial:
    params: dict[str, Any]
    val_mae_mrad: float
    fit_s: float

    def to_dict(self) -> dict[str, Any]:
        return {"params": _jsonable(self.params), "val_mae_mrad": self.val_mae_mrad,
                "fit_s": self.fit_s}


@dataclass(frozen=True)
class TuneResult:
    best_params: dict[str, Any]
    best_val_mae_mrad: float
    trials: list[Trial] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"best_params": _jsonable(self.best_params),
                "best_val_mae_mrad": self.best_val_mae_mrad,
                "trials": [t.to_dict() for t in self.trials]}


def _jsonable(params: Mapping[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in params.items()}


def validation_mae_mrad(observer: Observer | Monitored, validation: Sequence[Recording],
                        min_speed_mps: float = MIN_SPEED_MPS) -> float:
    """MAE of the monitored β̂ over the usable samples of ``validation``, mrad."""
    monitored = Monitored.wrap(observer)
    errs = []
    for r in validation:
        m = usable_reference(r, min_speed_mps)
        if m.any():
            errs.append(monitored.estimate(r).beta_rad[m] - r["beta_ref_rad"][m])
    if not errs:
        raise ConfigError("the validation recordings have no usable samples (reference speed "
                          f"≥ {min_speed_mps} m/s); cannot select on them")
    return float(np.mean(np.abs(np.concatenate(errs)))) * 1e3


def grid_points(grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Every combination of the grid's values, in a fixed order."""
    keys = list(grid)
    for k in keys:
        if not grid[k]:
            raise ConfigError(f"grid entry {k!r} has no values")
    return [dict(zip(keys, combo, strict=True))
            for combo in itertools.product(*(grid[k] for k in keys))]


def parse_grid(spec: str) -> dict[str, list[Any]]:
    """Parse a grid written on a command line: ``"stage1=16-32-64-128,32-64-128;stage2=32-16"``.

    Entries are separated by ``;``, values by ``,``; a value with ``-`` is a tuple of layer
    sizes, a plain number an int or float, anything else a string.
    """
    grid: dict[str, list[Any]] = {}
    for part in filter(None, (p.strip() for p in spec.split(";"))):
        key, sep, vals = part.partition("=")
        if not sep or not key.strip() or not vals.strip():
            raise ConfigError(f"grid entry {part!r} is not KEY=V1,V2,... (e.g. "
                              "stage1=16-32-64-128,32-64-128)")
        grid[key.strip()] = [_parse_value(v.strip()) for v in vals.split(",") if v.strip()]
    if not grid:
        raise ConfigError(f"empty grid specification {spec!r}")
    return grid


def _parse_value(v: str) -> Any:
    try:
        if "-" in v.lstrip("-"):
            return tuple(int(s) for s in v.split("-"))
        return int(v)
    except ValueError:
        try:
            return float(v)
        except ValueError:
            return v


def _encode(v: Any) -> Any:
    return "-".join(str(int(s)) for s in v) if isinstance(v, (tuple, list)) else v


def _decode(v: Any, choices: Sequence[Any]) -> Any:
    for c in choices:
        if _encode(c) == v:
            return tuple(c) if isinstance(c, (tuple, list)) else c
    raise ConfigError(f"optuna returned {v!r}, which is not one of {list(choices)}")


def grid_search(train: Sequence[Recording], validation: Sequence[Recording],
                grid: Mapping[str, Sequence[Any]] | None = None, *,
                vehicle: VehicleParams | str, observer: str = "hybrid-mlp",
                base_config: Mapping[str, Any] | None = None, backend: str = "sequential",
                storage: str | None = None, study_name: str | None = None,
                n_trials: int | None = None, min_speed_mps: float = MIN_SPEED_MPS,
                log: Callable[[str], None] | None = None) -> TuneResult:
    """Train ``observer`` for every point of ``grid`` and pick the lowest validation MAE.

    ``grid`` maps constructor keywords to candidate values (default: the observer's
    :func:`default_grid`);
    ``base_config`` holds the other keywords (e.g. ``{"preset": "paper"}``).
    """
    if not validation:
        raise ConfigError("grid search needs validation recordings (the validation part of "
                          "the training split); the test split must not be used for selection")
    veh = get_vehicle(vehicle) if isinstance(vehicle, str) else vehicle
    grid = dict(grid or default_grid(observer))
    base = dict(base_config or {})
    base.setdefault("progress", False)

    def run(params: dict[str, Any]) -> Trial:
        t0 = time.perf_counter()
        obs = make_observer(observer, veh, **{**base, **params})
        obs.fit(train, validation)
        mae = validation_mae_mrad(obs, validation, min_speed_mps)
        trial = Trial(params, mae, time.perf_counter() - t0)
        if log:
            log(f"{observer} {_jsonable(params)}: validation MAE {mae:.3f} mrad "
                f"({trial.fit_s:.1f} s)")
        return trial

    if backend == "sequential":
        trials = [run(p) for p in grid_points(grid)[:n_trials]]
    elif backend == "optuna":
        trials = _optuna(grid, run, storage, study_name, n_trials)
    else:
        raise ConfigError(f"unknown grid-search backend {backend!r}; use 'sequential' or "
                          "'optuna'")
    if not trials:
        raise ConfigError("the grid search completed no trial")
    best = min(trials, key=lambda t: t.val_mae_mrad)
    return TuneResult(best.params, best.val_mae_mrad, trials)


def _optuna(grid: Mapping[str, Sequence[Any]], run: Callable[[dict[str, Any]], Trial],
            storage: str | None, study_name: str | None, n_trials: int | None) -> list[Trial]:
    try:
        import optuna
    except ImportError as e:
        raise ConfigError("backend='optuna' needs optuna (pip install 'sideslip[tune]')") from e
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    space = {k: [_encode(v) for v in vals] for k, vals in grid.items()}
    study = optuna.create_study(storage=storage, study_name=study_name, direction="minimize",
                                sampler=optuna.samplers.GridSampler(space, seed=0),
                                load_if_exists=storage is not None)
    fit_s: dict[int, float] = {}

    def objective(trial: Any) -> float:
        params = {k: _decode(trial.suggest_categorical(k, space[k]), grid[k]) for k in grid}
        t = run(params)
        fit_s[trial.number] = t.fit_s
        trial.set_user_attr("fit_s", t.fit_s)
        return t.val_mae_mrad

    total = len(grid_points(grid))
    study.optimize(objective, n_trials=n_trials or total)
    out = []
    for t in study.trials:
        if t.state == optuna.trial.TrialState.COMPLETE and t.value is not None:
            params = {k: _decode(t.params[k], grid[k]) for k in grid}
            out.append(Trial(params, float(t.value), float(t.user_attrs.get("fit_s", 0.0))))
    return out
