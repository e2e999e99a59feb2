"""The report's "observer settings": per observer, what was fitted or tuned, and with what.

Reads the observers' ``describe()`` documents as stored in ``results.json`` (``observer_info``)
and shows their parameters as tables, with the unit that the name of each parameter carries.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from .markup import escape, table

#: Unit of a name by its suffix (the project's naming convention), longest suffix first.
_UNITS: tuple[tuple[str, str], ...] = tuple(sorted({
    "_rad2ps3": "rad²/s³", "_rad2ps": "rad²/s", "_rel_ps": "1/s (relative)", "_mps2": "m/s²",
    "_radps": "rad/s", "_npr": "N/rad", "_mrad": "mrad", "_rad": "rad", "_mps": "m/s",
    "_kgm2": "kg m²", "_kg": "kg", "_hz": "Hz", "_rel": "relative", "_s": "s", "_m": "m",
}.items(), key=lambda kv: -len(kv[0])))

#: Words for parameter names (without their unit suffix); other names are shown as they are.
_WORDS = {
    "sigma_ay": "σ of the ay measurement", "sigma_yaw_rate": "σ of the yaw-rate measurement",
    "q_beta": "process noise of β", "q_yaw_rate": "process noise of the yaw rate",
    "q_stiffness": "process noise of the cornering stiffnesses",
    "stiffness_front": "front axle cornering stiffness",
    "stiffness_rear": "rear axle cornering stiffness", "mu": "friction coefficient μ",
    "v_kinematic_enter": "kinematic fallback below", "v_kinematic_exit": "dynamic model above",
    "sigma_kinematic": "σ of the kinematic fallback", "tire": "tire model",
    "stiffness": "stiffness states", "substeps": "integration substeps per sample",
    "fit_objective": "tuning objective", "fit_starts": "tuning starts",
    "fit_max_evals": "evaluations per start", "stage1": "stage-1 layers", "stage2": "stage-2 layers",
    "kin_stage": "β_kin enters at stage", "hidden": "GRU hidden size",
    "projection": "input projection size", "head": "head layers", "chunk_len": "training chunk",
    "burn_in": "burn-in per chunk", "epochs": "epochs", "batch_size": "batch size",
    "lr": "learning rate", "weight_decay": "weight decay", "grad_clip": "gradient clip",
    "max_samples_seen": "sample budget", "seed": "seed",
    "early_stopping_patience": "early-stopping patience",
    "envelope_margin_sigma": "validity envelope margin (σ)",
    # by the full name: "lr" alone is the learning rate
    "lf_m": "CoG to front axle l_f", "lr_m": "CoG to rear axle l_r",
    "channels": "conv channels", "kernel": "conv kernel size", "dilations": "conv dilations",
    "window_len": "training window", "symmetric": "mirror-symmetric, β(S·x) = −β(x)",
    "ekf_features": "EKF outputs as inputs, learns the EKF's residual",
    "receptive_field": "receptive field (causal window)", "correction_gain": "correction gain",
    "physics_core": "physics core",
}
#: Units of settings whose names carry none.
_PLAIN_UNITS = {"chunk_len": "samples", "burn_in": "samples", "max_samples_seen": "samples",
                "early_stopping_patience": "epochs", "fit_max_evals": "evaluations",
                "window_len": "samples", "dilations": "samples", "receptive_field": "samples"}
#: Configuration entries shown in the table (the rest is in results.json).
_SHOWN_CONFIG = ("tire", "stiffness", "v_kinematic_enter_mps", "v_kinematic_exit_mps",
                 "sigma_kinematic_rad", "substeps", "fit_objective", "fit_starts",
                 "fit_max_evals", "stage1", "stage2", "kin_stage", "hidden", "projection", "head",
                 "channels", "kernel", "dilations", "receptive_field", "window_len", "symmetric",
                 "ekf_features", "physics_core", "correction_gain",
                 "chunk_len", "burn_in", "epochs", "batch_size", "lr", "weight_decay",
                 "grad_clip", "max_samples_seen", "early_stopping_patience", "seed",
                 "envelope_margin_sigma")


def split_unit(name: str) -> tuple[str, str]:
    """``("stiffness_front", "N/rad")`` for ``"stiffness_front_npr"``; unit ``""`` if none."""
    for suffix, unit in _UNITS:
        if name.endswith(suffix) and len(name) > len(suffix):
            return name[: -len(suffix)], unit
    return name, ""


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list | tuple):
        return ", ".join(str(x) for x in v) if v else "none"
    return "—" if v is None else str(v)


def _row(name: str, value: Any, how: str) -> list[str]:
    base, unit = split_unit(name)
    unit = unit or _PLAIN_UNITS.get(name, "")
    return [escape(_WORDS.get(name, _WORDS.get(base, base))), escape(_value(value)),
            escape(unit or "—"),
            escape(how)]


def _fit_sentence(fit: Mapping[str, Any]) -> str:
    if not fit.get("tuned"):
        return "Not tuned: the parameters are the defaults of the configuration and the vehicle."
    starts = fit.get("objective_per_start") or []
    s = (f"Tuned on the training split ({fit.get('n_train_samples', '?')} samples): "
         f"{fit.get('optimizer', '?')} on the {str(fit.get('objective', '?')).upper()} of β, "
         f"{fit.get('n_evaluations', '?')} evaluations from {max(1, len(starts))} start(s), "
         "the best start kept.")
    v0, v1 = fit.get("validation_mae_mrad_start"), fit.get("validation_mae_mrad_tuned")
    if isinstance(v0, int | float) and isinstance(v1, int | float):
        s += f" Validation MAE {v0:.2f} mrad with the start values, {v1:.2f} mrad tuned."
    return s


def _learned_sentence(info: Mapping[str, Any]) -> str:
    cfg = info.get("config", {})
    kept = ("the weights of the epoch with the lowest validation loss are kept"
            if cfg.get("early_stopping_patience") is not None
            else "the weights after the last epoch are kept")
    s = (f"Weights trained on {info.get('n_train', '?')} training samples "
         f"({info.get('n_validation', '?')} validation), {cfg.get('epochs', '?')} epochs; "
         f"{kept} (lowest validation loss at epoch {info.get('best_epoch', '?')}).")
    if info.get("channels"):
        s += " Inputs: " + ", ".join(str(c) for c in info["channels"]) + "."
    if info.get("speed_source"):
        s += " Speed from: " + ", ".join(str(c) for c in info["speed_source"]) + "."
    return s


def _with_receptive_field(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """``cfg`` with, for a dilated causal convolution (``kernel`` and ``dilations``), its
    receptive field R = 1 + (k − 1)·Σ d in samples: the window of past samples each output
    sees."""
    from ..signals.schema import OBSERVER_RATE_HZ

    out = dict(cfg)
    if "kernel" in cfg and cfg.get("dilations"):
        r = 1 + (int(cfg["kernel"]) - 1) * sum(int(x) for x in cfg["dilations"])
        out["receptive_field"] = f"{r} ({r / OBSERVER_RATE_HZ:.2f} s at {OBSERVER_RATE_HZ:g} Hz)"
    return out


def observer_settings(info: Mapping[str, Mapping[str, Any]], labels: Mapping[str, str],
                      order: Sequence[str]) -> list[str]:
    """Markdown of the "Observer settings" section (level-3 heading per observer)."""
    lines = ["## Observer settings", "",
             "What each observer fitted on the training split, and the settings it was fitted "
             "with. The full configuration of every observer is in results.json "
             "(observer\\_info).", ""]
    header = ["parameter", "value", "unit", "how it was set"]
    for name in order:
        d = info.get(name) or {}
        lines += [f"### {escape(labels.get(name, name))}", ""]
        if not d:
            lines += ["Nothing fitted: a closed-form observer of the vehicle's geometry.", ""]
            continue
        rows: list[list[str]] = []
        fit = d.get("fit", {})
        tuned = set(fit.get("tuned_parameters", ()))
        for k, v in (d.get("params") or {}).items():
            rows.append(_row(k, v, "tuned" if k in tuned else "fixed (default or vehicle)"))
        if "params" in d:
            lines += [escape(_fit_sentence(fit)), ""]
        elif "best_epoch" in d:
            lines += [escape(_learned_sentence(d)), ""]
        if d.get("formula") or d.get("uses"):
            lines += [escape(f"Closed form, {d.get('formula', '')}: uses {d.get('uses', '')}."),
                      ""]
        cfg = _with_receptive_field(d.get("config") or {})
        rows += [_row(k, cfg[k], "configuration" + (f" (preset {cfg['preset']})"
                                                    if "preset" in cfg else ""))
                 for k in _SHOWN_CONFIG if k in cfg]
        if rows:
            lines += table(header, rows, numeric=False)
    return lines
