"""``sideslip evaluate``, ``train`` and ``tune``: the commands that fit observers.

Each parses its options (the shared ones from :mod:`.cli_options`), makes one library call
(:mod:`sideslip.commands`) and ends with a summary: what was read, what was fitted on how
many samples and why that many, where the files went.
"""

from __future__ import annotations

import glob
import os
from typing import Any

import click

from . import commands
from .cli_options import (
    cluster_options,
    command,
    echo_lines,
    exit_failed,
    inputs_option,
    json_option,
    mapping_option,
    min_speed_option,
    model_option,
    n_seeds_option,
    names_of,
    note,
    observer_option,
    set_option,
    settings_of,
    split_options,
    split_seed_option,
    summary,
    train_data_options,
    train_preset_option,
    vehicle_option,
    work_dir_option,
)
from .commands.common import write_json
from .errors import ConfigError
from .observers import observer_names
from .report.console import result_lines
from .signals.derived import MIN_SPEED_MPS
from .sim.dataset import DATASET_PRESETS
from .training.stream import BUFFER_ROWS

#: Old spellings of one release (old -> new).
_FIT_RENAMED: dict[str, str | tuple[str, ...]] = {"--preset": "--train-preset",
                                                   "--seed": "--split-seed"}


def fitted_rows(counts: dict[str, Any], n_fitted: int | None,
                n_fitted_validation: int | None) -> list[tuple[str, Any]]:
    """Summary rows of a training: the split's sample counts, then how many of them the
    observer fitted on, and why the two differ."""
    rows: list[tuple[str, Any]] = [
        ("split", f"{counts.get('train', 0)} train, {counts.get('validation', 0)} validation, "
                  f"{counts.get('test', 0)} test samples ({counts.get('guard', 0)} in guard "
                  "bands, unused)")]
    if n_fitted is not None:
        fewer = n_fitted < counts.get("train", 0) or (
            n_fitted_validation is not None and n_fitted_validation < counts.get("validation", 0))
        rows.append(("fitted on", f"{n_fitted} of the {counts.get('train', 0)} train samples"
                     + ("" if n_fitted_validation is None else
                        f", validated on {n_fitted_validation} of the "
                        f"{counts.get('validation', 0)}")))
        if fewer:
            rows.append(("why fewer", "only samples with a usable reference are fitted: finite "
                                      f"beta_ref_rad at a speed ≥ {MIN_SPEED_MPS:g} m/s"))
    return rows


# ---------------------------------------------------------------------------------- evaluate
@command(renamed={**_FIT_RENAMED, "--seeds": "--n-seeds"})
@click.argument("paths", nargs=-1, required=True, metavar="PATH...")
@observer_option(what="fitted on the train split and scored")
@model_option()
@vehicle_option
@mapping_option
@click.option("--split", "part", type=click.Choice(["test", "all"]), default="test",
              show_default=True, help="Score the test split, or every sample (nothing is "
                                      "fitted: preset parameters; refused for learned "
                                      "observers).")
@split_options
@min_speed_option
@train_preset_option
@json_option
@train_data_options
@inputs_option
@click.option("--labels", "labels_s", type=click.FloatRange(min=0, min_open=True),
              default=None, metavar="SECONDS",
              help="With --train: fit on the first SECONDS (s) of labelled driving there "
                   "only (the drives in order, each from its start), as with a borrowed "
                   "reference sensor.")
@n_seeds_option(1)
@set_option
@click.option("--per-drive", "per_drive", type=click.Path(), default=None, metavar="FILE",
              help="Evaluate drive by drive (each log of a folder, each PATH, a glob such as "
                   "'logs/*.mf4'; a --model, or a physics --observer with --split all) and "
                   "write each drive's scores to FILE (.csv or .parquet).")
@cluster_options("the drives are scored")
@work_dir_option("drive by drive, each drive's scored samples are written")
def evaluate(paths: tuple[str, ...], observer_name: str | None, model: str | None,
             vehicle: str | None, mapping: str | None, part: str, split_by: str,
             block_s: float, split_seed: int, min_speed: float, preset: str,
             json_path: str | None, train_path: str | None, train_mapping: str | None,
             inputs: str | None, labels_s: float | None, n_seeds: int,
             settings: tuple[str, ...], per_drive: str | None, workers: int | None,
             scheduler: str | None, work_dir: str | None) -> None:
    """Score an observer on a log with the evaluation protocol: MAE, RMSE, P95 and max error
    overall/normal/dynamic, and the coverage and NLL of its σ. Several PATHs, a glob,
    --per-drive, --workers or --scheduler: drive by drive, pooled."""
    pattern = not os.path.exists(paths[0]) and glob.has_magic(paths[0])
    if len(paths) > 1 or pattern or per_drive is not None or workers is not None \
            or scheduler is not None or work_dir is not None:
        if train_path is not None or inputs is not None or n_seeds != 1 or labels_s \
                or settings:
            raise ConfigError("drive by drive (several PATHs, --per-drive, --workers, "
                              "--scheduler), a trained --model or a physics --observer is "
                              "scored: --train, --inputs, --n-seeds and --set fit one here")
        fleet = commands.evaluate_fleet(paths, model=model, observer_name=observer_name,
                                        vehicle=vehicle, mapping=mapping, part=part,
                                        split_by=split_by, block_s=block_s, seed=split_seed,
                                        min_speed_mps=min_speed, table_path=per_drive,
                                        json_path=json_path, workers=workers,
                                        scheduler=scheduler, work_dir=work_dir, log=note)
        echo_lines(result_lines(fleet.result.to_dict()))
        summary([("read", f"{len(fleet.drives)} drive(s) of {', '.join(paths)}"),
                 ("scored", f"{len(fleet.drives) - len(fleet.failed)} drive(s), "
                            f"{len(fleet.failed)} failed"),
                 *([("per-drive scores", str(fleet.table_path))] if fleet.table_path else []),
                 *([("results (JSON)", json_path)] if json_path else [])])
        if fleet.failed:
            exit_failed([f"failed: {d['source']}: {d['reason']}" for d in fleet.failed])
        return
    path = paths[0]
    if not os.path.exists(path):
        raise click.BadParameter(f"Path {path!r} does not exist.", param_hint="'PATH...'")
    res = commands.evaluate(path, observer_name=observer_name, model=model, vehicle=vehicle,
                            mapping=mapping, part=part, split_by=split_by, block_s=block_s,
                            seed=split_seed, min_speed_mps=min_speed, preset=preset,
                            json_path=json_path, train_path=train_path,
                            train_mapping=train_mapping, inputs=names_of(inputs),
                            n_seeds=n_seeds, labels_s=labels_s,
                            settings=settings_of(settings), log=note)
    d = res.to_dict()
    echo_lines(result_lines(d))
    c = d["counts"]
    rows: list[tuple[str, Any]] = [("read", str(path))]
    info = d.get("observer_info") or {}
    where = (f"all of {train_path}" if d.get("trained_on")
             else f"the train part of the split (split seed {split_seed})")
    if d["part"] == "all" and not d.get("trained_on"):
        rows.append(("fitted", "nothing: preset parameters"))
    elif info.get("n_train_samples") is not None:
        rows.append(("fitted", f"on {where}: its {info['n_train_samples']} samples with a "
                               f"usable reference (finite beta_ref_rad, speed ≥ "
                               f"{MIN_SPEED_MPS:g} m/s)"))
    else:
        rows.append(("fitted", f"on {where}"))
    rows.append(("scored", f"{c['n_scored']} samples of the {d['part']} part (of "
                           f"{c['n_part']}: {c['n_low_speed_excluded']} below "
                           f"{min_speed:g} m/s left out)"))
    if json_path:
        rows.append(("results (JSON)", json_path))
    summary(rows)


# ---------------------------------------------------------------------------------- train
@command(renamed=_FIT_RENAMED)
@click.argument("paths", nargs=-1, required=True, metavar="LOGS...")
@observer_option(required=True, what="the one to train")
@click.option("--out", "out_path", required=True, type=click.Path(), metavar="FILE.sideslip",
              help="The command's output: here the model artifact to write.")
@vehicle_option
@mapping_option
@train_preset_option
@split_options
@inputs_option
@click.option("--train-seed", type=int, default=None,
              help="Training seed of a learned observer (weights, batch order; default: its "
                   "preset's, 0).")
@set_option
@json_option
@click.option("--labelled-every", type=click.IntRange(min=1), default=None, metavar="N",
              help="Train on the training blocks of every N-th recording only (the N-th, "
                   "2N-th, …: a 1/N share of the labelled runs); the test split is unchanged.")
@click.option("--pretrain", default=None, metavar="sim|MODEL",
              help="sim: pre-train on the simulated twin of the car (its vehicle's parameters, "
                   "the channels of this log), then fine-tune on the train split; or a model "
                   "pre-trained so (the *.pretrained.sideslip a run wrote) to fine-tune from. "
                   f"{', '.join(observer_names(warm_start=True))}; with --no-finetune "
                   "also a physics observer that is fitted (its tuning on the twin, without "
                   "labels).")
@click.option("--finetune/--no-finetune", default=True, show_default=True,
              help="With --pretrain sim: fine-tune on the log's labelled train split, or keep "
                   "the model trained on the twin alone (no reference sample of the car used; "
                   "automatic where the log has no beta_ref_rad).")
@click.option("--twin-preset", type=click.Choice(list(DATASET_PRESETS)), default="paper",
              show_default=True,
              help="Data-set preset of the simulated twin for --pretrain sim (paper: 1.03 M "
                   "samples), per car.")
@click.option("--twin-cars", type=click.IntRange(min=1), default=1, show_default=True,
              help="Cars of the twin for --pretrain sim: 1 the car of the vehicle file; N > 1 "
                   "adds N − 1 randomised ones (mass, inertia, CoG, tyres, steering "
                   "compliance, roll), so that what is learned holds across them.")
@click.option("--stream", is_flag=True, default=False,
              help="Train on more data than memory: the drives are read one at a time (on "
                   "Dask with --workers/--scheduler), their training samples streamed from "
                   f"Parquet through a shuffle buffer ({', '.join(observer_names(streamable=True))}"
                   "). Implied by several LOGS, --workers or --scheduler.")
@cluster_options("with --stream, the drives are read")
@click.option("--buffer-rows", type=click.IntRange(min=1), default=BUFFER_ROWS,
              show_default=True, help="With --stream: rows of the shuffle buffer (memory "
                                      "≈ 100 bytes per row).")
@work_dir_option("with --stream, the training rows are written")
def train(paths: tuple[str, ...], observer_name: str, out_path: str, vehicle: str | None,
          mapping: str | None, preset: str, split_by: str, block_s: float, split_seed: int,
          inputs: str | None, train_seed: int | None, settings: tuple[str, ...],
          json_path: str | None, labelled_every: int | None, pretrain: str | None,
          finetune: bool, twin_preset: str, twin_cars: int, stream: bool,
          workers: int | None, scheduler: str | None, buffer_rows: int,
          work_dir: str | None) -> None:
    """Fit an observer on the train split of LOGS (a log or folder; several, a glob or
    --stream: a fleet, read drive by drive) and write a model artifact."""
    if stream or workers is not None or scheduler is not None or len(paths) > 1:
        if labelled_every is not None or pretrain is not None or settings:
            raise ConfigError("--labelled-every, --pretrain and --set train in memory: drop "
                              "--stream, --workers, --scheduler (and give one log)")
        done = commands.train_fleet(paths, observer_name=observer_name, out_path=out_path,
                                    vehicle=vehicle, mapping=mapping, preset=preset,
                                    split_by=split_by, block_s=block_s, seed=split_seed,
                                    inputs_channels=names_of(inputs), train_seed=train_seed,
                                    workers=workers, scheduler=scheduler, work_dir=work_dir,
                                    buffer_rows=buffer_rows, log=note)
    else:
        done = commands.train(paths[0], observer_name=observer_name, out_path=out_path,
                              vehicle=vehicle, mapping=mapping, preset=preset,
                              split_by=split_by, block_s=block_s, seed=split_seed,
                              inputs=names_of(inputs), train_seed=train_seed,
                              labelled_every=labelled_every,
                              pretrain=pretrain, finetune=finetune,
                              twin_preset=twin_preset, twin_cars=twin_cars,
                              settings=settings_of(settings), log=note)
    desc = done.description or {}
    if json_path:
        write_json(json_path, {"observer": observer_name, "model": str(done.path),
                               "counts": done.counts, "inputs": list(done.inputs),
                               "fit_s": done.fit_s, "description": desc})
    summary([("read", ", ".join(paths)),
             ("trained", f"{observer_name} in {done.fit_s:.1f} s"),
             *([("inputs", ", ".join(done.inputs))] if done.inputs else []),
             *fitted_rows(done.counts, desc.get("n_train"), desc.get("n_validation")),
             ("wrote", [str(done.path), *map(str, done.also_wrote)]),
             *([("settings (JSON)", json_path)] if json_path else [])])


# ---------------------------------------------------------------------------------- tune
@command(renamed=_FIT_RENAMED)
@click.argument("path", type=click.Path(exists=True))
@observer_option(default="hybrid-mlp", learned=True, what="a learned one, whose layer sizes "
                                                           "are searched")
@click.option("--grid", "grid_spec", default=None, metavar="KEY=V1,V2;KEY2=…",
              help="e.g. 'stage1=16-32-64-128,32-64-128;stage2=32-16,64-32' "
                   "(default: the observer's grid: for the MLPs the layer sizes around the "
                   "paper's choice, the GRU's hidden size, the TCN's width and dilations).")
@vehicle_option
@mapping_option
@train_preset_option
@click.option("--backend", type=click.Choice(["sequential", "optuna"]), default="sequential",
              show_default=True,
              help="sequential: every grid point in turn, in this process; optuna: an optuna "
                   "study (with --storage: shared by several machines).")
@click.option("--storage", help="optuna RDB storage URL shared by several machines "
                                "(e.g. postgresql://… or sqlite:///study.db).")
@click.option("--study-name", help="optuna study name (the same on every machine).")
@click.option("--n-trials", type=click.IntRange(min=1),
              help="At most this many grid points (in this process; default: all).")
@split_seed_option
@json_option
def tune(path: str, observer_name: str, grid_spec: str | None, vehicle: str | None,
         mapping: str | None, preset: str, backend: str, storage: str | None,
         study_name: str | None, n_trials: int | None, split_seed: int,
         json_path: str | None) -> None:
    """Grid search over layer sizes, selected on the validation part of the training split
    (the test split is not used)."""
    res = commands.tune(path, observer_name=observer_name, grid_spec=grid_spec,
                        vehicle=vehicle, mapping=mapping, preset=preset, backend=backend,
                        storage=storage, study_name=study_name, n_trials=n_trials,
                        seed=split_seed, json_path=json_path, log=note)
    best = res.to_dict()["best_params"]
    summary([("read", path),
             ("searched", f"{len(res.trials)} grid point(s) of {observer_name}"),
             ("best", ", ".join(f"{k}={v}" for k, v in best.items())),
             ("validation MAE", f"{res.best_val_mae_mrad:.3f} mrad (the test split was not "
                                "used)"),
             *([("trials (JSON)", json_path)] if json_path else [])])
