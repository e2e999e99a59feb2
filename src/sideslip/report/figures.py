"""Figures of the benchmark report (paper Figs. 3-9, the binned errors and the reliability of
the stated σ).

Results in, PNG files out: no estimation or scoring happens here.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..evaluation.benchmark import BenchmarkResult, ManeuverTrace  # noqa: E402
from ..observers import observer_label, observer_names, observer_traits  # noqa: E402
from ..units import G_MPS2, rad_to_deg  # noqa: E402

REFERENCE_STYLE = {"color": "black", "lw": 2.0, "label": "Reference"}
#: Line colours of the registered observers, in registry order.
COLORS = ("tab:gray", "tab:orange", "tab:green", "tab:blue", "tab:purple", "tab:brown",
          "tab:pink", "tab:olive", "tab:cyan")
#: Width and height, in: the plot and, right of it, its legend.
FIGSIZE = (8.6, 3.6)
DPI = 130


def _style(name: str) -> dict[str, Any]:
    """Line style of an observer: its registry colour, dashed for the physics observers."""
    if name == "reference":
        return dict(REFERENCE_STYLE)
    names = observer_names()
    if name not in names:
        return {"lw": 1.2, "label": name}
    return {"color": COLORS[names.index(name) % len(COLORS)], "lw": 1.2,
            "ls": "-" if observer_traits(name).learned else "--", "label": observer_label(name)}


def _figure(figsize: tuple[float, float] = FIGSIZE) -> tuple[plt.Figure, Any]:
    """A figure with one axes, laid out by matplotlib's constrained layout (which makes room
    for a legend placed outside the axes: :func:`_legend`)."""
    return plt.subplots(figsize=figsize, layout="constrained")


def _legend(fig: plt.Figure, fontsize: float = 8) -> None:
    """The legend of every line of the figure, placed outside the axes, at their upper right.

    The placement rule that keeps a legend off the data: every line is clipped to its axes,
    and the legend box lies outside every axes of the figure, so it covers no plotted point
    (tests/test_report_html.py checks the boxes of every figure the report writes)."""
    handles, labels = [], []
    for ax in fig.axes:
        h, lab = ax.get_legend_handles_labels()
        handles += h
        labels += lab
    if handles:
        fig.legend(handles, labels, loc="outside right upper", fontsize=fontsize)


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _beta_plot(tr: ManeuverTrace, sl: slice, names: Sequence[str], title: str, path: Path,
               mark: int | None = None) -> Path:
    fig, ax = _figure()
    t = tr.t_s[sl] - tr.t_s[0]
    ax.plot(t, rad_to_deg(tr.beta_ref_rad[sl]), **_style("reference"))
    for n in names:
        if n in tr.beta_hat_rad:
            ax.plot(t, rad_to_deg(tr.beta_hat_rad[n][sl]), **_style(n))
    if mark is not None:
        ax.axvline(tr.t_s[mark] - tr.t_s[0], color="red", lw=0.8, alpha=0.6,
                   label="max |ay|")
    ax.set_xlabel(f"time in segment (s), {tr.recording} from t = {tr.t0_s:.0f} s")
    ax.set_ylabel("side-slip angle β (deg)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    _legend(fig)
    return _save(fig, path)


def fig6_normal_rise(res: BenchmarkResult, path: Path) -> Path | None:
    tr = res.traces.get("normal")
    if tr is None:
        return None
    a, b = tr.rise
    return _beta_plot(tr, slice(a, b), list(res.results),
                      f"Fig. 6: largest β rise of the normal maneuver (max |ay| "
                      f"{tr.max_ay_g:.2f} g)", path)


def fig7_dynamic_errors(res: BenchmarkResult, path: Path) -> Path | None:
    tr = res.traces.get("dynamic")
    if tr is None:
        return None
    fig, ax = _figure()
    t = tr.t_s - tr.t_s[0]
    for n, b in tr.beta_hat_rad.items():
        e = np.where(tr.scored, np.abs(b - tr.beta_ref_rad), np.nan)
        ax.plot(t, e * 1e3, **_style(n))
    ax.set_xlabel(f"time in segment (s), {tr.recording} from t = {tr.t0_s:.0f} s")
    ax.set_ylabel("absolute error |β̂ − β_ref| (mrad)")
    ax2 = ax.twinx()
    ax2.fill_between(t, np.abs(tr.ay_mps2) / G_MPS2, color="red", alpha=0.12, lw=0)
    ax2.set_ylabel("|ay| (g)", color="tab:red")
    ax2.set_ylim(0, max(1.0, float(np.abs(tr.ay_mps2).max() / G_MPS2) * 1.1))
    ax.set_zorder(ax2.get_zorder() + 1)
    ax.patch.set_visible(False)
    ax.set_title(f"Fig. 7: errors along the dynamic maneuver (max |ay| {tr.max_ay_g:.2f} g; "
                 "shaded: |ay|)", fontsize=10)
    ax.grid(alpha=0.3)
    _legend(fig)
    return _save(fig, path)


def fig8_dynamic_peak(res: BenchmarkResult, path: Path, half_window_s: float = 4.0) -> Path | None:
    tr = res.traces.get("dynamic")
    if tr is None:
        return None
    dt = float(np.median(np.diff(tr.t_s)))
    w = int(half_window_s / dt)
    sl = slice(max(0, tr.peak_index - w), min(tr.t_s.size, tr.peak_index + w))
    return _beta_plot(tr, sl, list(res.results),
                      "Fig. 8: β around the highest-|ay| moment of the dynamic maneuver", path,
                      mark=tr.peak_index)


def fig9_kinematic_vs_hybrid(res: BenchmarkResult, path: Path) -> Path | None:
    tr = res.traces.get("dynamic") or res.traces.get("normal")
    if tr is None:
        return None
    names = [n for n in ("kinematic", "hybrid-mlp") if n in tr.beta_hat_rad]
    return _beta_plot(tr, slice(None), names,
                      "Fig. 9: kinematic side-slip vs hybrid MLP vs reference", path)


def fig_bins(res: BenchmarkResult, path: Path) -> Path:
    fig, ax = _figure()
    for n, r in res.results.items():
        bins = r.bins()
        if not bins:
            continue
        mid = [0.5 * (b["ay_lo_g"] + b["ay_hi_g"]) for b in bins]
        ax.plot(mid, [b["mae_mrad"] for b in bins], marker="o", ms=3, **_style(n))
    ax.set_xlabel("|ay| bin centre (g), 0.1 g bins")
    ax.set_ylabel("MAE (mrad)")
    ax.set_yscale("log")
    ax.set_title("MAE per lateral-acceleration bin (test split; learned: median over seeds)",
                 fontsize=10)
    ax.grid(alpha=0.3, which="both")
    _legend(fig)
    return _save(fig, path)


def fig_reliability(res: BenchmarkResult, path: Path) -> Path | None:
    """Nominal vs observed coverage of each observer's σ (median over seeds), with the
    diagonal of a calibrated σ; None where no observer states σ."""
    curves = {n: c for n, r in res.results.items() if (c := r.reliability()) is not None}
    if not curves:
        return None
    fig, ax = _figure((6.6, 4.4))
    ax.plot([0, 1], [0, 1], color="black", lw=0.8, ls=":", label="calibrated")
    for n, c in curves.items():
        ax.plot(c["nominal"], c["observed"], marker="o", ms=3, **_style(n))
        if "range" in c:
            lo, hi = zip(*c["range"], strict=True)
            ax.fill_between(c["nominal"], lo, hi, color=_style(n).get("color"), alpha=0.15,
                            lw=0)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_aspect("equal")
    ax.set_xlabel("nominal coverage p of the central interval ±z_p·σ")
    ax.set_ylabel("observed share of |e| ≤ z_p·σ (test split)")
    ax.set_title("Reliability of the stated σ", fontsize=10)
    ax.grid(alpha=0.3)
    _legend(fig, fontsize=7)
    return _save(fig, path)


def dataset_figures(res: BenchmarkResult, out: Path) -> list[Path | None]:
    """Figs. 3 and 4 of the data set (friction circle, β histogram); Fig. 3 is None where a
    recording has no longitudinal acceleration."""
    from .dataset_plots import plot_beta_histogram, plot_friction_circle

    has_ax = all("ax_mps2" in r for r in res.recordings)
    return [plot_friction_circle(res.recordings, out / "fig3_friction_circle.png") if has_ax
            else None,
            plot_beta_histogram(res.recordings, out / "fig4_beta_histogram.png")]


def all_figures(res: BenchmarkResult, out: Path) -> dict[str, Path]:
    out.mkdir(parents=True, exist_ok=True)
    figs: dict[str, Path | None] = {}
    f3, f4 = dataset_figures(res, out)
    figs["fig3"], figs["fig4"] = f3, f4
    figs["fig6"] = fig6_normal_rise(res, out / "fig6_normal_rise.png")
    figs["fig7"] = fig7_dynamic_errors(res, out / "fig7_dynamic_errors.png")
    figs["fig8"] = fig8_dynamic_peak(res, out / "fig8_dynamic_peak.png")
    figs["fig9"] = fig9_kinematic_vs_hybrid(res, out / "fig9_kinematic_vs_hybrid.png")
    figs["bins"] = fig_bins(res, out / "mae_per_ay_bin.png")
    figs["reliability"] = fig_reliability(res, out / "reliability.png")
    return {k: v for k, v in figs.items() if v is not None}
