"""Pre-training on the simulated twin of the user's car (``sideslip train … --pretrain sim``).

**The twin** (:func:`simulated_twin`): the simulated data set of :func:`sideslip.sim.build_dataset`
(preset ``twin_preset``) driven by the car's own vehicle parameters
(``PlantParams(vehicle=car)``: mass, geometry, inertia, steering ratio), its recordings given
the channels the car's log has:

* in-car channels the log lacks are dropped; the references (``vx_ref_mps``, ``vy_ref_mps``,
  ``beta_ref_rad``) stay: they are the pre-training target;
* where the log has ``speed_mps`` instead of wheel speeds, the twin's ``speed_mps`` is what
  the log's speed is: its reference vx where every log's ``speed_source`` names a reference
  sensor (the race log's INS vx), else the mean of its non-driven wheels
  (:func:`~sideslip.signals.derived.vehicle_speed`, an ESC vehicle speed);
* the twin's steering is the road-wheel angle about straight ahead, as the car's is once its
  vehicle's steering zero offset is subtracted: it is marked so
  (:func:`~sideslip.signals.calibration.apply_steer_offset`).

**Randomised cars** (``cars`` N > 1, ``sideslip train --twin-cars N``): the data set is built
N times, car 0 the nominal one and car i > 0 with the plant of
:func:`sideslip.sim.variation.randomised_plant` (mass, inertia, CoG, both tyres' slip
stiffness and shape, steering compliance, roll gradient varied over
:data:`~sideslip.sim.variation.DEFAULT_VARIATION`), each with its own scenario seed; the
recordings are named ``car<i>:<name>`` and carry the car's index (``extra``
:data:`~sideslip.observers.learned.support.TWIN_CAR_KEY`): a correction's gain is then
chosen on whole held-out cars. The car the estimator is built for stays the nominal
one: what the network (or the EKF's tuning) learns must hold across the cars the vehicle file
cannot tell apart, and σ, calibrated on them, carries that spread.

It is a pure function of (preset, seed, cars, vehicle parameters, package version) and is
cached (``twin/`` in :func:`~.common.cache_root`).

**Pre-training** (:func:`pretrain_on_twin`): the observer is fitted on every block of the twin,
its validation part carved from them (:func:`~sideslip.evaluation.split.training_split`);
its σ is calibrated there. An observer that fits without being learned (``ekf-dbm``: its noise
and initial stiffness tuned on the twin's reference) is pre-trained the same way and kept as
it is (``--no-finetune``): the zero-label EKF. Nothing of the car but its channel names and
vehicle parameters is used, so the pre-trained model is the estimator of a car without any reference sample.
**Fine-tuning** starts the observer's ``fit`` on the car's labelled training split from the
pre-trained artifact (the observer's ``init`` configuration).
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..evaluation.split import SplitConfig, training_split
from ..files import atomic_folder
from ..observers import (
    Observer,
    load_observer,
    make_observer,
    observer_class,
    observer_names,
    observer_traits,
)
from ..observers.learned.common import LearnedObserver
from ..observers.learned.inputs import training_inputs
from ..observers.learned.support import TWIN_CAR_KEY
from ..signals.calibration import apply_steer_offset
from ..signals.derived import vehicle_speed
from ..signals.recording import Recording
from ..signals.schema import IN_CAR, REFERENCE
from ..vehicle.presets import VehicleParams
from .common import Log, Trained, cache_root, collecting_warnings, labelled_pieces, quiet

#: Where the twin's ``speed_mps`` comes from (:attr:`TwinSpec.speed_from`), in words.
SPEED_ORIGIN = {"reference": "reference vx", "wheels": "non-driven wheels"}


@dataclass(frozen=True)
class TwinSpec:
    """Which twin: the simulated data-set preset and seed, the car, the channels it keeps."""

    vehicle: VehicleParams
    channels: tuple[str, ...]
    #: ``"reference"`` or ``"wheels"``: where the twin's ``speed_mps`` comes from (None: the
    #: log has wheel speeds, the twin keeps its own).
    speed_from: str | None
    preset: str = "paper"
    seed: int = 0
    #: Cars of the twin: 1 the nominal car; N > 1 adds N − 1 randomised ones (module docstring).
    cars: int = 1

    def describe(self) -> str:
        """The twin in words (what an artifact's ``training.data`` says)."""
        from ..sim.variation import DEFAULT_VARIATION

        speed = ("" if self.speed_from is None else
                 f"; speed_mps from its {SPEED_ORIGIN[self.speed_from]}")
        cars = ("" if self.cars == 1 else
                f"; {self.cars} cars: the nominal one and {self.cars - 1} randomised "
                f"({DEFAULT_VARIATION.describe()})")
        return (f"simulated twin of {self.vehicle.name} (sideslip.sim preset {self.preset}, "
                f"seed {self.seed}; channels {', '.join(self.channels)}{speed}{cars})")

    def key(self) -> str:
        """Cache folder of the simulated data (before the channels are chosen): preset, seed,
        cars, vehicle, a digest of its parameters and the package version."""
        from .. import __version__

        doc = json.dumps(self.vehicle.to_dict(), sort_keys=True, default=str)
        digest = hashlib.sha256(doc.encode()).hexdigest()[:12]
        cars = "" if self.cars == 1 else f"-cars{self.cars}"
        return (f"{self.preset}-seed{self.seed}{cars}-{self.vehicle.name}-{digest}"
                f"-v{__version__}")


def twin_spec(recordings: Sequence[Recording], vehicle: VehicleParams,
              inputs: Sequence[str] | None, preset: str = "paper", seed: int = 0,
              cars: int = 1) -> TwinSpec:
    """The twin of the car whose log is ``recordings`` (module docstring): its channels are
    the inputs a learned observer would choose on the log
    (:func:`~sideslip.observers.learned.common.training_inputs`, or ``inputs``)."""
    channels, _ = training_inputs(recordings, None if inputs is None else tuple(inputs))
    speed_from = None
    if "speed_mps" in channels:
        named = all("reference" in r.meta.speed_source.lower() for r in recordings)
        speed_from = "reference" if named else "wheels"
    if cars < 1:
        raise ConfigError(f"a twin has at least one car, got cars={cars}")
    return TwinSpec(vehicle, tuple(channels), speed_from, preset, seed, int(cars))


def _as_car_logs(rec: Recording, spec: TwinSpec) -> Recording:
    """One twin recording with the car's channels and vehicle (module docstring)."""
    meta = rec.meta.with_vehicle(spec.vehicle)
    new: dict[str, Any] = {c: None for c in rec.names if c in IN_CAR and c not in spec.channels}
    if spec.speed_from is not None:
        new["speed_mps"] = (np.asarray(rec["vx_ref_mps"]) if spec.speed_from == "reference"
                            else vehicle_speed(rec, spec.vehicle))
        meta = meta.replace(speed_source=f"simulated twin: its {SPEED_ORIGIN[spec.speed_from]}")
    offset = float(spec.vehicle.steer_offset_rad)
    if offset:  # logged as the car logs it, then corrected as the commands correct the car's
        new["steer_angle_rad"] = rec["steer_angle_rad"] + offset
    return apply_steer_offset(rec.with_channels(meta, **new), spec.vehicle)


def _build_car(spec: TwinSpec, car: int, log: Log) -> list[Recording]:
    """The simulated data set of car ``car`` of the twin (module docstring)."""
    from .. import sim
    from ..sim.variation import randomised_plant

    plant = randomised_plant(spec.vehicle, car, spec.seed)
    seed = spec.seed if car == 0 else spec.seed * 1000 + car
    where = "twin " if spec.cars == 1 else f"twin car {car} "
    return collecting_warnings(lambda: sim.build_dataset(spec.preset, seed=seed, plant=plant),
                               log, where)


def simulated_twin(spec: TwinSpec, *, cache_dir: str | Path | None = None,
                   log: Log = quiet) -> list[Recording]:
    """The twin's recordings (module docstring), from ``cache_dir`` (default
    ``twin/`` in :func:`~.common.cache_root`) or built and cached there."""
    from .. import sim

    base = Path(cache_dir) if cache_dir is not None else cache_root() / "twin"
    folder = base / spec.key()
    out: list[Recording] = []
    if spec.cars > 1:
        log(f"twin of {spec.cars} cars: {spec.describe()}")
    for car in range(spec.cars):
        where = folder if spec.cars == 1 else folder / f"car{car}"
        if (where / "manifest.json").is_file():
            if spec.cars == 1:
                log(f"pre-training data: {spec.describe()}, from {where}")
            raw = sim.read_dataset(where)
        else:
            if spec.cars == 1:
                log(f"building the {spec.describe()}")
            raw = _build_car(spec, car, log)
            with atomic_folder(where) as tmp:  # replaces a folder left without its manifest
                sim.write_dataset(raw, tmp)
        recs = [_as_car_logs(r, spec) for r in raw]
        if spec.cars > 1:
            recs = [r.with_channels(r.meta.replace(
                name=f"car{car}:{r.meta.name}",
                extra=(*r.meta.extra, (TWIN_CAR_KEY, str(car))))) for r in recs]
        out += recs
    return out


#: What a model trained on the twin alone says of its σ.
SIGMA_FROM_TWIN = ("calibrated on the validation part of the simulated twin: no reference "
                   "sample of the target car was used, so nothing of the car calibrates σ")


def pretrain_on_twin(observer_name: str, spec: TwinSpec, config: dict[str, Any],
                     split: SplitConfig, *, cache_dir: str | Path | None = None,
                     log: Log = quiet) -> tuple[Observer, dict[str, int]]:
    """``observer_name`` (constructor keywords ``config``; a learned one's inputs the twin's
    channels) fitted on every block of the twin of ``spec`` (validation part carved by
    ``split``), σ calibrated on the twin's validation part; and the twin's sample counts."""
    twin = simulated_twin(spec, cache_dir=cache_dir, log=log)
    learned = issubclass(observer_class(observer_name), LearnedObserver)
    extra: dict[str, Any] = {"inputs": list(spec.channels)} if learned else {}
    if "finetune_objective" in config:  # how the car's fine-tune trains, not the twin's
        extra["finetune_objective"] = "supervised"
    obs = make_observer(observer_name, spec.vehicle, **{**config, **extra})
    sp = training_split(twin, split)
    counts = sp.counts()
    log(f"pre-training {observer_name} on the twin: {counts['train']} samples "
        f"({counts['validation']} validation)")
    obs.fit(sp.train, sp.validation)
    if isinstance(obs, LearnedObserver):
        obs.record_training(pretraining={
            "data": spec.describe(), "n_train": counts["train"],
            "n_validation": counts["validation"], "sigma": SIGMA_FROM_TWIN})
    return obs, counts


def _warm_startable(observer_name: str) -> bool:
    return observer_traits(observer_name).warm_start


def _pretrained_path(out_path: Path) -> Path:
    return out_path.with_name(f"{out_path.stem}.pretrained{out_path.suffix or '.sideslip'}")


def train_from_twin(recordings: Sequence[Recording], data: str, *, observer_name: str,
                    vehicle: VehicleParams, config: dict[str, Any], split: SplitConfig,
                    out_path: Path, pretrain: str, finetune: bool = True,
                    labelled_every: int | None = None, twin_preset: str = "paper",
                    twin_cars: int = 1, cache_dir: str | Path | None = None,
                    log: Log = quiet) -> Trained:
    """``sideslip train … --pretrain sim|FILE`` (module docstring) on the car's log
    ``recordings`` (read from ``data``).

    ``pretrain="sim"`` pre-trains on the twin; a path names a model pre-trained so (the
    ``*.pretrained.sideslip`` a fine-tuned run writes beside its model). Without
    ``finetune``, or where a recording lacks ``beta_ref_rad``, the pre-trained model is the
    model (its artifact's ``training.data`` is the twin, ``split`` the car's for
    ``evaluate --model``); else the observer is fitted on the car's training split (every
    ``labelled_every``-th recording's) from the pre-trained artifact (``init``)."""
    from ..evaluation.split import split_recordings

    labelled = all("beta_ref_rad" in r for r in recordings)
    self_supervised = config.get("finetune_objective") == "self-supervised"
    if self_supervised and not finetune:
        raise ConfigError("finetune_objective=self-supervised fine-tunes the pre-trained model "
                          "on the log's drives: drop --no-finetune")
    fits_on_twin = observer_class(observer_name).learns_from_data and not issubclass(
        observer_class(observer_name), LearnedObserver) and pretrain == "sim"
    if not _warm_startable(observer_name) and not (fits_on_twin and
                                                   (not finetune or not labelled)):
        able = observer_names(warm_start=True)
        raise ConfigError(
            f"--pretrain starts {observer_name} from a model pre-trained on the simulated "
            f"twin, which {observer_name} cannot do; observers that can: {', '.join(able)}"
            + (f"; {observer_name} is fitted on the twin alone with --pretrain sim --no-finetune "
               "(or fitted on the log's labels without --pretrain)" if fits_on_twin else ""))
    if finetune and not labelled and not self_supervised:
        log("the log has no beta_ref_rad reference: nothing to fine-tune on; the model "
            "pre-trained on the simulated twin alone is the estimator (as --no-finetune)")
        finetune = False
    t0 = time.perf_counter()
    written: tuple[Path, ...] = ()
    if pretrain == "sim":
        spec = twin_spec(recordings, vehicle, config.get("inputs"), preset=twin_preset,
                         cars=twin_cars)
        pre, twin_counts = pretrain_on_twin(observer_name, spec, config, split,
                                            cache_dir=cache_dir, log=log)
        source = {"pretrain": "sim", "twin": spec.describe(), "twin_counts": twin_counts}
        if not finetune:
            fit_s = time.perf_counter() - t0
            training = {"data": spec.describe(), "split": split.to_dict(),
                        "counts": twin_counts, "fit_s": fit_s,
                        "preset": config.get("preset"), "car_data": data,
                        "fine_tuned": False, **source}
            return Trained(pre.save(out_path, training=training), fit_s, pre.describe(),
                           tuple(pre.input_channels()), counts=twin_counts)
        init = pre.save(_pretrained_path(out_path), training={
            "data": spec.describe(), "counts": twin_counts, **source,
            "fit_s": time.perf_counter() - t0})
        written = (init,)
    else:
        if not finetune:
            raise ConfigError(f"--pretrain {pretrain} --no-finetune: {pretrain} is that model "
                              "already; use it as it is (--model)")
        init = Path(pretrain)
        if not init.is_file():
            raise ConfigError(f"--pretrain takes 'sim' or a pre-trained model artifact; "
                              f"{pretrain} is neither")
        source = {"pretrain": str(init),
                  **{k: v for k, v in load_observer(init).training_info.items()
                     if k in ("twin", "twin_counts")}}
    obs = make_observer(observer_name, vehicle, **{**config, "init": str(init.resolve())})
    if self_supervised:  # the references dropped: not one sample of them is read
        parts = split_recordings([r.without(*REFERENCE) for r in recordings], split)
        train_part, validation, counts = parts.train, parts.validation, parts.counts()
        log(f"fine-tuning {observer_name} self-supervised (no reference read) on "
            f"{counts['train']} samples ({counts['validation']} validation, {counts['test']} "
            "test held out); σ stays the pre-trained model's")
        obs.fit(train_part, validation, calibrate=False)
        obs.adopt_sigma(load_observer(init), "kept by the self-supervised fine-tune: no "
                        "reference on the car")
    else:
        train_part, validation, counts = labelled_pieces(split_recordings(recordings, split),
                                                         labelled_every)
        log(f"fine-tuning {observer_name} on {counts['train']} samples "
            f"({counts['validation']} validation, {counts['test']} test held out)")
        obs.fit(train_part, validation)
    fit_s = time.perf_counter() - t0
    training = {"data": data, "split": split.to_dict(), "counts": counts, "fit_s": fit_s,
                "preset": config.get("preset"), "fine_tuned": True,
                "self_supervised": self_supervised, **source}
    return Trained(obs.save(out_path, training=training), fit_s, obs.describe(),
                   tuple(obs.input_channels()), written, counts=counts)
