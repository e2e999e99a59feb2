"""The observer commands: ``evaluate``, ``train``, ``estimate``, ``tune`` and ``export``."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..errors import ConfigError
from ..evaluation.protocol import EvaluationResult, ProtocolConfig
from ..evaluation.provenance import Provenance, check_nothing_fitted
from ..evaluation.seeds import SeededEvaluation, observer_seeds, seeded_config
from ..evaluation.selection import TuneResult
from ..observers import Monitored, Observer, load_observer, make_observer
from ..signals.derived import MIN_SPEED_MPS
from .common import (
    Log,
    Trained,
    check_can_run,
    check_inputs,
    labelled_pieces,
    load_trained,
    protocol_config,
    quiet,
    read_logs,
    vehicle_for,
    write_json,
)


# ---------------------------------------------------------------------------------- evaluate
def evaluate(path: str | Path, *, observer_name: str | None = None, model: str | None = None,
             vehicle: str | None = None, mapping: str | None = None, part: str = "test",
             split_by: str = "blocks", block_s: float = 30.0, seed: int = 0,
             min_speed_mps: float = MIN_SPEED_MPS, preset: str = "paper",
             json_path: str | None = None, train_path: str | Path | None = None,
             train_mapping: str | None = None, inputs: Sequence[str] | None = None,
             n_seeds: int = 1, labels_s: float | None = None,
             settings: Mapping[str, Any] | None = None,
             log: Log = quiet) -> SeededEvaluation:
    """Score an observer on a log with the evaluation protocol: fitted on the train split
    here, or a trained ``model`` on the test split it was trained with, or (``train_path``)
    fitted on all of the logs at ``train_path`` (read with ``train_mapping``, default
    ``mapping``) and scored on all of ``path``; ``labels_s``: only the first that many seconds
    of labelled driving at ``train_path`` are used (:func:`~..evaluation.split.
    first_labelled`). ``settings``: constructor keywords of the observer on top of its
    preset (:func:`observer_settings`). ``part="all"`` fits nothing. A learned
    ``observer_name`` is trained once per training seed 0…``n_seeds``−1 and its scores are
    the medians over the seeds (:mod:`~sideslip.evaluation.seeds`); a physics observer runs
    once. Write the result as JSON to ``json_path`` if given."""
    from ..evaluation.protocol import run_protocol, run_transfer

    if (observer_name is None) == (model is None):
        raise ConfigError("give exactly one of --observer NAME or --model FILE")
    if model is not None and (train_path is not None or inputs is not None or settings):
        raise ConfigError("--train, --inputs and --set fit an observer: use them with "
                          "--observer NAME, not with --model (a model is trained already)")
    if model is not None and n_seeds != 1:
        raise ConfigError(f"--n-seeds {n_seeds} trains the observer once per seed, and {model} "
                          "is trained already (with one seed): use --n-seeds with --observer "
                          "NAME, or drop it")
    recs = read_logs(path, mapping, vehicle)
    cfg = protocol_config(split_by, block_s, seed, min_speed_mps)
    if model is not None:
        obs, recs = load_trained(model, recs, vehicle)
        provenance = Provenance.of(obs.training_info)
        provenance.check_scored(model, part, [path])
        cfg = ProtocolConfig(split=provenance.split_or(cfg.split), min_speed_mps=min_speed_mps)
        run = run_protocol(obs, recs, config=cfg, part=part, fit=False, data=str(path),
                           log=log)
        trained_seed = obs.describe().get("config", {}).get("seed")  # None: not learned
        res = SeededEvaluation(obs.name, None if trained_seed is None else (int(trained_seed),),
                               (run,))
    else:
        assert observer_name is not None
        check_inputs(observer_name, inputs)
        check_can_run(observer_name, recs)
        train_recs = ([] if train_path is None else
                      read_logs(train_path, train_mapping or mapping, vehicle))
        if train_recs:
            check_can_run(observer_name, train_recs)
        if labels_s is not None:
            from ..evaluation.split import first_labelled

            if train_path is None:
                raise ConfigError("--labels limits the labelled drives of --train: give "
                                  "--train DATA")
            train_recs = first_labelled(train_recs, labels_s, min_speed_mps)
            log(f"training on the first {labels_s:g} s of labelled driving of {train_path}: "
                + ", ".join(r.meta.name for r in train_recs))
        veh = vehicle_for([*train_recs, *recs], vehicle)
        seeds = observer_seeds(observer_name, n_seeds)
        if seeds is None and n_seeds > 1:
            log(f"{observer_name} is deterministic: it runs once whatever --n-seeds")
        runs: list[EvaluationResult] = []
        for k in seeds or (None,):
            if k is not None and len(seeds or ()) > 1:
                log(f"[{observer_name}] training seed {k}")
            obs = make_observer(observer_name, veh, **observer_settings(
                seeded_config(observer_name, preset, inputs, k), settings))
            if train_path is None:
                check_nothing_fitted(observer_name, obs.needs_fit, part)
            if train_path is not None:
                runs.append(run_transfer(obs, train_recs, recs, config=cfg, data=str(path),
                                         train_data=str(train_path), log=log))
            else:
                runs.append(run_protocol(obs, recs, config=cfg, part=part, fit=True,
                                         data=str(path), log=log))
        res = SeededEvaluation(observer_name, seeds, tuple(runs))
    if json_path:
        write_json(json_path, res.to_dict())
    return res


#: Constructor keywords that have options of their own (``--train-preset``, ``--inputs``,
#: ``--train-seed``/``--n-seeds``): ``--set`` does not take them.
OWN_OPTIONS = {"preset": "--train-preset", "inputs": "--inputs", "seed": "--train-seed or --n-seeds",
               "init": "--pretrain"}


def observer_settings(config: Mapping[str, Any],
                      settings: Mapping[str, Any] | None) -> dict[str, Any]:
    """``config`` (an observer's preset keywords) with the user's ``settings`` (``--set
    KEY=VALUE``) on top; a key that has an option of its own is refused with that option's
    name. Unknown keys are refused by :func:`~sideslip.observers.make_observer`."""
    settings = dict(settings or {})
    own = sorted(k for k in settings if k in OWN_OPTIONS)
    if own:
        raise ConfigError("--set " + ", ".join(f"{k}: use {OWN_OPTIONS[k]}" for k in own))
    return {**config, **settings}


# ---------------------------------------------------------------------------------- train
def train(path: str | Path, *, observer_name: str, out_path: str | Path,
          vehicle: str | None = None, mapping: str | None = None, preset: str = "paper",
          split_by: str = "blocks", block_s: float = 30.0, seed: int = 0,
          inputs: Sequence[str] | None = None, train_seed: int | None = None,
          labelled_every: int | None = None, pretrain: str | None = None,
          finetune: bool = True, twin_preset: str = "paper", twin_cars: int = 1,
          settings: Mapping[str, Any] | None = None,
          cache_dir: str | Path | None = None, log: Log = quiet) -> Trained:
    """Fit an observer on the train split of ``path`` and write a model artifact (with the
    data, split and counts it was trained with). ``inputs``: the input channels of a learned
    observer (None: its default); ``train_seed``: its training seed (None: its preset's);
    ``labelled_every`` = N: train on every N-th recording's training pieces only
    (:func:`~.common.labelled_pieces`). ``pretrain`` (``"sim"`` or a pre-trained artifact):
    pre-train on the simulated twin of the car first (:mod:`.pretrain`; ``twin_cars`` N > 1:
    the nominal car and N − 1 randomised ones), then, with ``finetune`` and a reference in the
    log, fine-tune on the training split. ``settings``: constructor keywords on top of the
    preset (:func:`observer_settings`)."""
    from ..evaluation.split import split_recordings

    check_inputs(observer_name, inputs)
    if pretrain is None and not finetune:
        raise ConfigError("--no-finetune keeps a model pre-trained on the simulated twin: "
                          "use it with --pretrain sim")
    recs = read_logs(path, mapping, vehicle)
    cfg = protocol_config(split_by, block_s, seed)
    veh = vehicle_for(recs, vehicle)
    config = observer_settings(seeded_config(observer_name, preset, inputs, train_seed),
                               settings)
    if pretrain is not None:
        from .pretrain import train_from_twin

        return train_from_twin(recs, str(path), observer_name=observer_name, vehicle=veh,
                               config=config, split=cfg.split, out_path=Path(out_path),
                               pretrain=pretrain, finetune=finetune,
                               labelled_every=labelled_every, twin_preset=twin_preset,
                               twin_cars=twin_cars, cache_dir=cache_dir, log=log)
    train_part, validation, counts = labelled_pieces(split_recordings(recs, cfg.split),
                                                     labelled_every)
    obs = make_observer(observer_name, veh, **config)
    log(f"training {observer_name} on the train split ({counts['train']} samples; "
        f"{counts['validation']} validation, {counts['test']} test held out)")
    t0 = time.perf_counter()
    obs.fit(train_part, validation)
    fit_s = time.perf_counter() - t0
    training = {"data": str(path), "split": cfg.split.to_dict(), "counts": counts,
                "fit_s": fit_s, "preset": preset}
    return Trained(obs.save(out_path, training=training), fit_s, obs.describe(),
                   tuple(obs.input_channels()), counts=counts)


# ---------------------------------------------------------------------------------- estimate
@dataclass(frozen=True)
class Estimated:
    """What ``sideslip estimate`` wrote."""

    path: Path
    n_samples: int
    n_recordings: int
    n_flagged_invalid: int


def estimate(path: str | Path, *, out_path: str | Path, model: str | None = None,
             observer_name: str | None = None, vehicle: str | None = None,
             mapping: str | None = None,
             load: Callable[[str | Path], Observer] = load_observer) -> Estimated:
    """Run a trained ``model`` or a physics observer over a log (no reference needed) and
    write β̂, σ and validity (monitored, as the evaluation scores them) to one file.
    ``load`` reads the artifact ``model`` (a fleet worker passes one that keeps it loaded)."""
    from ..io.estimates import write_estimates

    check_estimate_source(model, observer_name)
    recs = read_logs(path, mapping, vehicle)
    if model is not None:
        obs, recs = load_trained(model, recs, vehicle, load=load)
    else:
        assert observer_name is not None
        obs = make_observer(observer_name, vehicle_for(recs, vehicle))
        if obs.needs_fit:
            raise ConfigError(f"{observer_name} must be trained first: sideslip train "
                              f"--observer {observer_name} DATA --out MODEL, then --model MODEL")
    monitored = Monitored(obs)
    ests = [monitored.estimate(r) for r in recs]
    p = write_estimates(recs, ests, out_path)
    flagged = 0
    for e in ests:
        assert e.valid is not None
        flagged += int(np.count_nonzero(~e.valid))
    return Estimated(p, sum(len(e) for e in ests), len(recs), flagged)


def check_estimate_source(model: str | None, observer_name: str | None) -> None:
    """ConfigError unless exactly one of ``model`` and ``observer_name`` is given."""
    if (observer_name is None) == (model is None):
        raise ConfigError("give exactly one of --model FILE or --observer NAME")


# ---------------------------------------------------------------------------------- tune
def tune(path: str | Path, *, observer_name: str = "hybrid-mlp", grid_spec: str | None = None,
         vehicle: str | None = None, mapping: str | None = None, preset: str = "paper",
         backend: str = "sequential", storage: str | None = None,
         study_name: str | None = None, n_trials: int | None = None, seed: int = 0,
         json_path: str | None = None, log: Log = quiet) -> TuneResult:
    """Grid search over layer sizes on the validation part of the training split of ``path``
    (the test split is not used); write every trial as JSON to ``json_path`` if given."""
    from ..evaluation.selection import grid_search, parse_grid
    from ..evaluation.split import split_recordings

    recs = read_logs(path, mapping, vehicle)
    sp = split_recordings(recs, protocol_config(seed=seed).split)
    res = grid_search(sp.train, sp.validation, parse_grid(grid_spec) if grid_spec else None,
                      vehicle=vehicle_for(recs, vehicle), observer=observer_name,
                      base_config={"preset": preset}, backend=backend, storage=storage,
                      study_name=study_name, n_trials=n_trials, log=log)
    if json_path:
        write_json(json_path, res.to_dict())
    return res


# ---------------------------------------------------------------------------------- export
def export(model: str | Path, out_path: str | Path, *, dtype: str | None = None,
           validity: bool = True, sigma: bool | Literal["auto"] = "auto",
           sequence: bool = False,
           opset: int = 17) -> Path:
    """Export a trained learned observer as an ONNX graph (raw SI measurements in);
    ``sigma``: also its calibrated σ ("auto": where the model has one); ``dtype`` None: the
    exporter's default for the observer (:func:`~sideslip.export.export_onnx`)."""
    from ..export import export_onnx

    return export_onnx(load_observer(model), Path(out_path), dtype=dtype, validity=validity,
                       sigma=sigma, sequence=sequence, opset=opset)
