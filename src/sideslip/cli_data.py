"""``sideslip info``, ``estimate``, ``identify``, ``export``, ``simulate`` and
``plot-dataset``: the commands that read, write and describe data without a benchmark."""

from __future__ import annotations

from typing import Any

import click

from . import commands
from .cli_options import (
    cluster_options,
    command,
    data_preset_option,
    data_seed_option,
    echo_lines,
    exit_failed,
    mapping_option,
    model_option,
    note,
    observer_option,
    summary,
    vehicle_option,
)
from .errors import ConfigError


# ---------------------------------------------------------------------------------- info
@command()
@click.argument("path", type=click.Path(exists=True))
@mapping_option
def info(path: str, mapping: str | None) -> None:
    """Summarise a log or folder of logs: duration, rates, channels, speed, |ay|, β ranges."""
    echo_lines(commands.data_summary(path, mapping))


# ---------------------------------------------------------------------------------- estimate
@command()
@click.argument("paths", nargs=-1, required=True, metavar="LOGS...")
@model_option()
@observer_option(learned=False, what="a physics observer with preset parameters, instead "
                                     "of --model")
@vehicle_option
@mapping_option
@click.option("--out", "out_path", required=True, type=click.Path(), metavar="FILE|DIR/",
              help="The command's output: .parquet or .csv, or .mcap (a ROS 2 topic "
                   "/sideslip/estimate at the drive's time stamps); or a folder (DIR/, an "
                   "existing folder, or several LOGS): one DIR/<drive>.parquet per drive and "
                   "DIR/summary.json.")
@click.option("--resume/--overwrite", default=True, show_default=True,
              help="Folder output: skip the drives whose file exists, or redo them.")
@cluster_options("with folder output, the drives are estimated")
def estimate(paths: tuple[str, ...], model: str | None, observer_name: str | None,
             vehicle: str | None, mapping: str | None, out_path: str, resume: bool,
             workers: int | None, scheduler: str | None) -> None:
    """Run an observer over logs (no reference needed) and write β̂, σ and validity: into
    one file, or one file per drive (a folder, or a glob such as 'logs/*.mf4')."""
    what = model or observer_name or "?"
    if commands.is_fleet_output(out_path, len(paths)):
        fleet = commands.estimate_fleet(paths, out_dir=out_path, model=model,
                                        observer_name=observer_name, vehicle=vehicle,
                                        mapping=mapping, resume=resume, workers=workers,
                                        scheduler=scheduler, log=note)
        failed = fleet.count("failed")
        summary([("read", f"{len(fleet.drives)} drive(s) of {', '.join(paths)}"),
                 ("estimated", f"{fleet.count('done')} drive(s) with {what}, "
                               f"{fleet.n_samples} samples; {fleet.count('skipped')} done "
                               f"before (skipped), {failed} failed"),
                 ("wrote", [f"{fleet.out_dir}/", str(fleet.summary_path)])])
        if failed:
            exit_failed([f"failed: {d.source}: {d.reason}" for d in fleet.drives
                         if d.status == "failed"])
        return
    if workers is not None or scheduler is not None:
        raise ConfigError("--workers and --scheduler spread the drives of a fleet: give "
                          "--out DIR/ (one file per drive)")
    done = commands.estimate(paths[0], out_path=out_path, model=model,
                             observer_name=observer_name, vehicle=vehicle, mapping=mapping)
    summary([("read", f"{paths[0]}: {done.n_recordings} recording(s), {done.n_samples} "
                      "samples"),
             ("estimated", f"β̂ with {what}; {done.n_flagged_invalid} samples flagged invalid"),
             ("wrote", str(done.path))])


# ---------------------------------------------------------------------------------- identify
@command()
@click.argument("path", type=click.Path(exists=True))
@mapping_option
@vehicle_option
@click.option("--out", "out_path", required=True, type=click.Path(), metavar="FILE.toml",
              help="The command's output: here the vehicle TOML to write (mass and geometry "
                   "from --vehicle, the identified parameters beside them).")
def identify(path: str, mapping: str | None, vehicle: str | None, out_path: str) -> None:
    """Identify the car from a log without a reference sensor (steering zero offset,
    cornering stiffnesses, wheel-speed scale) and write a vehicle TOML."""
    done = commands.identify(path, out_path=out_path, mapping=mapping, vehicle=vehicle)
    echo_lines(done.lines)
    summary([("read", path), ("wrote", str(done.path))])


# ---------------------------------------------------------------------------------- export
@command()
@model_option(required=True)
@click.option("--format", "fmt", type=click.Choice(["onnx"]), default="onnx", show_default=True,
              help="File format of the exported graph.")
@click.option("--out", "out_path", required=True, type=click.Path(), metavar="FILE.onnx",
              help="The command's output: here the .onnx file to write.")
@click.option("--dtype", type=click.Choice(["float32", "float64"]), default=None,
              help="Arithmetic of the graph (float64 reproduces the observer to ~1e-16 rad, "
                   "float32 to ~1e-8 rad and is faster; see bench_latency.py). Default: "
                   "float32, float64 for the hybrid TCN (its filter's σ needs it).")
@click.option("--validity/--no-validity", default=True, show_default=True,
              help="Also output the observer's envelope validity flag (a little slower).")
@click.option("--sigma/--no-sigma", default=True, show_default=True,
              help="Also output the calibrated σ of β̂ (sigma_rad), where the model has one.")
@click.option("--sequence", is_flag=True,
              help="GRU only: a sequence graph (rows are time steps) for fast batch runs.")
@click.option("--opset", type=click.IntRange(17, 21), default=17, show_default=True,
              help="ONNX operator set version of the graph (17 to 21).")
def export(model: str, fmt: str, out_path: str, dtype: str | None, validity: bool, sigma: bool,
           sequence: bool, opset: int) -> None:
    """Export a trained learned observer: raw SI measurements in, β̂ (with validity and σ)
    out, with β_kin and the standardisation inside the graph; names, units and statistics in
    its metadata."""
    p = commands.export(model, out_path, dtype=dtype, validity=validity,
                        sigma="auto" if sigma else False, sequence=sequence, opset=opset)
    import onnx

    graph = onnx.load(str(p), load_external_data=False).graph
    outputs = ", ".join(o.name for o in graph.output)
    used = _dtype_of(graph)
    summary([("read", model),
             ("exported", f"{fmt}, {used}" + ("" if dtype else " (the default for this "
                                                                "model)") + f", opset {opset}"),
             ("inputs", ", ".join(i.name for i in graph.input) + " (raw SI measurements; "
                        "the channel order in its metadata)"),
             ("outputs", outputs),
             ("wrote", f"{p} (names, units and statistics in its metadata)")])


def _dtype_of(graph: Any) -> str:
    """The arithmetic of an exported graph: the element type of its first input."""
    import onnx

    elem = graph.input[0].type.tensor_type.elem_type
    return str(onnx.helper.tensor_dtype_to_np_dtype(elem))


# ---------------------------------------------------------------------------------- simulate
@command(renamed={"--preset": "--data-preset", "--seed": "--data-seed"})
@data_preset_option
@data_seed_option
@click.option("--out", "out_dir", type=click.Path(), default="data/simulated", show_default=True,
              metavar="PARENT",
              help="The command's output: a parent folder; the data set goes into "
                   "PARENT/<preset>-seed<seed>/ (…-x<K>/ with --repeat K).")
@click.option("--repeat", type=click.IntRange(min=1), default=1, show_default=True,
              metavar="K",
              help="Write K data sets (seeds SEED … SEED+K−1) into one folder: a K× fleet.")
def simulate(preset: str, data_seed: int, out_dir: str, repeat: int) -> None:
    """Build the simulated twin of the paper's data set and write it as canonical Parquet."""
    done = commands.simulate(preset, data_seed, out_dir, repeat=repeat, log=note)
    summary([("simulated", f"preset {preset}, seed{'s' if repeat > 1 else ''} {data_seed}"
                           + (f"…{data_seed + repeat - 1}" if repeat > 1 else "")
                           + f" in {done.elapsed_s:.1f} s"),
             ("samples", f"{done.n_samples} in {done.n_recordings} recordings "
                         f"({done.duration_h:.2f} h)"),
             ("wrote", f"{done.path}/")])


# ---------------------------------------------------------------------------------- plots
@command("plot-dataset")
@click.argument("path", type=click.Path(exists=True))
@mapping_option
@click.option("--out", "out_dir", type=click.Path(), default="plots", show_default=True,
              metavar="DIR", help="The command's output: here the folder of the figures.")
def plot_dataset_cmd(path: str, mapping: str | None, out_dir: str) -> None:
    """Friction circle and β histogram of a data set (the paper's Figures 3 and 4)."""
    summary([("read", path),
             ("wrote", [str(p) for p in commands.plot_dataset(path, mapping, out_dir)])])
