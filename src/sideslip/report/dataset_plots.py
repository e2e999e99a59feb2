"""Figures of a data set (simulated or real): the paper's Fig. 3 and Fig. 4.

* :func:`plot_friction_circle` — samples on the friction circle: 2-D histogram of (ay, ax) in
  g with a logarithmic colour scale and the 1 g circle (paper Fig. 3);
* :func:`plot_beta_histogram` — distribution of the reference side-slip angle in degrees
  (paper Fig. 4), over samples moving at ≥ 3 m/s (β is undefined at standstill).

Results in, files out: no computation beyond histogramming. matplotlib with the Agg backend.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..signals.derived import usable_reference
from ..signals.recording import Recording
from ..units import mps2_to_g, rad_to_deg


def _pyplot():  # noqa: ANN202
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_friction_circle(recordings: Sequence[Recording], path: str | Path,
                         bins: int = 120, limit_g: float = 1.2) -> Path:
    """Paper Fig. 3: 2-D histogram of (ay, ax) in g, log colour scale, 1 g circle; PNG/PDF."""
    from matplotlib.colors import LogNorm

    plt = _pyplot()
    ax_g = np.concatenate([np.asarray(mps2_to_g(r["ax_mps2"])) for r in recordings])
    ay_g = np.concatenate([np.asarray(mps2_to_g(r["ay_mps2"])) for r in recordings])
    fig, ax = plt.subplots(figsize=(5.6, 4.8), dpi=150)
    edges = np.linspace(-limit_g, limit_g, bins + 1)
    h, xe, ye = np.histogram2d(ay_g, ax_g, bins=[edges, edges])
    h = np.where(h > 0, h, np.nan)
    mesh = ax.pcolormesh(xe, ye, h.T, norm=LogNorm(vmin=1, vmax=np.nanmax(h)), cmap="viridis",
                         shading="flat")
    th = np.linspace(0, 2 * np.pi, 361)
    ax.plot(np.cos(th), np.sin(th), "k--", lw=0.8, label="1 g")
    ax.set_xlabel(r"lateral acceleration $a_y$ / g")
    ax.set_ylabel(r"longitudinal acceleration $a_x$ / g")
    ax.set_aspect("equal")
    ax.set_xlim(-limit_g, limit_g)
    ax.set_ylim(-limit_g, limit_g)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"friction circle, {ax_g.size:,} samples")
    fig.colorbar(mesh, ax=ax, label="number of samples (log)")
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_beta_histogram(recordings: Sequence[Recording], path: str | Path,
                        bin_width_deg: float = 0.5) -> Path:
    """Paper Fig. 4: histogram of the reference β in degrees (moving samples), log count axis."""
    plt = _pyplot()
    beta = np.concatenate([np.asarray(rad_to_deg(r["beta_ref_rad"][usable_reference(r)]))
                           for r in recordings if r.has_reference])
    lim = max(20.0, float(np.ceil(np.max(np.abs(beta)) / 5.0) * 5.0)) if beta.size else 20.0
    edges = np.arange(-lim, lim + bin_width_deg, bin_width_deg)
    fig, ax = plt.subplots(figsize=(5.6, 3.6), dpi=150)
    ax.hist(beta, bins=edges, color="tab:blue", edgecolor="none")
    ax.set_yscale("log")
    ax.set_xlabel(r"side-slip angle $\beta$ / °")
    ax.set_ylabel("number of samples")
    ax.set_title(f"side-slip angle distribution, {beta.size:,} samples at ≥ 3 m/s")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_dataset(recordings: Sequence[Recording], out_dir: str | Path) -> list[Path]:
    """Both figures into ``out_dir``: friction_circle.png and beta_histogram.png."""
    d = Path(out_dir)
    return [plot_friction_circle(recordings, d / "friction_circle.png"),
            plot_beta_histogram(recordings, d / "beta_histogram.png")]
