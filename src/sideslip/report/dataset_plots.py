"""Figures of a data set (simulated or real): the paper's Fig. 3 and Fig. 4.

* :func:`plot_friction_circle` — samples on the friction circle: 2-D histogram of (ay, ax) in
  g with a logarithmic colour scale and the 1 g circle (paper Fig. 3);
* :func:`plot_beta_histogram` — distribution of the reference side-slip angle in degrees
  (paper Fig. 4), over the samples with a usable reference
  (:func:`sideslip.signals.derived.usable_reference`: moving at ≥
  :data:`~sideslip.signals.derived.MIN_SPEED_MPS`; β is undefined at standstill).

Results in, files out: no computation beyond histogramming (:func:`friction_circle_histogram`,
:func:`beta_histogram`, which the figures draw). matplotlib with the Agg backend.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..signals.derived import MIN_SPEED_MPS, usable_reference
from ..signals.recording import Recording
from ..units import mps2_to_g, rad_to_deg


def _pyplot():  # noqa: ANN202
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def friction_circle_histogram(recordings: Sequence[Recording], bins: int = 120,
                              limit_g: float = 1.2) -> tuple[NDArray[np.float64],
                                                             NDArray[np.float64]]:
    """Counts of (ay, ax) samples, in g, on ``bins`` × ``bins`` square bins; (counts, edges).

    ``counts[i, j]`` counts samples with ay in bin i and ax in bin j; both axes share
    ``edges`` (g), which span ±``limit_g`` widened (in 0.1 g steps) to the largest |ax|, |ay|
    of the data, so that every sample is counted.
    """
    ax_g = np.concatenate([np.asarray(mps2_to_g(r["ax_mps2"])) for r in recordings])
    ay_g = np.concatenate([np.asarray(mps2_to_g(r["ay_mps2"])) for r in recordings])
    peak = float(max(np.max(np.abs(ax_g)), np.max(np.abs(ay_g)))) if ax_g.size else 0.0
    lim = max(limit_g, float(np.ceil(peak * 10.0) / 10.0))
    edges = np.linspace(-lim, lim, bins + 1)
    h, _, _ = np.histogram2d(ay_g, ax_g, bins=[edges, edges])
    return h, edges


def beta_histogram(recordings: Sequence[Recording], bin_width_deg: float = 0.5
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Counts of the usable reference β, in degrees, on bins of ``bin_width_deg``;
    (counts, edges). The recordings without a reference are left out; the edges span ±20° or
    more, in steps of 5°, to cover the largest |β|."""
    beta = np.concatenate([np.asarray(rad_to_deg(r["beta_ref_rad"][usable_reference(r)]))
                           for r in recordings if r.has_reference] or [np.zeros(0)])
    lim = max(20.0, float(np.ceil(np.max(np.abs(beta)) / 5.0) * 5.0)) if beta.size else 20.0
    edges = np.arange(-lim, lim + bin_width_deg, bin_width_deg)
    counts, _ = np.histogram(beta, bins=edges)
    return counts.astype(np.float64), edges


def plot_friction_circle(recordings: Sequence[Recording], path: str | Path,
                         bins: int = 120, limit_g: float = 1.2) -> Path:
    """Paper Fig. 3: 2-D histogram of (ay, ax) in g, log colour scale, 1 g circle; PNG/PDF.

    The counts are :func:`friction_circle_histogram`."""
    from matplotlib.colors import LogNorm

    plt = _pyplot()
    h, edges = friction_circle_histogram(recordings, bins, limit_g)
    n = int(h.sum())
    lim = float(edges[-1])
    fig, ax = plt.subplots(figsize=(5.6, 4.8), dpi=150)
    h = np.where(h > 0, h, np.nan)
    mesh = ax.pcolormesh(edges, edges, h.T, norm=LogNorm(vmin=1, vmax=np.nanmax(h)), cmap="viridis",
                         shading="flat")
    th = np.linspace(0, 2 * np.pi, 361)
    ax.plot(np.cos(th), np.sin(th), "k--", lw=0.8)  # named in the title: no legend on the data
    ax.set_xlabel(r"lateral acceleration $a_y$ / g")
    ax.set_ylabel(r"longitudinal acceleration $a_x$ / g")
    ax.set_aspect("equal")
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_title(f"friction circle, {n:,} samples (dashed: 1 g)")
    fig.colorbar(mesh, ax=ax, label="number of samples (log)")
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_beta_histogram(recordings: Sequence[Recording], path: str | Path,
                        bin_width_deg: float = 0.5) -> Path:
    """Paper Fig. 4: histogram of the reference β in degrees (moving samples), log count axis.

    The counts are :func:`beta_histogram`."""
    plt = _pyplot()
    counts, edges = beta_histogram(recordings, bin_width_deg)
    fig, ax = plt.subplots(figsize=(5.6, 3.6), dpi=150)
    ax.hist(edges[:-1], bins=edges, weights=counts, color="tab:blue", edgecolor="none")
    if counts.any():  # a log axis needs a positive count
        ax.set_yscale("log")
    ax.set_xlabel(r"side-slip angle $\beta$ / °")
    ax.set_ylabel("number of samples")
    ax.set_title(f"side-slip angle distribution, {int(counts.sum()):,} samples at ≥ "
                 f"{MIN_SPEED_MPS:g} m/s")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_dataset(recordings: Sequence[Recording], out_dir: str | Path) -> list[Path]:
    """Both figures into ``out_dir``: friction_circle.png (of the recordings that have
    ``ax_mps2``; not drawn, with a warning, where none has) and beta_histogram.png."""
    d = Path(out_dir)
    with_ax = [r for r in recordings if "ax_mps2" in r]
    out = []
    if with_ax:
        out.append(plot_friction_circle(with_ax, d / "friction_circle.png"))
    else:
        warnings.warn("friction circle not drawn: no recording has ax_mps2", stacklevel=2)
    out.append(plot_beta_histogram(recordings, d / "beta_histogram.png"))
    return out
