"""``sideslip benchmark``: the paper's experiment end to end, its fits in parallel processes."""

from __future__ import annotations

import os

import click

from . import commands
from .cli_options import (
    command,
    data_preset_option,
    data_seed_option,
    echo_lines,
    inputs_option,
    mapping_option,
    n_seeds_option,
    names_of,
    note,
    observers_option,
    split_seed_option,
    summary,
    train_data_options,
    vehicle_option,
)
from .report.console import benchmark_lines


@command(renamed={"--preset": "--data-preset", "--seed": ("--data-seed", "--split-seed"),
                  "--seeds": "--n-seeds"})
@data_preset_option
@click.option("--data", "data_path", type=click.Path(exists=True), metavar="PATH",
              help="Run on a log or folder of logs instead of the simulated data set.")
@vehicle_option
@mapping_option
@data_seed_option
@split_seed_option
@observers_option
@click.option("--out", "out_dir", type=click.Path(), default=None, metavar="DIR",
              help="The command's output: here the report folder (default: "
                   "report-<preset> or report-<data name>).")
@click.option("--cache", "cache_dir", type=click.Path(), default=None, metavar="DIR",
              help="Cache folder of the simulated data set (default: $SIDESLIP_CACHE, else "
                   "~/.cache/sideslip).")
@train_data_options
@inputs_option
@n_seeds_option(None)
@click.option("--split-by", type=click.Choice(["blocks", "files"]), default="blocks",
              show_default=True,
              help="blocks: train/test blocks of 30 s inside the drives (the paper's "
                   "80/20 split); files: 20 % of the recordings held out whole (unseen "
                   "drives).")
@click.option("--jobs", type=click.IntRange(min=1), default=None, metavar="N",
              help="Run the independent fits (observers × training seeds) in N processes "
                   "(default: the cores, here " + str(os.cpu_count() or 1) + "); the "
                   "results are those of --jobs 1.")
def benchmark(preset: str, data_path: str | None, vehicle: str | None, mapping: str | None,
              data_seed: int, split_seed: int, observers: str, out_dir: str | None,
              cache_dir: str | None, train_path: str | None, train_mapping: str | None,
              inputs: str | None, n_seeds: int | None, split_by: str,
              jobs: int | None) -> None:
    """Re-run the paper's experiment end to end and write its tables and figures.

    \b
    Measured 2026-12-24 on a 2-core AMD EPYC VM with nothing else running, --jobs 2: paper
    (3 seeds) 9 min 29 s to 11 min 8 s (the VM's speed varies by the hour; peak 2.1 GB in
    the largest process); --data-preset quick (one seed) 58-81 s. The run prints its
    own estimate first (a cost model of each fit, scaled by a 3 s calibration of this
    machine) and, after each fit, when the fits end at the pace of those done.
    """
    run = commands.benchmark(preset, data_path=data_path, vehicle=vehicle, mapping=mapping,
                             seed=data_seed, split_seed=split_seed,
                             observers=names_of(observers), out_dir=out_dir,
                             cache_dir=cache_dir, train_path=train_path,
                             train_mapping=train_mapping, inputs=names_of(inputs),
                             n_seeds=n_seeds, split_by=split_by, jobs=jobs, log=note)
    js = run.result.to_json()
    d = js["data"]
    click.echo("")
    if d.get("trained_on"):
        scored = ("the held-out drives" if split_by == "files"
                  else data_path or "the simulated data set")
        click.echo(f"trained on {d['trained_on']}; scored all of {scored}")
    echo_lines(benchmark_lines(js))
    c = d["split"]["counts"]
    rows = [("read", f"{d['source']}: {d['n_recordings']} recordings, {d['n_samples']} "
                     f"samples ({d['duration_h']:.2f} h)")]
    if not d.get("trained_on"):
        rows.append(("split", f"{c['train']} train, {c['validation']} validation, "
                              f"{c['test']} test samples ({c['guard']} in guard bands)"))
    rows += [("fits", f"{run.n_fits} ({len(js['observers'])} observers; learned ones × "
                      f"{js['seeds']['n_seeds']} seed(s)) in {run.jobs} process(es)"),
             ("took", f"{run.elapsed_s:.0f} s (estimated {run.estimated_s:.0f} s); peak "
                      f"memory {run.peak_rss_mb:.0f} MB in the largest process, "
                      f"{run.total_rss_mb:.0f} MB at most in all"),
             ("wrote", f"{run.paths['markdown'].parent}/ (report.md, report.html, "
                       f"results.json, {len(run.paths) - 3} figures)")]
    summary(rows)
