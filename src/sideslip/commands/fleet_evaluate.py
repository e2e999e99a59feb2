"""``sideslip evaluate`` over a fleet: per-drive metrics and the pooled ones, drive by drive.

The drives (:func:`~.fleet.drive_paths`) go through two passes on
:class:`~.distributed.Engine` (Dask or in-process), each drive read by one worker:

1. :func:`layout_drive`: each recording's block maxima of |ay|
   (:func:`~sideslip.evaluation.split.block_layout`: a few numbers per block);
2. here: the part of every block of the fleet
   (:func:`~sideslip.evaluation.split.assign_blocks` with the model's stored split), the same
   split that ``evaluate`` makes of all the recordings at once;
3. :func:`score_drive`: the recordings split
   (:func:`~sideslip.evaluation.split.split_recording`), estimated (monitored), scored
   (:func:`~sideslip.evaluation.protocol.score_recording`) with the residuals of their
   reference (:func:`~sideslip.evaluation.noise.noise_residuals`), written to a file per
   drive in a work folder, and the drive's own row returned;
4. here: the pooled result (:func:`~sideslip.evaluation.protocol.pool_scores`,
   :func:`~sideslip.evaluation.noise.pooled_noise_floor`), the code ``evaluate`` scores
   with, reading the drives' files back one at a time, a few times (sums, then the exact
   percentiles and medians: :mod:`sideslip.evaluation.quantiles`).

Memory here holds one drive's scored samples at a time, the drives' rows and per block a few
numbers (segments, the coverages' block counts), never a recording nor the fleet's samples.
A drive that fails in either pass is reported with its reason and left out (with the
model's test split, not: see :func:`_two_passes`); the others are scored.
"""

from __future__ import annotations

import shutil
import time
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, ReaderError, SideslipError
from ..evaluation.noise import NoiseResiduals, noise_residuals, pooled_noise_floor
from ..evaluation.protocol import (
    PRESET_PARAMETERS,
    ProtocolConfig,
    ScoredRecording,
    SegmentResult,
    pool_scores,
    score_recording,
)
from ..evaluation.provenance import Provenance, check_nothing_fitted
from ..evaluation.seeds import SeededEvaluation
from ..evaluation.split import SplitConfig, assign_blocks, block_layout, split_assigned
from ..files import atomic_path
from ..observers import Monitored, Observer, make_observer, observer_traits
from ..signals.derived import MIN_SPEED_MPS
from ..signals.recording import Recording
from ..vehicle.presets import VehicleParams
from .common import (
    Log,
    cache_root,
    load_trained,
    protocol_config,
    quiet,
    read_logs,
    vehicle_for,
    write_json,
)
from .distributed import Engine, check_cluster, failure_reason
from .fleet import drive_paths, load_model, output_name
from .scoring import check_estimate_source

#: The columns of the per-drive table, in order.
DRIVE_COLUMNS = ("drive", "source", "status", "reason", "n_recordings", "n_samples", "n",
                 "mae_mrad", "rmse_mrad", "p95_mrad", "max_mrad", "bias_mrad",
                 "coverage_1sigma", "coverage_2sigma", "nll", "n_sigma", "n_blocks",
                 "mae_normal_mrad", "n_normal", "mae_dynamic_mrad", "n_dynamic",
                 "n_low_speed_excluded", "n_guard", "n_flagged_invalid", "noise_sigma_mrad")
#: Suffixes of the per-drive table and their formats.
TABLE_FORMATS = {".csv": "csv", ".parquet": "parquet"}


@dataclass(frozen=True)
class DriveLayout:
    """A drive's first pass (:func:`layout_drive`): per recording, each block's max smoothed
    |ay|, m/s²."""

    block_max_ay_mps2: tuple[np.ndarray, ...]


#: The arrays of a :class:`~sideslip.evaluation.protocol.ScoredRecording`, in its order.
SCORED_COLUMNS = ("error_rad", "sigma_rad", "abs_ay_mps2", "block_label", "dynamic")


@dataclass(frozen=True, eq=False)
class DriveScores:
    """A drive's second pass (:func:`score_drive`): its row of the table, the observer it
    ran, and per recording the name, segments and counts; the scored samples' arrays and the
    reference's residuals are in the file ``spill`` (:func:`_spill`), read back one drive at
    a time by :class:`SpilledScores` and :class:`SpilledNoise`."""

    spill: str
    recordings: tuple[tuple[str, tuple[SegmentResult, ...], dict[str, int]], ...]
    row: dict[str, Any]
    observer: str
    #: The vehicle the observer ran with (the driver describes the observer from it once).
    vehicle: VehicleParams
    estimate_s: float
    n_samples: int


def _spill(path: Path, scored: Sequence[ScoredRecording],
           noise: Sequence[NoiseResiduals]) -> None:
    """The arrays of a drive's scored recordings and residuals in one ``.npz`` file, written
    under a temporary name and renamed."""
    arrays = {f"{k}.{c}": getattr(x, c) for k, x in enumerate(scored) for c in SCORED_COLUMNS}
    for k, z in enumerate(noise):
        arrays[f"{k}.smooth_fit_rad"], arrays[f"{k}.difference_rad"] = (z.smooth_fit_rad,
                                                                        z.difference_rad)
    with atomic_path(path, stem=path.stem, suffix=".npz") as tmp:  # savez keeps a .npz name
        np.savez(tmp, **arrays)


class SpilledScores:
    """The scored recordings of the drives, read back from their files each time they are
    iterated (what :func:`~sideslip.evaluation.protocol.pool_scores` reads, a few times):
    one drive's arrays in memory at a time."""

    def __init__(self, drives: Sequence[DriveScores]) -> None:
        self.drives = drives

    def __iter__(self) -> Iterator[ScoredRecording]:
        for d in self.drives:
            with np.load(d.spill) as z:
                for k, (name, segments, counts) in enumerate(d.recordings):
                    arrays = {c: z[f"{k}.{c}"] for c in SCORED_COLUMNS}
                    yield ScoredRecording(recording=name, segments=segments, counts=counts,
                                          **arrays)


class SpilledNoise:
    """The reference residuals of the drives, read back as :class:`SpilledScores` reads the
    scores (for :func:`~sideslip.evaluation.noise.pooled_noise_floor`)."""

    def __init__(self, drives: Sequence[DriveScores]) -> None:
        self.drives = drives

    def __iter__(self) -> Iterator[NoiseResiduals]:
        for d in self.drives:
            with np.load(d.spill) as z:
                for k in range(len(d.recordings)):
                    yield NoiseResiduals(z[f"{k}.smooth_fit_rad"], z[f"{k}.difference_rad"])


@dataclass(frozen=True)
class FleetEvaluation:
    """What ``sideslip evaluate --per-drive FILE`` did: the pooled result (the layout of
    ``evaluate``'s), a row per drive (:data:`DRIVE_COLUMNS`, failed drives included) and the
    files written."""

    result: SeededEvaluation
    drives: tuple[dict[str, Any], ...]
    table_path: Path | None
    json_path: Path | None

    @property
    def failed(self) -> tuple[dict[str, Any], ...]:
        """The rows of the drives that could not be scored."""
        return tuple(d for d in self.drives if d["status"] == "failed")

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` document: ``evaluate``'s, plus ``drives`` (the rows),
        ``drive_counts`` (scored, failed) and ``per_drive_table``."""
        return {**self.result.to_dict(), "drives": list(self.drives),
                "drive_counts": {"scored": len(self.drives) - len(self.failed),
                                 "failed": len(self.failed)},
                "per_drive_table": None if self.table_path is None else str(self.table_path)}


def _recordings(source: str, model: str | None, observer_name: str | None,
                vehicle: str | None, mapping: str | None) -> tuple[Observer, list[Recording]]:
    """The observer and the recordings of one drive, read and calibrated as ``evaluate``
    reads them."""
    recs = read_logs(source, mapping, vehicle)
    if model is not None:
        return load_trained(model, recs, vehicle, load=load_model)
    assert observer_name is not None
    return make_observer(observer_name, vehicle_for(recs, vehicle)), recs


def layout_drive(source: str, *, model: str | None, observer_name: str | None,
                 vehicle: str | None, mapping: str | None, split: SplitConfig) -> DriveLayout:
    """The first pass over one drive: read it (checked against ``model``) and take each
    recording's block maxima."""
    _, recs = _recordings(source, model, observer_name, vehicle, mapping)
    return DriveLayout(tuple(block_layout(r, split)[1] for r in recs))


def score_drive(source: str, block_parts: Sequence[np.ndarray], first_index: int,
                spill: str, *, model: str | None, observer_name: str | None,
                vehicle: str | None, mapping: str | None, config: ProtocolConfig,
                part: str) -> DriveScores:
    """The second pass over one drive: its recordings split with ``block_parts`` (the part of
    each block, per recording), estimated and scored on ``part``; ``first_index`` is the
    place of its first recording in the fleet; the scored samples and residuals are written
    to ``spill``."""
    obs, recs = _recordings(source, model, observer_name, vehicle, mapping)
    splits = split_assigned(recs, block_parts, config.split, source=source)
    monitored = Monitored.wrap(obs)
    scored: list[ScoredRecording] = []
    noise: list[NoiseResiduals] = []
    estimate_s = 0.0
    for k, (rec, rs) in enumerate(zip(recs, splits, strict=True)):
        t0 = time.perf_counter()
        est = monitored.estimate(rec)
        estimate_s += time.perf_counter() - t0
        scored.append(score_recording(monitored.name, rs, est, first_index + k, config=config,
                                      part=part))
        noise.append(noise_residuals(rec, config.min_speed_mps))
    alone = pool_scores(monitored.name, scored, config=config, part=part)
    row = {**_empty_row(source), "status": "scored", "n_recordings": len(recs),
           "n_samples": sum(len(r) for r in recs),
           **{k: v for k, v in alone.scenarios["overall"].to_dict().items() if k in DRIVE_COLUMNS},
           "mae_normal_mrad": alone.scenarios["normal"].to_dict()["mae_mrad"],
           "n_normal": alone.scenarios["normal"].n,
           "mae_dynamic_mrad": alone.scenarios["dynamic"].to_dict()["mae_mrad"],
           "n_dynamic": alone.scenarios["dynamic"].n,
           **{k: alone.counts[k] for k in ("n_low_speed_excluded", "n_guard",
                                            "n_flagged_invalid")},
           "noise_sigma_mrad": pooled_noise_floor(noise)["sigma_mrad"]}
    _spill(Path(spill), scored, noise)
    return DriveScores(spill, tuple((x.recording, x.segments, x.counts) for x in scored), row,
                       monitored.name, obs.vehicle, estimate_s, row["n_samples"])


def _empty_row(source: str, reason: str | None = None) -> dict[str, Any]:
    """A drive's row with no scores (``failed`` with ``reason``)."""
    row: dict[str, Any] = dict.fromkeys(DRIVE_COLUMNS)
    row.update(drive=output_name(Path(source)).removesuffix(".parquet"), source=source,
               status="failed", reason=reason)
    return row


def _table_format(table_path: str | Path | None) -> str | None:
    if table_path is None:
        return None
    fmt = TABLE_FORMATS.get(Path(table_path).suffix.lower())
    if fmt is None:
        raise ConfigError(f"--per-drive {table_path}: give a .csv or .parquet file")
    return fmt


def write_table(rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """The per-drive rows as CSV or Parquet (by the suffix of ``path``; missing values
    empty / null)."""
    import pyarrow as pa

    fmt = _table_format(path)
    table = pa.Table.from_pylist([{k: r[k] for k in DRIVE_COLUMNS} for r in rows])
    if fmt == "csv":
        import pyarrow.csv as pcsv

        pcsv.write_csv(table, path)
    else:
        import pyarrow.parquet as pq

        pq.write_table(table, path)
    return Path(path)


def evaluate_fleet(inputs: Sequence[str | Path], *, model: str | None = None,
                   observer_name: str | None = None, vehicle: str | None = None,
                   mapping: str | None = None, part: str = "test", split_by: str = "blocks",
                   block_s: float = 30.0, seed: int = 0,
                   min_speed_mps: float = MIN_SPEED_MPS,
                   table_path: str | Path | None = None, json_path: str | Path | None = None,
                   workers: int | None = None, scheduler: str | None = None,
                   work_dir: str | Path | None = None,
                   log: Log = quiet) -> FleetEvaluation:
    """Score a trained ``model`` on the drives of ``inputs`` (:func:`~.fleet.drive_paths`) on
    the test split it was trained with (``part="test"``) or on every sample (``"all"``), or a
    physics observer ``observer_name`` with its preset parameters on every sample; drive by
    drive on ``workers`` / ``scheduler`` (:class:`~.distributed.Engine`). The pooled result
    is what ``evaluate`` gives on the same recordings read together. Write the per-drive rows
    to ``table_path`` (.csv or .parquet) and the result to ``json_path`` where given. The
    drives' scored samples go to files in a fresh folder in ``work_dir`` (default: under the
    cache root; removed at the end) and are pooled from there, one drive at a time, so
    memory does not grow with the fleet; with ``scheduler`` it must be a folder the workers
    and this process share."""
    check_estimate_source(model, observer_name)
    check_cluster(workers, scheduler)
    _table_format(table_path)
    if part not in ("test", "all"):
        raise ConfigError(f"part must be 'test' or 'all', got {part!r}")
    drives = [d.resolve() for d in drive_paths(inputs)]
    if not drives:
        raise ConfigError(f"{', '.join(map(str, inputs))}: no drive to evaluate")
    twice = sorted({str(d) for d in drives if drives.count(d) > 1})
    if twice:
        raise ConfigError(f"{', '.join(twice[:5])}: given more than once (its samples would "
                          "count twice)")
    cfg = protocol_config(split_by, block_s, seed, min_speed_mps)
    trained_on = ""
    if model is not None:
        # a broken artifact fails here, once
        provenance = Provenance.of(load_model(model).training_info)
        provenance.check_scored(model, part, [*inputs, *drives])
        cfg = ProtocolConfig(split=provenance.split_or(cfg.split), min_speed_mps=min_speed_mps)
    else:
        assert observer_name is not None
        check_nothing_fitted(observer_name, observer_traits(observer_name).learned, part)
        if observer_traits(observer_name).learned:
            raise ConfigError(f"{observer_name} learns from data: train it (sideslip train) "
                              "and evaluate the fleet with --model MODEL")
        if part != "all":
            raise ConfigError(f"over a fleet, {observer_name} runs with its preset parameters "
                              "(nothing is fitted): score every sample (--split all)")
        trained_on = PRESET_PARAMETERS
    read_kw = {"model": None if model is None else str(Path(model).resolve()),
               "observer_name": observer_name, "vehicle": vehicle,
               "mapping": None if mapping is None else str(Path(mapping).resolve())}
    sources = [str(d) for d in drives]
    t_wall = time.perf_counter()

    spill_dir = (Path(work_dir) if work_dir is not None else cache_root() / "evaluate") / (
        f"evaluate-{uuid.uuid4().hex[:12]}")
    spill_dir.mkdir(parents=True, exist_ok=True)
    try:
        with Engine(workers, scheduler) as engine:
            scores, failed = _two_passes(engine, sources, read_kw, cfg, part, spill_dir, log)
        return _pooled(inputs, sources, scores, failed, cfg, part, trained_on, model,
                       observer_name, table_path, json_path, t_wall)
    finally:
        shutil.rmtree(spill_dir, ignore_errors=True)


def _pooled(inputs: Sequence[str | Path], sources: list[str], scores: dict[int, DriveScores],
            failed: dict[int, str], cfg: ProtocolConfig, part: str, trained_on: str,
            model: str | None, observer_name: str | None, table_path: str | Path | None,
            json_path: str | Path | None, t_wall: float) -> FleetEvaluation:
    """The pooled result and the table from the drives' scores (read back from their
    files)."""
    rows = tuple(scores[i].row if i in scores else _empty_row(sources[i], failed[i])
                 for i in range(len(sources)))
    if not scores:
        raise SideslipError(f"no drive could be scored ({len(failed)} failed): "
                            + "; ".join(f"{sources[i]}: {r}" for i, r in
                                        sorted(failed.items())[:3]))
    done = [scores[i] for i in sorted(scores)]
    # described once here, as the workers made it (the same for every drive)
    info = Monitored.wrap(load_model(model) if model is not None else
                          make_observer(str(observer_name), done[0].vehicle)).describe()
    estimate_s = sum(d.estimate_s for d in done)
    n_samples = sum(d.n_samples for d in done)
    timings = {"estimate_s": estimate_s,
               "estimate_samples_per_s": n_samples / estimate_s if estimate_s > 0
               else float("inf"),
               "wall_s": time.perf_counter() - t_wall}
    pooled = pool_scores(done[0].observer, SpilledScores(done), config=cfg, part=part,
                         data=", ".join(map(str, inputs)), timings=timings,
                         observer_info=info, trained_on=trained_on)
    pooled = replace(pooled, noise_floor=pooled_noise_floor(SpilledNoise(done)))
    trained_seed = info.get("config", {}).get("seed")  # None: not learned
    result = FleetEvaluation(
        SeededEvaluation(pooled.observer, None if trained_seed is None or model is None
                         else (int(trained_seed),), (pooled,)),
        rows, None if table_path is None else write_table(rows, table_path),
        None if json_path is None else Path(json_path))
    if json_path is not None:
        write_json(json_path, result.to_dict())
    return result


def _two_passes(engine: Engine, sources: list[str], read_kw: dict[str, Any],
                cfg: ProtocolConfig, part: str, spill_dir: Path, log: Log
                ) -> tuple[dict[int, DriveScores], dict[int, str]]:
    """Pass 1 (:func:`layout_drive`), the fleet's block assignment, pass 2
    (:func:`score_drive`) on ``engine``: the scores and the failures (reason) by drive index.
    With ``part="test"`` a drive that cannot be read stops the evaluation: the test split is
    assigned over every drive the model was trained with, and leaving one out would move
    blocks between the parts (training samples could be scored)."""
    failed: dict[int, str] = {}
    layouts: dict[int, DriveLayout] = {}
    for i, r in enumerate(engine.gather(layout_drive, [(s,) for s in sources], "layout",
                                        {**read_kw, "split": cfg.split})):
        if isinstance(r, BaseException):
            failed[i] = failure_reason(r)
            log(f"{sources[i]}: FAILED: {failed[i]}")
        else:
            layouts[i] = r
    if failed and part == "test":
        raise ReaderError(f"{len(failed)} drive(s) cannot be read, so the model's test split "
                          "(assigned over all its drives) cannot be rebuilt: "
                          + "; ".join(f"{sources[i]}: {r}" for i, r in sorted(failed.items())[:5])
                          + ". Fix them, or score other drives with --split all")
    order = sorted(layouts)
    parts = assign_blocks([b for i in order for b in layouts[i].block_max_ay_mps2], cfg.split)
    jobs: list[tuple[str, list[np.ndarray], int, str]] = []
    first = 0
    for i in order:
        n = len(layouts[i].block_max_ay_mps2)
        jobs.append((sources[i], parts[first:first + n], first,
                     str(spill_dir / f"{i:08d}.npz")))
        first += n
    scores: dict[int, DriveScores] = {}
    for j, r in enumerate(engine.gather(score_drive, jobs, "evaluate",
                                        {**read_kw, "config": cfg, "part": part})):
        if isinstance(r, BaseException):
            failed[order[j]] = failure_reason(r)
            log(f"{sources[order[j]]}: FAILED: {failed[order[j]]}")
        else:
            scores[order[j]] = r
    return scores, failed
