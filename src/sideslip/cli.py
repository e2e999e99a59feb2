"""The ``sideslip`` command line: parse -> configuration -> one library call per subcommand.

Errors print one line and exit with status 2; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import click
import numpy as np

from .errors import SideslipError


class _Ctx:
    debug = False


def _fmt(x: float | None, nd: int = 2) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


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
            import os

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


# ---------------------------------------------------------------------------------- helpers
def _read(path: str, mapping: str | None, vehicle: str | None, rate: float | None = 50.0,
          interpolate_nan_s: float = 0.0) -> list:
    from . import io as sio

    kw: dict[str, Any] = {"mapping": mapping, "vehicle": vehicle,
                          "interpolate_nan_s": interpolate_nan_s}
    if rate is None:
        return sio.read(path, **kw)
    return sio.load(path, rate_hz=rate, **kw)


def _vehicle_for(recs: Sequence, vehicle: str | None):  # noqa: ANN202
    from .errors import VehicleError
    from .vehicle.presets import get_vehicle

    if vehicle:
        return get_vehicle(vehicle)
    names = sorted({r.meta.vehicle for r in recs if r.meta.vehicle})
    if len(names) == 1:
        return get_vehicle(names[0])
    if not names:
        raise VehicleError("the log does not say which vehicle it is: pass --vehicle PRESET or "
                           "--vehicle FILE.toml")
    raise VehicleError(f"the logs are from several vehicles ({', '.join(names)}); evaluate them "
                       "separately or pass --vehicle")


def _print_result(res: Any) -> None:
    d = res.to_dict()
    click.echo(f"observer {d['observer']} on {d['data']} ({d['part']} part)")
    click.echo(f"{'scenario':<10}{'MAE mrad':>10}{'RMSE mrad':>11}{'max mrad':>10}"
               f"{'MAE deg':>9}{'n':>9}")
    for name, s in d["scenarios"].items():
        click.echo(f"{name:<10}{_fmt(s['mae_mrad']):>10}{_fmt(s['rmse_mrad']):>11}"
                   f"{_fmt(s['max_mrad'], 1):>10}{_fmt(s['mae_deg'], 3):>9}{s['n']:>9}")
    c = d["counts"]
    click.echo(f"scored {c['n_scored']} samples; excluded {c['n_low_speed_excluded']} below the "
               f"minimum speed and {c['n_guard']} in guard bands; "
               f"{c['n_flagged_invalid']} scored samples flagged invalid by the observer")
    if d.get("observer_info"):
        click.echo("observer: " + json.dumps(d["observer_info"], default=float))


# ---------------------------------------------------------------------------------- info
@main.command()
@click.argument("path", type=click.Path(exists=True))
@click.option("--mapping", type=click.Path(exists=True), help="Mapping TOML for CSV/Parquet/MAT/MDF4.")
def info(path: str, mapping: str | None) -> None:
    """Summarise a log or folder of logs: duration, rates, channels, speed, |ay|, β ranges."""
    from .signals.derived import vehicle_speed
    from .units import mps2_to_g, rad_to_deg

    recs = _read(path, mapping, None, rate=None)
    total = sum(r.duration_s for r in recs)
    n = sum(len(r) for r in recs)
    rates = sorted({r.meta.rate_hz for r in recs})
    click.echo(f"{path}: {len(recs)} recording(s), {total:.1f} s, {n} samples at "
               f"{', '.join(f'{x:g}' for x in rates)} Hz")
    chans = sorted({c for r in recs for c in r.names})
    from .signals.schema import CHANNELS

    click.echo("channels: " + ", ".join(c for c in CHANNELS if c in chans))
    wheel = all(r.has_wheel_speeds for r in recs)
    click.echo("wheel speeds: " + ("yes (fl, fr, rl, rr)" if wheel else "no"))
    srcs = sorted({r.meta.speed_source for r in recs if r.meta.speed_source})
    if srcs:
        click.echo("speed_mps source: " + "; ".join(srcs))
    veh = sorted({r.meta.vehicle for r in recs if r.meta.vehicle})
    if veh:
        click.echo("vehicle preset: " + ", ".join(veh))

    def rng(vals: list[np.ndarray]) -> tuple[float, float]:
        v = np.concatenate(vals)
        return float(np.nanmin(v)), float(np.nanmax(v))

    try:
        speeds = [vehicle_speed(r) for r in recs]
        lo, hi = rng(speeds)
        click.echo(f"speed: {lo:.1f} to {hi:.1f} m/s ({lo * 3.6:.0f} to {hi * 3.6:.0f} km/h)")
    except SideslipError:
        pass
    if all("ay_mps2" in r for r in recs):
        ay = np.concatenate([np.abs(r["ay_mps2"]) for r in recs])
        click.echo(f"|ay|: max {mps2_to_g(ay.max()):.2f} g, 99th percentile "
                   f"{mps2_to_g(np.percentile(ay, 99)):.2f} g, median "
                   f"{mps2_to_g(np.median(ay)):.2f} g")
    if all("beta_ref_rad" in r for r in recs):
        lo, hi = rng([r["beta_ref_rad"] for r in recs])
        click.echo(f"beta_ref: {rad_to_deg(lo):.1f} to {rad_to_deg(hi):.1f} deg")
    notes = sorted({note for r in recs for note in r.meta.notes})
    for note in notes[:10]:
        click.echo(f"note: {note}")
    if len(recs) > 1:
        for r in recs[:40]:
            click.echo(f"  {r.meta.name}: {r.duration_s:.1f} s at {r.meta.rate_hz:g} Hz"
                       + (f", scenario {r.meta.scenario}" if r.meta.scenario else ""))
        if len(recs) > 40:
            click.echo(f"  … and {len(recs) - 40} more")


# ---------------------------------------------------------------------------------- evaluate
def _protocol_config(split: str, block_s: float, seed: int, min_speed: float):  # noqa: ANN202
    from .evaluation import ProtocolConfig, SplitConfig

    method = "files" if split == "files" else "blocks"
    return ProtocolConfig(split=SplitConfig(method=method, block_s=block_s, seed=seed),
                          min_speed_mps=min_speed)


@main.command()
@click.argument("path", type=click.Path(exists=True))
@click.option("--observer", "observer_name", help="Observer to fit on the train split and score.")
@click.option("--model", type=click.Path(exists=True), help="A trained model artifact.")
@click.option("--vehicle", help="Vehicle preset name or TOML file (default: from the log).")
@click.option("--mapping", type=click.Path(exists=True), help="Mapping TOML for CSV/Parquet/MAT/MDF4.")
@click.option("--split", "part", type=click.Choice(["test", "all"]), default="test",
              show_default=True, help="Score the test split, or every sample (--observer only "
                                      "for observers that learn nothing).")
@click.option("--split-by", type=click.Choice(["blocks", "files"]), default="blocks",
              show_default=True)
@click.option("--block-s", type=float, default=30.0, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True, help="Split seed.")
@click.option("--min-speed", type=float, default=3.0, show_default=True, help="m/s")
@click.option("--preset", type=click.Choice(["paper", "quick"]), default="paper",
              show_default=True, help="Training preset of learned observers.")
@click.option("--json", "json_path", type=click.Path(), help="Write the results as JSON.")
def evaluate(path: str, observer_name: str | None, model: str | None, vehicle: str | None,
             mapping: str | None, part: str, split_by: str, block_s: float, seed: int,
             min_speed: float, preset: str, json_path: str | None) -> None:
    """Score an observer on a log with the evaluation protocol (MAE overall/normal/dynamic)."""
    from .errors import ConfigError
    from .evaluation import run_protocol
    from .observers.base import check_compatible, load_observer, make_observer

    if (observer_name is None) == (model is None):
        raise ConfigError("give exactly one of --observer NAME or --model FILE")
    recs = _read(path, mapping, vehicle)
    cfg = _protocol_config(split_by, block_s, seed, min_speed)
    if model is not None:
        obs = load_observer(model)
        for r in recs:
            check_compatible(obs, r, vehicle_strict=vehicle is None)
        fit = False
        stored = obs.training_info.get("split")
        if stored:  # the test split of the same protocol the model was trained with
            from .evaluation import ProtocolConfig, SplitConfig

            cfg = ProtocolConfig(split=SplitConfig.from_dict(stored), min_speed_mps=min_speed)
    else:
        assert observer_name is not None
        veh = _vehicle_for(recs, vehicle)
        kwargs = _observer_kwargs(observer_name, preset)
        obs = make_observer(observer_name, veh, **kwargs)
        fit = True
        if part == "all" and obs.needs_fit:
            raise ConfigError(f"--split all scores training samples too: not allowed for "
                              f"{observer_name}, which learns from data")
    res = run_protocol(obs, recs, config=cfg, part=part, fit=fit, data=str(path),
                       log=lambda s: click.echo(s, err=True))
    _print_result(res)
    if json_path:
        d = res.to_dict()
        Path(json_path).write_text(json.dumps(d, indent=2, default=float))
        click.echo(f"wrote {json_path}")


def _observer_kwargs(name: str, preset: str) -> dict[str, Any]:
    if name in ("hybrid-mlp", "hybrid-mlp-stage1", "hybrid-gru"):
        return {"preset": preset}
    return {}


# ---------------------------------------------------------------------------------- train
@main.command()
@click.argument("path", type=click.Path(exists=True))
@click.option("--observer", "observer_name", required=True,
              type=click.Choice(["hybrid-mlp", "hybrid-mlp-stage1", "hybrid-gru", "ekf-dbm",
                                 "kinematic"]))
@click.option("--out", "out_path", required=True, type=click.Path(), help="Model artifact to write.")
@click.option("--vehicle", help="Vehicle preset name or TOML file (default: from the log).")
@click.option("--mapping", type=click.Path(exists=True), help="Mapping TOML for CSV/Parquet/MAT/MDF4.")
@click.option("--preset", type=click.Choice(["paper", "quick"]), default="paper",
              show_default=True, help="Training preset of learned observers.")
@click.option("--split-by", type=click.Choice(["blocks", "files"]), default="blocks",
              show_default=True)
@click.option("--block-s", type=float, default=30.0, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True, help="Split seed.")
def train(path: str, observer_name: str, out_path: str, vehicle: str | None,
          mapping: str | None, preset: str, split_by: str, block_s: float, seed: int) -> None:
    """Fit an observer on the train split of PATH and write a model artifact."""
    import time

    from .evaluation import split_recordings
    from .observers.base import make_observer

    recs = _read(path, mapping, vehicle)
    cfg = _protocol_config(split_by, block_s, seed, 3.0)
    sp = split_recordings(recs, cfg.split)
    veh = _vehicle_for(recs, vehicle)
    obs = make_observer(observer_name, veh, **_observer_kwargs(observer_name, preset))
    counts = sp.counts()
    click.echo(f"training {observer_name} on {counts['train']} samples "
               f"({counts['validation']} validation, {counts['test']} test held out)", err=True)
    t0 = time.perf_counter()
    obs.fit(sp.train, sp.validation)
    fit_s = time.perf_counter() - t0
    training = {"data": str(path), "split": cfg.split.to_dict(), "counts": counts,
                "fit_s": fit_s, "preset": preset}
    p = obs.save(out_path, training=training)
    click.echo(f"trained in {fit_s:.1f} s; wrote {p}")
    if hasattr(obs, "describe"):
        click.echo("observer: " + json.dumps(obs.describe(), default=float))


# ---------------------------------------------------------------------------------- estimate
@main.command()
@click.argument("path", type=click.Path(exists=True))
@click.option("--model", type=click.Path(exists=True), help="A trained model artifact.")
@click.option("--observer", "observer_name", help="A physics observer with preset parameters "
                                                  "(kinematic, ekf-dbm) instead of --model.")
@click.option("--vehicle", help="Vehicle preset or TOML (with --observer; default: from the log).")
@click.option("--mapping", type=click.Path(exists=True), help="Mapping TOML for CSV/Parquet/MAT/MDF4.")
@click.option("--out", "out_path", required=True, type=click.Path(),
              help="Output file, .parquet or .csv.")
def estimate(path: str, model: str | None, observer_name: str | None, vehicle: str | None,
             mapping: str | None, out_path: str) -> None:
    """Run an observer over a log (no reference needed) and write β̂, σ and validity."""
    from .errors import ConfigError
    from .observers.base import check_compatible, load_observer, make_observer
    from .report.estimates import write_estimates

    if (observer_name is None) == (model is None):
        raise ConfigError("give exactly one of --model FILE or --observer NAME")
    recs = _read(path, mapping, vehicle)
    if model is not None:
        obs = load_observer(model)
        for r in recs:
            check_compatible(obs, r, vehicle_strict=vehicle is None)
    else:
        assert observer_name is not None
        obs = make_observer(observer_name, _vehicle_for(recs, vehicle))
        if obs.needs_fit:
            raise ConfigError(f"{observer_name} must be trained first: sideslip train "
                              f"--observer {observer_name} DATA --out MODEL, then --model MODEL")
    ests = [obs.estimate(r) for r in recs]
    p = write_estimates(recs, ests, out_path)
    n = sum(len(e) for e in ests)
    flagged = sum(int((~e.valid).sum()) for e in ests)  # type: ignore[operator]
    click.echo(f"wrote {p}: {n} samples from {len(recs)} recording(s), {flagged} flagged invalid")


# ---------------------------------------------------------------------------------- tune
@main.command()
@click.argument("path", type=click.Path(exists=True))
@click.option("--observer", "observer_name", default="hybrid-mlp", show_default=True,
              type=click.Choice(["hybrid-mlp", "hybrid-mlp-stage1", "hybrid-gru"]))
@click.option("--grid", "grid_spec", default=None,
              help="KEY=V1,V2;KEY2=… e.g. 'stage1=16-32-64-128,32-64-128;stage2=32-16,64-32' "
                   "(default: the layer-size grid around the paper's choice).")
@click.option("--vehicle", help="Vehicle preset name or TOML file (default: from the log).")
@click.option("--mapping", type=click.Path(exists=True), help="Mapping TOML for CSV/Parquet/MAT/MDF4.")
@click.option("--preset", type=click.Choice(["paper", "quick"]), default="paper", show_default=True)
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
    from .evaluation import split_recordings
    from .training.tune import grid_search, parse_grid

    recs = _read(path, mapping, vehicle)
    sp = split_recordings(recs, _protocol_config("blocks", 30.0, seed, 3.0).split)
    veh = _vehicle_for(recs, vehicle)
    res = grid_search(sp.train, sp.validation, parse_grid(grid_spec) if grid_spec else None,
                      vehicle=veh, observer=observer_name, base_config={"preset": preset},
                      backend=backend, storage=storage, study_name=study_name,
                      n_trials=n_trials, log=click.echo)
    click.echo(f"best {json.dumps(res.to_dict()['best_params'])}: validation MAE "
               f"{res.best_val_mae_mrad:.3f} mrad over {len(res.trials)} trial(s) "
               "(the test split was not used)")
    if json_path:
        Path(json_path).write_text(json.dumps(res.to_dict(), indent=2, default=float))
        click.echo(f"wrote {json_path}")


# ---------------------------------------------------------------------------------- export
@main.command()
@click.option("--model", required=True, type=click.Path(exists=True), help="A trained artifact.")
@click.option("--format", "fmt", type=click.Choice(["onnx"]), default="onnx", show_default=True)
@click.option("--out", "out_path", required=True, type=click.Path(), help="Output .onnx file.")
@click.option("--dtype", type=click.Choice(["float32", "float64"]), default="float32",
              show_default=True, help="Arithmetic of the graph (float64 reproduces the observer "
              "to ~1e-16 rad, float32 to ~1e-8 rad and runs 2× faster).")
@click.option("--validity/--no-validity", default=True, show_default=True,
              help="Also output the observer's envelope validity flag (costs ≈ 2.6 µs a step).")
@click.option("--sequence", is_flag=True,
              help="GRU only: a sequence graph (rows are time steps) for fast batch runs.")
@click.option("--opset", type=click.IntRange(17, 21), default=17, show_default=True)
def export(model: str, fmt: str, out_path: str, dtype: str, validity: bool, sequence: bool,
           opset: int) -> None:
    """Export a trained learned observer: raw SI measurements in, β̂ (and validity) out, with
    β_kin and the standardisation inside the graph; names, units and statistics in its
    metadata."""
    from .export.onnx import export_onnx
    from .observers.base import load_observer

    p = export_onnx(load_observer(model), Path(out_path), dtype=dtype, validity=validity,
                    sequence=sequence, opset=opset)
    click.echo(f"wrote {p} ({fmt}, {dtype}, opset {opset}); raw SI measurements in, beta_rad"
               f"{' and valid' if validity else ''} out (see its metadata)")


# ---------------------------------------------------------------------------------- simulate
@main.command()
@click.option("--preset", type=click.Choice(["paper", "quick"]), default="paper", show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--out", "out_dir", type=click.Path(), default="data/simulated", show_default=True)
def simulate(preset: str, seed: int, out_dir: str) -> None:
    """Build the simulated twin of the paper's data set and write it as canonical Parquet."""
    import time
    import warnings

    from . import sim

    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        recs = sim.build_dataset(preset, seed=seed, progress=True)
    for w in caught:
        click.echo(f"note: {w.message}")
    p = sim.write_dataset(recs, Path(out_dir) / f"{preset}-seed{seed}")
    n = sum(len(r) for r in recs)
    click.echo(f"wrote {len(recs)} recordings, {n} samples "
               f"({sum(r.duration_s for r in recs) / 3600:.2f} h) to {p} in "
               f"{time.perf_counter() - t0:.1f} s")


@main.command("plot-dataset")
@click.argument("path", type=click.Path(exists=True))
@click.option("--mapping", type=click.Path(exists=True), help="Mapping TOML for CSV/Parquet/MAT/MDF4.")
@click.option("--out", "out_dir", type=click.Path(), default="plots", show_default=True)
def plot_dataset_cmd(path: str, mapping: str | None, out_dir: str) -> None:
    """Friction circle (paper Fig. 3) and β histogram (Fig. 4) of any data set."""
    from .report.dataset_plots import plot_dataset

    recs = _read(path, mapping, None)
    for p in plot_dataset(recs, Path(out_dir)):
        click.echo(f"wrote {p}")


# ---------------------------------------------------------------------------------- benchmark
#: Rough single-core costs used for the up-front run-time estimate (measured on the dev box).
_COST_S_PER_SAMPLE = {"kinematic": 0.0, "ekf-dbm": 2e-5, "hybrid-gru": 1.5e-4,
                      "hybrid-mlp": 3e-4, "hybrid-mlp-stage1": 3e-4}


@main.command()
@click.option("--preset", type=click.Choice(["paper", "quick"]), default="paper", show_default=True,
              help="paper: the full experiment (≤ 15 min on 2 cores); quick: ≤ 2 min.")
@click.option("--data", "data_path", type=click.Path(exists=True),
              help="Run on a log or folder of logs instead of the simulated data set.")
@click.option("--vehicle", help="Vehicle preset or TOML for --data (default: from the log).")
@click.option("--mapping", type=click.Path(exists=True), help="Mapping TOML for --data.")
@click.option("--seed", type=int, default=0, show_default=True, help="Data set and split seed.")
@click.option("--observers", default=",".join(
    ["kinematic", "ekf-dbm", "hybrid-gru", "hybrid-mlp", "hybrid-mlp-stage1"]),
    show_default=True, help="Comma-separated observers to run.")
@click.option("--out", "out_dir", type=click.Path(), default=None,
              help="Report folder (default: report-<preset> or report-<data name>).")
@click.option("--cache", "cache_dir", type=click.Path(), default=None,
              help="Cache folder for the simulated data set (default: ~/.cache/sideslip).")
def benchmark(preset: str, data_path: str | None, vehicle: str | None, mapping: str | None,
              seed: int, observers: str, out_dir: str | None, cache_dir: str | None) -> None:
    """Re-run the paper's experiment end to end and write its tables and figures."""
    import os
    import time

    from .evaluation.benchmark import BenchmarkConfig, run_benchmark
    from .evaluation.protocol import ProtocolConfig
    from .evaluation.split import SplitConfig
    from .report.document import write_report
    from .vehicle.presets import get_vehicle

    t_start = time.perf_counter()
    names = tuple(n.strip() for n in observers.split(",") if n.strip())
    if data_path is None:
        from . import sim

        cache = Path(cache_dir or os.environ.get("SIDESLIP_CACHE",
                                                 Path.home() / ".cache" / "sideslip"))
        click.echo(f"[data] simulated twin, preset {preset}, seed {seed} (cache {cache})")
        import warnings

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            recs = sim.load_or_build(preset, seed, cache)
        for w in caught:
            click.echo(f"[data] note: {w.message}")
        veh = get_vehicle(vehicle or recs[0].meta.vehicle or "stadtpilot-a6")
        info = {"source": f"simulated twin of the paper's data set (preset {preset}, seed {seed})"}
        default_out = f"report-{preset}"
    else:
        recs = _read(data_path, mapping, vehicle)
        veh = _vehicle_for(recs, vehicle)
        info = {"source": str(data_path)}
        default_out = f"report-{Path(data_path).name}"
    n = sum(len(r) for r in recs)
    scale = 1.0 if preset == "paper" else 0.1
    est = sum(_COST_S_PER_SAMPLE.get(o, 1e-4) for o in names) * n * 0.8 * scale
    click.echo(f"[data] {len(recs)} recordings, {n} samples; estimated run time "
               f"{(est + 30) / 60:.0f} min on one core")
    cfg = BenchmarkConfig(preset=preset, observers=names,
                          protocol=ProtocolConfig(split=SplitConfig(seed=seed)))
    res = run_benchmark(recs, veh, cfg, log=click.echo, data_info=info)
    paths = write_report(res, Path(out_dir or default_out))
    js = res.to_json()
    click.echo("")
    click.echo(f"{'MAE mrad':<22}{'overall':>9}{'normal':>9}{'dynamic':>9}")
    for name, d in js["observers"].items():
        click.echo(f"{name:<22}{_fmt(d['overall']['mae_mrad']):>9}"
                   f"{_fmt(d['normal']['mae_mrad']):>9}{_fmt(d['dynamic']['mae_mrad']):>9}")
    click.echo(f"wrote {paths['markdown'].parent}/ (report.md, report.html, results.json, "
               f"{len(paths) - 3} figures) in {time.perf_counter() - t_start:.0f} s")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
