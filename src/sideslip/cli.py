"""The ``sideslip`` command line: parse -> configuration -> one library call per subcommand.

Errors print one line and exit with status 2; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import glob
import json
import os
import sys
from collections.abc import Callable
from typing import Any

import click

from . import commands
from .cli_live import live_command
from .errors import ConfigError, SideslipError
from .evaluation.seeds import BENCHMARK_SEEDS
from .observers import observer_names, training_presets
from .report.console import benchmark_lines, result_lines
from .signals.derived import MIN_SPEED_MPS
from .sim.dataset import DATASET_PRESETS
from .training.stream import BUFFER_ROWS


class _Ctx:
    debug = False


class SideslipGroup(click.Group):
    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except SideslipError as e:
            if _Ctx.debug:
                raise
            click.echo(f"error: {e}", err=True)
            ctx.exit(2)
        except BrokenPipeError:  # output piped into `head` etc.: stop quietly
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            ctx.exit(0)
        except (OSError, MemoryError) as e:
            if _Ctx.debug:
                raise
            click.echo(f"error: {type(e).__name__}: {e}", err=True)
            ctx.exit(2)


@click.group(cls=SideslipGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--debug", is_flag=True, help="Show tracebacks on errors.")
@click.version_option(package_name="sideslip")
def main(debug: bool) -> None:
    """Side-slip angle estimation: kinematic, EKF and hybrid learned observers."""
    _Ctx.debug = debug


def _cluster_options(what: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """``--workers`` and ``--scheduler`` of a fleet command; ``what`` runs there."""
    def add(f: Callable[..., Any]) -> Callable[..., Any]:
        f = click.option("--scheduler", default=None, metavar="tcp://HOST:PORT",
                         help=f"{what} on a running Dask cluster (dask scheduler / dask "
                              "worker; the paths must be the same on its workers).")(f)
        return click.option("--workers", type=click.IntRange(min=1), default=None,
                            help=f"{what} on a local Dask cluster of N processes.")(f)
    return add


def _echo(lines: list[str]) -> None:
    for line in lines:
        click.echo(line)


def _to_stderr(message: str) -> None:
    click.echo(message, err=True)


_MAPPING_HELP = "Mapping TOML for CSV/Parquet/MAT/MDF4, CAN logs (with a DBC) and ROS 2 bags."
_INPUTS_HELP = ("Comma-separated input channels of learned observers, e.g. "
                "ay_mps2,yaw_rate_radps,speed_mps,steer_angle_rad (default: the paper's set "
                "where the log has it).")
_TRAIN_HELP = ("Fit on all of this log or folder (its validation part carved from it) and "
               "score all of the data instead of its test split.")


_SET_HELP = ("KEY=VALUE: a constructor keyword of the observer on top of its preset "
             "(repeatable; VALUE as JSON, else a string), e.g. --set physics_core=ekf-dbm "
             "--set correction_gain=0.5; an unknown KEY is refused with the known ones.")


def _settings(pairs: tuple[str, ...]) -> dict[str, Any]:
    """``--set KEY=VALUE`` pairs as constructor keywords (VALUE parsed as JSON, else kept as
    the string)."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, eq, value = pair.partition("=")
        if not eq or not key.strip():
            raise click.BadParameter(f"{pair!r} is not KEY=VALUE", param_hint="'--set'")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def _names(spec: str | None) -> list[str] | None:
    """``"a, b,c"`` -> ``["a", "b", "c"]``; None stays None."""
    return None if spec is None else [n.strip() for n in spec.split(",") if n.strip()]
#: Training presets of the learned observers.
_PRESETS = click.Choice(training_presets())
#: Presets of the simulated data set (and of the benchmark's training).
_DATA_PRESETS = click.Choice(list(DATASET_PRESETS))


# ---------------------------------------------------------------------------------- info
@main.command()
@click.argument("path", type=click.Path(exists=True))
@click.option("--mapping", type=click.Path(exists=True), help=_MAPPING_HELP)
def info(path: str, mapping: str | None) -> None:
    """Summarise a log or folder of logs: duration, rates, channels, speed, |ay|, β ranges."""
    for line in commands.data_summary(path, mapping):
        click.echo(line)


# ---------------------------------------------------------------------------------- evaluate
@main.command()
@click.argument("paths", nargs=-1, required=True, metavar="PATH...")
@click.option("--observer", "observer_name", help="Observer to fit on the train split and score.")
@click.option("--model", type=click.Path(exists=True), help="A trained model artifact.")
@click.option("--vehicle", help="Vehicle preset name or TOML file (default: from the log).")
@click.option("--mapping", type=click.Path(exists=True), help=_MAPPING_HELP)
@click.option("--split", "part", type=click.Choice(["test", "all"]), default="test",
              show_default=True, help="Score the test split, or every sample (nothing is "
                                      "fitted: preset parameters; refused for learned "
                                      "observers).")
@click.option("--split-by", type=click.Choice(["blocks", "files"]), default="blocks",
              show_default=True)
@click.option("--block-s", type=float, default=30.0, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True, help="Split seed.")
@click.option("--min-speed", type=float, default=MIN_SPEED_MPS, show_default=True, help="m/s")
@click.option("--preset", type=_PRESETS, default="paper", show_default=True,
              help="Training preset of learned observers.")
@click.option("--json", "json_path", type=click.Path(), help="Write the results as JSON.")
@click.option("--train", "train_path", type=click.Path(exists=True), help=_TRAIN_HELP)
@click.option("--train-mapping", type=click.Path(exists=True),
              help="Mapping TOML for --train (default: --mapping).")
@click.option("--inputs", "inputs", help=_INPUTS_HELP)
@click.option("--labels", "labels_s", type=float, default=None, metavar="SECONDS",
              help="With --train: fit on the first SECONDS of labelled driving there only "
                   "(the drives in order, each from its start), as with a borrowed reference "
                   "sensor.")
@click.option("--seeds", "n_seeds", type=click.IntRange(min=1), default=1, show_default=True,
              help="Train a learned observer with the seeds 0..N-1 and report the median "
                   "and range over them (--observer only; physics observers run once).")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE", help=_SET_HELP)
@click.option("--per-drive", "per_drive", type=click.Path(), default=None,
              help="Evaluate drive by drive (each log of a folder, each PATH, a glob such as "
                   "'logs/*.mf4'; a --model, or a physics --observer with --split all) and "
                   "write each drive's scores to FILE (.csv or .parquet); the pooled scores "
                   "are those of all the drives evaluated at once.")
@_cluster_options("Drive by drive")
@click.option("--work-dir", type=click.Path(), default=None,
              help="Drive by drive: where each drive's scored samples are written, in a "
                   "fresh folder removed at the end (default: under the cache; with "
                   "--scheduler a folder the workers share).")
def evaluate(paths: tuple[str, ...], observer_name: str | None, model: str | None,
             vehicle: str | None, mapping: str | None, part: str, split_by: str,
             block_s: float, seed: int, min_speed: float, preset: str, json_path: str | None,
             train_path: str | None, train_mapping: str | None, inputs: str | None,
             labels_s: float | None, n_seeds: int, settings: tuple[str, ...],
             per_drive: str | None, workers: int | None,
             scheduler: str | None, work_dir: str | None) -> None:
    """Score an observer on a log with the evaluation protocol: MAE, RMSE, P95 and max error
    overall/normal/dynamic, and the coverage and NLL of its σ. Several PATHs, a glob, --per-drive,
    --workers or --scheduler: drive by drive, pooled."""
    pattern = not os.path.exists(paths[0]) and glob.has_magic(paths[0])
    if len(paths) > 1 or pattern or per_drive is not None or workers is not None \
            or scheduler is not None or work_dir is not None:
        if train_path is not None or inputs is not None or n_seeds != 1 or labels_s \
                or settings:
            raise ConfigError("drive by drive (several PATHs, --per-drive, --workers, "
                              "--scheduler), a trained --model or a physics --observer is "
                              "scored: --train, --inputs, --seeds and --set fit one here")
        fleet = commands.evaluate_fleet(paths, model=model, observer_name=observer_name,
                                        vehicle=vehicle, mapping=mapping, part=part,
                                        split_by=split_by, block_s=block_s, seed=seed,
                                        min_speed_mps=min_speed, table_path=per_drive,
                                        json_path=json_path, workers=workers,
                                        scheduler=scheduler, work_dir=work_dir,
                                        log=_to_stderr)
        _echo(result_lines(fleet.result.to_dict()))
        click.echo(f"{len(fleet.drives) - len(fleet.failed)} drive(s) scored, "
                   f"{len(fleet.failed)} failed"
                   + (f"; per-drive scores in {fleet.table_path}" if fleet.table_path else ""))
        if json_path:
            click.echo(f"wrote {json_path}")
        for d in fleet.failed:
            click.echo(f"failed: {d['source']}: {d['reason']}", err=True)
        if fleet.failed:
            sys.exit(1)
        return
    path = paths[0]
    if not os.path.exists(path):
        raise click.BadParameter(f"Path {path!r} does not exist.", param_hint="'PATH...'")
    res = commands.evaluate(path, observer_name=observer_name, model=model, vehicle=vehicle,
                            mapping=mapping, part=part, split_by=split_by, block_s=block_s,
                            seed=seed, min_speed_mps=min_speed, preset=preset,
                            json_path=json_path, train_path=train_path,
                            train_mapping=train_mapping, inputs=_names(inputs),
                            n_seeds=n_seeds, labels_s=labels_s,
                            settings=_settings(settings), log=_to_stderr)
    _echo(result_lines(res.to_dict()))
    if json_path:
        click.echo(f"wrote {json_path}")


# ---------------------------------------------------------------------------------- train
@main.command()
@click.argument("paths", nargs=-1, required=True, metavar="LOGS...")
@click.option("--observer", "observer_name", required=True, type=click.Choice(observer_names()))
@click.option("--out", "out_path", required=True, type=click.Path(), help="Model artifact to write.")
@click.option("--vehicle", help="Vehicle preset name or TOML file (default: from the log).")
@click.option("--mapping", type=click.Path(exists=True), help=_MAPPING_HELP)
@click.option("--preset", type=_PRESETS, default="paper", show_default=True,
              help="Training preset of learned observers.")
@click.option("--split-by", type=click.Choice(["blocks", "files"]), default="blocks",
              show_default=True)
@click.option("--block-s", type=float, default=30.0, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True, help="Split seed.")
@click.option("--inputs", "inputs", help=_INPUTS_HELP)
@click.option("--train-seed", type=int, default=None,
              help="Training seed of a learned observer (default: its preset's, 0).")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE", help=_SET_HELP)
@click.option("--labelled-every", type=click.IntRange(min=1), default=None,
              help="Train on the training blocks of every N-th recording only (the N-th, "
                   "2N-th, …: a 1/N share of the labelled runs); the test split is unchanged.")
@click.option("--pretrain", default=None, metavar="sim|MODEL",
              help="sim: pre-train on the simulated twin of the car (its vehicle's parameters, "
                   "the channels of this log), then fine-tune on the train split; or a model "
                   "pre-trained so (the *.pretrained.sideslip a run wrote) to fine-tune from. "
                   "hybrid-tcn; ekf-dbm with --no-finetune (its tuning on the twin: an EKF "
                   "without labels).")
@click.option("--finetune/--no-finetune", default=True, show_default=True,
              help="With --pretrain sim: fine-tune on the log's labelled train split, or keep "
                   "the model trained on the twin alone (no reference sample of the car used; "
                   "automatic where the log has no beta_ref_rad).")
@click.option("--twin-preset", type=_DATA_PRESETS, default="paper", show_default=True,
              help="Size of the simulated twin for --pretrain sim (paper: 1.03 M samples), "
                   "per car.")
@click.option("--twin-cars", type=click.IntRange(min=1), default=1, show_default=True,
              help="Cars of the twin for --pretrain sim: 1 the car of the vehicle file; N > 1 "
                   "adds N − 1 randomised ones (mass, inertia, CoG, tyres, steering "
                   "compliance, roll: what the vehicle file cannot say), so that what is "
                   "learned holds across them. E.g. --twin-cars 6 --twin-preset quick.")
@click.option("--stream", is_flag=True, default=False,
              help="Train on more data than memory: the drives are read one at a time (on "
                   "Dask with --workers/--scheduler), their training samples streamed from "
                   "Parquet through a shuffle buffer (hybrid-mlp, hybrid-mlp-stage1, "
                   "hybrid-gru). Implied "
                   "by several LOGS, --workers or --scheduler.")
@_cluster_options("With --stream: read the drives")
@click.option("--buffer-rows", type=click.IntRange(min=1), default=BUFFER_ROWS,
              show_default=True, help="With --stream: rows of the shuffle buffer (memory "
                                      "≈ 100 bytes per row).")
@click.option("--work-dir", type=click.Path(), default=None,
              help="With --stream: where the training rows are written, in a fresh folder "
                   "removed at the end (default: under the cache).")
def train(paths: tuple[str, ...], observer_name: str, out_path: str, vehicle: str | None,
          mapping: str | None, preset: str, split_by: str, block_s: float, seed: int,
          inputs: str | None, train_seed: int | None, settings: tuple[str, ...],
          labelled_every: int | None, pretrain: str | None, finetune: bool, twin_preset: str, twin_cars: int,
          stream: bool,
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
                                    split_by=split_by, block_s=block_s, seed=seed,
                                    inputs_channels=_names(inputs), train_seed=train_seed,
                                    workers=workers, scheduler=scheduler, work_dir=work_dir,
                                    buffer_rows=buffer_rows, log=_to_stderr)
    else:
        done = commands.train(paths[0], observer_name=observer_name, out_path=out_path,
                              vehicle=vehicle, mapping=mapping, preset=preset,
                              split_by=split_by, block_s=block_s, seed=seed,
                              inputs=_names(inputs), train_seed=train_seed,
                              labelled_every=labelled_every,
                              pretrain=pretrain, finetune=finetune,
                              twin_preset=twin_preset, twin_cars=twin_cars,
                              settings=_settings(settings), log=_to_stderr)
    click.echo(f"trained in {done.fit_s:.1f} s; wrote {done.path}"
               + "".join(f" and {p}" for p in done.also_wrote))
    if done.inputs:
        click.echo("inputs: " + ", ".join(done.inputs))
    if done.description:
        click.echo("observer: " + json.dumps(done.description, default=float))


# ---------------------------------------------------------------------------------- estimate
@main.command()
@click.argument("paths", nargs=-1, required=True, metavar="LOGS...")
@click.option("--model", type=click.Path(exists=True), help="A trained model artifact.")
@click.option("--observer", "observer_name", help="A physics observer with preset parameters "
                                                  "(kinematic, ekf-dbm) instead of --model.")
@click.option("--vehicle", help="Vehicle preset or TOML (with --observer; default: from the log).")
@click.option("--mapping", type=click.Path(exists=True), help=_MAPPING_HELP)
@click.option("--out", "out_path", required=True, type=click.Path(),
              help="Output file, .parquet or .csv, or .mcap (a ROS 2 topic /sideslip/estimate "
                   "at the drive's time stamps); or a folder (DIR/, an existing folder, or "
                   "several LOGS): one DIR/<drive>.parquet per drive and DIR/summary.json.")
@click.option("--resume/--overwrite", default=True, show_default=True,
              help="Folder output: skip the drives whose file exists, or redo them.")
@_cluster_options("Folder output: the drives")
def estimate(paths: tuple[str, ...], model: str | None, observer_name: str | None,
             vehicle: str | None, mapping: str | None, out_path: str, resume: bool,
             workers: int | None, scheduler: str | None) -> None:
    """Run an observer over logs (no reference needed) and write β̂, σ and validity: into
    one file, or one file per drive (a folder, or a glob such as 'logs/*.mf4')."""
    if commands.is_fleet_output(out_path, len(paths)):
        fleet = commands.estimate_fleet(paths, out_dir=out_path, model=model,
                               observer_name=observer_name, vehicle=vehicle, mapping=mapping,
                               resume=resume, workers=workers, scheduler=scheduler,
                               log=_to_stderr)
        failed = fleet.count("failed")
        click.echo(f"wrote {fleet.count('done')} drive(s), skipped {fleet.count('skipped')} "
                   f"done before, {failed} failed; {fleet.n_samples} samples in "
                   f"{fleet.out_dir}/; summary {fleet.summary_path}")
        if failed:
            for d in fleet.drives:
                if d.status == "failed":
                    click.echo(f"failed: {d.source}: {d.reason}", err=True)
            sys.exit(1)
        return
    if workers is not None or scheduler is not None:
        raise ConfigError("--workers and --scheduler spread the drives of a fleet: give "
                            "--out DIR/ (one file per drive)")
    done = commands.estimate(paths[0], out_path=out_path, model=model,
                             observer_name=observer_name, vehicle=vehicle, mapping=mapping)
    click.echo(f"wrote {done.path}: {done.n_samples} samples from {done.n_recordings} "
               f"recording(s), {done.n_flagged_invalid} flagged invalid")


# ---------------------------------------------------------------------------------- identify
@main.command()
@click.argument("path", type=click.Path(exists=True))
@click.option("--mapping", type=click.Path(exists=True), help=_MAPPING_HELP)
@click.option("--vehicle", help="Vehicle preset or TOML to start from: mass and geometry are "
                                "taken from it (default: from the log).")
@click.option("--out", "out_path", required=True, type=click.Path(),
              help="Vehicle TOML to write.")
def identify(path: str, mapping: str | None, vehicle: str | None, out_path: str) -> None:
    """Identify the car from a log without a reference sensor (steering zero offset,
    cornering stiffnesses, wheel-speed scale) and write a vehicle TOML."""
    done = commands.identify(path, out_path=out_path, mapping=mapping, vehicle=vehicle)
    for line in done.lines:
        click.echo(line)
    click.echo(f"wrote {done.path}")


# ---------------------------------------------------------------------------------- tune
@main.command()
@click.argument("path", type=click.Path(exists=True))
@click.option("--observer", "observer_name", default="hybrid-mlp", show_default=True,
              type=click.Choice(observer_names(learned=True)))
@click.option("--grid", "grid_spec", default=None,
              help="KEY=V1,V2;KEY2=… e.g. 'stage1=16-32-64-128,32-64-128;stage2=32-16,64-32' "
                   "(default: the observer's grid: for the MLPs the layer sizes around the "
                   "paper's choice, the GRU's hidden size, the TCN's width and dilations).")
@click.option("--vehicle", help="Vehicle preset name or TOML file (default: from the log).")
@click.option("--mapping", type=click.Path(exists=True), help=_MAPPING_HELP)
@click.option("--preset", type=_PRESETS, default="paper", show_default=True)
@click.option("--backend", type=click.Choice(["sequential", "optuna"]), default="sequential",
              show_default=True)
@click.option("--storage", help="optuna RDB storage URL shared by several machines "
                                "(e.g. postgresql://… or sqlite:///study.db).")
@click.option("--study-name", help="optuna study name (the same on every machine).")
@click.option("--n-trials", type=int, help="At most this many grid points (in this process).")
@click.option("--seed", type=int, default=0, show_default=True, help="Split seed.")
@click.option("--json", "json_path", type=click.Path(), help="Write all trials as JSON.")
def tune(path: str, observer_name: str, grid_spec: str | None, vehicle: str | None,
         mapping: str | None, preset: str, backend: str, storage: str | None,
         study_name: str | None, n_trials: int | None, seed: int, json_path: str | None) -> None:
    """Grid search over layer sizes, selected on the validation part of the training split."""
    res = commands.tune(path, observer_name=observer_name, grid_spec=grid_spec,
                        vehicle=vehicle, mapping=mapping, preset=preset, backend=backend,
                        storage=storage, study_name=study_name, n_trials=n_trials, seed=seed,
                        json_path=json_path, log=click.echo)
    click.echo(f"best {json.dumps(res.to_dict()['best_params'])}: validation MAE "
               f"{res.best_val_mae_mrad:.3f} mrad over {len(res.trials)} trial(s) "
               "(the test split was not used)")
    if json_path:
        click.echo(f"wrote {json_path}")


# ---------------------------------------------------------------------------------- export
@main.command()
@click.option("--model", required=True, type=click.Path(exists=True), help="A trained artifact.")
@click.option("--format", "fmt", type=click.Choice(["onnx"]), default="onnx", show_default=True)
@click.option("--out", "out_path", required=True, type=click.Path(), help="Output .onnx file.")
@click.option("--dtype", type=click.Choice(["float32", "float64"]), default=None,
              help="Arithmetic of the graph (float64 reproduces the observer to ~1e-16 rad, "
              "float32 to ~1e-8 rad and is faster; see bench_latency.py). Default: float32, "
              "float64 for the hybrid TCN (its filter's σ needs it).")
@click.option("--validity/--no-validity", default=True, show_default=True,
              help="Also output the observer's envelope validity flag (a little slower).")
@click.option("--sigma/--no-sigma", default=True, show_default=True,
              help="Also output the calibrated σ of β̂ (sigma_rad), where the model has one.")
@click.option("--sequence", is_flag=True,
              help="GRU only: a sequence graph (rows are time steps) for fast batch runs.")
@click.option("--opset", type=click.IntRange(17, 21), default=17, show_default=True)
def export(model: str, fmt: str, out_path: str, dtype: str | None, validity: bool, sigma: bool,
           sequence: bool, opset: int) -> None:
    """Export a trained learned observer: raw SI measurements in, β̂ (with validity and σ)
    out, with β_kin and the standardisation inside the graph; names, units and statistics in
    its metadata."""
    p = commands.export(model, out_path, dtype=dtype, validity=validity,
                        sigma="auto" if sigma else False, sequence=sequence, opset=opset)
    click.echo(f"wrote {p} ({fmt}, {dtype or 'default dtype'}, opset {opset}); raw SI "
               "measurements in, beta_rad"
               f"{' and valid' if validity else ''}{' and sigma_rad' if sigma else ''} out "
               "(see its metadata)")


# ---------------------------------------------------------------------------------- simulate
@main.command()
@click.option("--preset", type=_DATA_PRESETS, default="paper", show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--out", "out_dir", type=click.Path(), default="data/simulated", show_default=True)
@click.option("--repeat", type=click.IntRange(min=1), default=1, show_default=True,
              help="Write K data sets (seeds SEED … SEED+K−1) into one folder: a K× fleet.")
def simulate(preset: str, seed: int, out_dir: str, repeat: int) -> None:
    """Build the simulated twin of the paper's data set and write it as canonical Parquet."""
    done = commands.simulate(preset, seed, out_dir, repeat=repeat, log=click.echo)
    click.echo(f"wrote {done.n_recordings} recordings, {done.n_samples} samples "
               f"({done.duration_h:.2f} h) to {done.path} in {done.elapsed_s:.1f} s")


@main.command("plot-dataset")
@click.argument("path", type=click.Path(exists=True))
@click.option("--mapping", type=click.Path(exists=True), help=_MAPPING_HELP)
@click.option("--out", "out_dir", type=click.Path(), default="plots", show_default=True)
def plot_dataset_cmd(path: str, mapping: str | None, out_dir: str) -> None:
    """Friction circle (paper Fig. 3) and β histogram (Fig. 4) of any data set."""
    for p in commands.plot_dataset(path, mapping, out_dir):
        click.echo(f"wrote {p}")


# ---------------------------------------------------------------------------------- benchmark
@main.command()
@click.option("--preset", type=_DATA_PRESETS, default="paper", show_default=True,
              help="paper: the full experiment (≤ 15 min on 2 cores); quick: ≤ 2 min.")
@click.option("--data", "data_path", type=click.Path(exists=True),
              help="Run on a log or folder of logs instead of the simulated data set.")
@click.option("--vehicle", help="Vehicle preset or TOML for --data (default: from the log).")
@click.option("--mapping", type=click.Path(exists=True), help="Mapping TOML for --data.")
@click.option("--seed", type=int, default=0, show_default=True, help="Data set and split seed.")
@click.option("--observers", default=",".join(observer_names()), show_default=True,
              help="Comma-separated observers to run.")
@click.option("--out", "out_dir", type=click.Path(), default=None,
              help="Report folder (default: report-<preset> or report-<data name>).")
@click.option("--cache", "cache_dir", type=click.Path(), default=None,
              help="Cache folder for the simulated data set (default: ~/.cache/sideslip).")
@click.option("--train", "train_path", type=click.Path(exists=True), help=_TRAIN_HELP)
@click.option("--train-mapping", type=click.Path(exists=True),
              help="Mapping TOML for --train (default: --mapping).")
@click.option("--inputs", "inputs", help=_INPUTS_HELP)
@click.option("--seeds", "n_seeds", type=click.IntRange(min=1), default=BENCHMARK_SEEDS,
              show_default=True, help="Train each learned observer with the seeds 0..N-1 "
                                      "(fixed before training) and report the median and "
                                      "range over them; physics observers run once.")
@click.option("--split-by", type=click.Choice(["blocks", "files"]), default="blocks",
              show_default=True,
              help="blocks: test blocks of 30 s inside the drives (the paper's 80/20 split); "
                   "files: unseen drives, 20 % of the recordings held out whole (stratified "
                   "by max |ay|), every observer fitted on the others.")
def benchmark(preset: str, data_path: str | None, vehicle: str | None, mapping: str | None,
              seed: int, observers: str, out_dir: str | None, cache_dir: str | None,
              train_path: str | None, train_mapping: str | None, inputs: str | None,
              n_seeds: int, split_by: str) -> None:
    """Re-run the paper's experiment end to end and write its tables and figures."""
    run = commands.benchmark(preset, data_path=data_path, vehicle=vehicle, mapping=mapping,
                             seed=seed, observers=_names(observers), out_dir=out_dir,
                             cache_dir=cache_dir, train_path=train_path,
                             train_mapping=train_mapping, inputs=_names(inputs),
                             n_seeds=n_seeds, split_by=split_by, log=click.echo)
    js = run.result.to_json()
    click.echo("")
    if js["data"].get("trained_on"):
        scored = ("the held-out drives" if split_by == "files"
                  else data_path or "the simulated data set")
        click.echo(f"trained on {js['data']['trained_on']}; scored all of {scored}")
    _echo(benchmark_lines(js))
    click.echo(f"wrote {run.paths['markdown'].parent}/ (report.md, report.html, results.json, "
               f"{len(run.paths) - 3} figures) in {run.elapsed_s:.0f} s")


main.add_command(live_command)  # sideslip live: in cli_live.py (this module is full)
if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
