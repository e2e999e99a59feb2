"""``sideslip train --stream``: train on more drives than fit in memory, on Dask or here.

Three passes over the drives (:func:`~.fleet.drive_paths`), each drive read, used and
dropped by one worker (:class:`~.distributed.Engine`), so memory holds one drive per worker
and the shuffle buffer, whatever the fleet's size:

1. **survey** — each drive's recordings: name, channels, vehicle, and the max |ay| of each
   block (:func:`~sideslip.evaluation.split.block_layout`). The split is then assigned over
   all blocks of all drives at once (:func:`~sideslip.evaluation.split.assign_blocks`): the
   same train/validation/test blocks as ``sideslip train`` on the same logs in memory.
2. **rows** — each drive's training and validation samples as feature rows
   (:meth:`~sideslip.observers.learned.streamable.StreamableObserver.write_training`: rows, or
   whole sequences for a sequence model) in a Parquet file per drive and part
   (:mod:`sideslip.training.stream`), in a work folder. The observer then trains on them as
   a stream (``fit_streamed`` of a
   :class:`~sideslip.observers.learned.streamable.StreamableObserver`, the observers whose
   registry trait ``streamable`` is set: the standardisation from a first pass, the epochs
   through a shuffle buffer).
3. **σ** — each drive's validation residuals of the trained model (four floats per
   sample), on which σ is calibrated (:meth:`~sideslip.observers.Observer.calibrate`).

Every pass gives the same result in-process, on a local cluster or on a running one; the
results are merged in the drives' order, so the artifact does not depend on where the work
ran. The test blocks are never read beyond their block maxima.
"""

from __future__ import annotations

import shutil
import time
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError, ReaderError, VehicleError
from ..evaluation.seeds import seeded_config
from ..evaluation.split import (
    GUARD,
    TEST,
    TRAIN,
    VALIDATION,
    RecordingSplit,
    SplitConfig,
    assign_blocks,
    block_layout,
    split_assigned,
)
from ..kernels.cache import refresh_kernel_cache
from ..observers import make_observer, observer_names, observer_traits
from ..observers.learned.streamable import StreamableObserver
from ..observers.uncertainty import SIGMA_CALIBRATION, Residuals
from ..signals.recording import Recording, recorded_vehicle
from ..training.stream import BUFFER_ROWS
from ..vehicle.presets import VehicleParams, get_vehicle
from .common import Log, Trained, cache_root, protocol_config, quiet, read_logs
from .distributed import Engine, failure_reason
from .fleet import drive_paths, load_model


@dataclass(frozen=True)
class DriveSurvey:
    """Pass 1 of one drive: per recording (name, channels, block max |ay| m/s²), the vehicle
    the drive names (None: none), its samples and the sources of its speed channels."""

    recordings: tuple[tuple[str, frozenset[str], NDArray[np.float64]], ...]
    vehicle: VehicleParams | None
    n_samples: int
    speed_sources: frozenset[str]


def survey_drive(source: str, split: SplitConfig, mapping: str | None,
                 vehicle: str | None) -> DriveSurvey:
    """Pass 1: read ``source`` and describe it (:class:`DriveSurvey`)."""
    recs = read_logs(source, mapping, vehicle)
    try:
        veh = recorded_vehicle(recs)
    except VehicleError:
        veh = None
    return DriveSurvey(tuple((r.meta.name, frozenset(r.names), block_layout(r, split)[1])
                             for r in recs), veh, sum(len(r) for r in recs),
                       frozenset(r.meta.speed_source for r in recs if r.meta.speed_source))


def _split_drive(source: str, parts: Sequence[NDArray[np.int8]], split: SplitConfig,
                 mapping: str | None, vehicle: str | None) -> list[RecordingSplit]:
    """The drive's recordings split with the block parts assigned over the fleet."""
    return split_assigned(read_logs(source, mapping, vehicle), parts, split, source=source)


def _pieces(splits: Sequence[RecordingSplit], part: int) -> list[Recording]:
    return [p for rs in splits for p in rs.pieces(part)]


def write_drive_rows(source: str, parts: Sequence[NDArray[np.int8]],
                     observer: StreamableObserver[Any],
                     train_path: str, validation_path: str, split: SplitConfig,
                     mapping: str | None, vehicle: str | None) -> dict[str, int]:
    """Pass 2: the training and validation samples of the drive ``source`` written to
    ``train_path`` / ``validation_path`` (none where the part has no piece): feature rows
    for an observer of independent samples, whole sequences for a sequence observer
    (:meth:`~sideslip.observers.learned.streamable.StreamableObserver.write_training`);
    validation pieces lacking an input are left
    out, as :meth:`fit` leaves them out. Returns the drive's samples per part and its rows
    (masked-in samples of the sequences)."""
    # the feature rows are compiled code; a worker's observer was unpickled, not fitted
    refresh_kernel_cache()
    splits = _split_drive(source, parts, split, mapping, vehicle)
    counts = {name: int(sum(np.sum(rs.part == code) for rs in splits))
              for name, code in (("train", TRAIN), ("validation", VALIDATION), ("test", TEST),
                                 ("guard", GUARD))}
    inputs = observer.input_channels()
    for name, code, path in (("train", TRAIN, train_path),
                             ("validation", VALIDATION, validation_path)):
        pieces = [p for p in _pieces(splits, code)
                  if code == TRAIN or all(c in p for c in inputs)]
        counts[f"{name}_rows"] = observer.write_training(path, pieces)
    return counts


def drive_residuals(source: str, parts: Sequence[NDArray[np.int8]], model: str,
                    split: SplitConfig, mapping: str | None,
                    vehicle: str | None) -> list[Residuals]:
    """Pass 3: the residuals of the trained ``model`` on the drive's validation pieces."""
    splits = _split_drive(source, parts, split, mapping, vehicle)
    return load_model(model).held_out_residuals(_pieces(splits, VALIDATION))


def _gather(fn: Any, jobs: list[tuple[Any, ...]], what: str, engine: Engine,
            kwargs: dict[str, Any], log: Log) -> list[Any]:
    """``fn`` over ``jobs`` (the first item a drive) on ``engine``, results in the jobs'
    order; ReaderError naming every drive that failed (a fleet with a bad drive would train
    on another split than asked)."""
    out = engine.gather(fn, jobs, what, kwargs)
    failed = [f"{j[0]}: {failure_reason(r)}" for j, r in zip(jobs, out, strict=True)
              if isinstance(r, BaseException)]
    for f in failed:
        log(f"{what}: FAILED {f}")
    if failed:
        raise ReaderError(f"{len(failed)} of {len(jobs)} drive(s) failed in the {what} pass; "
                          "fix or remove them (training on the rest would change the split): "
                          + "; ".join(failed[:10]) + (" …" if len(failed) > 10 else ""))
    return out


def _fleet_vehicle(surveys: Sequence[DriveSurvey], drives: Sequence[Path],
                   vehicle: str | None) -> VehicleParams:
    if vehicle:
        return get_vehicle(vehicle)
    named = {i: s.vehicle for i, s in enumerate(surveys)}
    found = {v for v in named.values() if v is not None}
    if not found:
        raise VehicleError("the logs do not say which vehicle they are: pass --vehicle PRESET "
                           "or --vehicle FILE.toml")
    if len(found) > 1 or None in named.values():
        which = sorted({getattr(v, "name", "none") if v is not None else "none"
                        for v in named.values()})
        raise VehicleError(f"the drives name different vehicles ({', '.join(map(str, which))}; "
                           f"e.g. {drives[0].name}): train one model per vehicle, or pass "
                           "--vehicle")
    return found.pop()


def train_fleet(inputs: Sequence[str | Path], *, observer_name: str, out_path: str | Path,
                vehicle: str | None = None, mapping: str | None = None,
                preset: str = "paper", split_by: str = "blocks", block_s: float = 30.0,
                seed: int = 0, inputs_channels: Sequence[str] | None = None,
                train_seed: int | None = None, workers: int | None = None,
                scheduler: str | None = None, work_dir: str | Path | None = None,
                buffer_rows: int = BUFFER_ROWS, keep_rows: bool = False,
                log: Log = quiet) -> Trained:
    """Train ``observer_name`` on the train split of the drives of ``inputs`` (a folder, a
    glob, files) without holding them (module docstring) and write the model artifact to
    ``out_path``. ``work_dir``: where the feature rows go, in a fresh folder (default: under
    the cache root), removed at the end unless ``keep_rows``."""
    with Engine(workers, scheduler) as engine:
        return _train_fleet(inputs, observer_name, out_path, vehicle, mapping, preset,
                            protocol_config(split_by, block_s, seed).split,
                            seeded_config(observer_name, preset, inputs_channels, train_seed),
                            engine, work_dir, buffer_rows, keep_rows, log)


def _train_fleet(inputs: Sequence[str | Path], observer_name: str, out_path: str | Path,
                 vehicle: str | None, mapping: str | None, preset: str, split: SplitConfig,
                 config: dict[str, Any], engine: Engine, work_dir: str | Path | None,
                 buffer_rows: int, keep_rows: bool, log: Log) -> Trained:
    drives = [d.resolve() for d in drive_paths(inputs)]
    if not drives:
        raise ConfigError(f"{', '.join(map(str, inputs))}: no drive to train on")
    run: dict[str, Any] = {"engine": engine, "log": log}
    io_kw: dict[str, Any] = {"mapping": mapping, "vehicle": vehicle}
    t0 = time.perf_counter()
    surveys: list[DriveSurvey] = _gather(survey_drive, [(str(d), split) for d in drives],
                                         "survey", kwargs=io_kw, **run)
    veh = _fleet_vehicle(surveys, drives, vehicle)
    obs = make_observer(observer_name, veh, **config)
    if not observer_traits(observer_name).streamable or not isinstance(obs,
                                                                        StreamableObserver):
        raise ConfigError(f"{observer_name} does not train on a stream: it fits on whole "
                          "recordings held in memory. Streamed training: "
                          f"{', '.join(observer_names(streamable=True))}; "
                          "train it without --stream (one log or folder)")
    block_parts = assign_blocks([b for s in surveys for _, _, b in s.recordings], split)
    per_drive: list[list[NDArray[np.int8]]] = []
    for s in surveys:
        per_drive.append(block_parts[:len(s.recordings)])
        block_parts = block_parts[len(s.recordings):]
    obs.fix_inputs([(n, c) for s in surveys for n, c, _ in s.recordings])
    log(f"{len(drives)} drive(s), {sum(s.n_samples for s in surveys)} samples surveyed; "
        f"inputs: {', '.join(obs.input_channels())}")
    folder = (Path(work_dir) if work_dir is not None else cache_root() / "rows") / (
        f"{observer_name}-{uuid.uuid4().hex[:12]}")
    (folder / "train").mkdir(parents=True, exist_ok=True)
    (folder / "validation").mkdir(parents=True, exist_ok=True)
    try:
        paths = {part: [folder / part / f"{i:06d}.parquet" for i in range(len(drives))]
                 for part in ("train", "validation")}
        row_jobs = [(str(d), p, obs, str(t), str(v), split) for d, p, t, v
                    in zip(drives, per_drive, paths["train"], paths["validation"], strict=True)]
        counts_per_drive = _gather(write_drive_rows, row_jobs, "rows", kwargs=io_kw, **run)
        counts = {k: sum(c[k] for c in counts_per_drive) for k in counts_per_drive[0]}
        if counts["validation_rows"] < SIGMA_CALIBRATION.min_held_out_samples:
            raise ConfigError(f"the validation part has {counts['validation_rows']} samples, "
                              f"fewer than the {SIGMA_CALIBRATION.min_held_out_samples} σ is "
                              "calibrated on from a stream: data this small train in memory "
                              "(without --stream), where σ adds out-of-fold residuals")
        kind = obs.stream_files
        files = {part: kind(tuple(p for p in ps if p.is_file()), buffer_rows)
                 for part, ps in paths.items()}
        log(f"training {observer_name} on {counts['train_rows']} rows streamed from {folder} "
            f"({counts['validation_rows']} validation; {counts['test']} test samples held "
            f"out; shuffle buffer {buffer_rows} rows)")
        obs.fit_streamed(files["train"], files["validation"],
                         info={"speed_source": sorted(set().union(
                             *(s.speed_sources for s in surveys)))})
        staged = obs.save(folder / "model.sideslip")
        residuals = _gather(drive_residuals, [(str(d), p, str(staged), split) for d, p
                                              in zip(drives, per_drive, strict=True)],
                            "sigma", kwargs=io_kw, **run)
        # σ from the validation residuals alone (enough of them, checked above): the
        # held-out case of the calibration Observer.fit runs
        obs.set_sigma(SIGMA_CALIBRATION.from_residuals(
            [x for r in residuals for x in r], what="validation recordings (read drive by drive)"))
        fit_s = time.perf_counter() - t0
        training = {"data": (str(Path(inputs[0]).resolve()) if len(inputs) == 1
                             else ", ".join(map(str, inputs))),
                    "split": split.to_dict(), "counts": counts, "fit_s": fit_s,
                    "preset": preset,
                    "stream": {"drives": len(drives), "buffer_rows": buffer_rows,
                               "workers": engine.workers, "scheduler": engine.scheduler}}
        path = obs.save(out_path, training=training)
    finally:
        if not keep_rows:
            shutil.rmtree(folder, ignore_errors=True)
    return Trained(path, fit_s, obs.describe(), tuple(obs.input_channels()), counts=counts)
