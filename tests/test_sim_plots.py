"""Data-set figures (paper Fig. 3 and Fig. 4) are written for simulated or real recordings."""

from __future__ import annotations

import struct

import numpy as np
from tests.conftest import turning_recording

from sideslip.report.dataset_plots import (
    beta_histogram,
    friction_circle_histogram,
    plot_beta_histogram,
    plot_dataset,
    plot_friction_circle,
)
from sideslip.signals import MIN_SPEED_MPS
from sideslip.units import G_MPS2

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _png_size(data: bytes) -> tuple[int, int]:
    """(width, height) in pixels from the PNG header (IHDR is the first chunk)."""
    assert data[:8] == PNG_MAGIC and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_plot_dataset_writes_both_figures(tmp_path):
    recs = [turning_recording(seed=s, v_mps=v) for s, v in ((0, 10.0), (1, 20.0))]
    paths = plot_dataset(recs, tmp_path / "figs")
    assert [p.name for p in paths] == ["friction_circle.png", "beta_histogram.png"]
    # 5.6 × 4.8 in and 5.6 × 3.6 in at 150 dpi
    sizes = {p.name: _png_size(p.read_bytes()) for p in paths}
    assert sizes == {"friction_circle.png": (840, 720), "beta_histogram.png": (840, 540)}
    for p in paths:
        assert p.stat().st_size > 10_000


def test_friction_circle_counts_every_sample_even_beyond_the_limit():
    rec = turning_recording(v_mps=20.0)
    n = len(rec)
    counts, edges = friction_circle_histogram([rec], bins=60, limit_g=1.2)
    assert counts.shape == (60, 60) and edges.size == 61
    assert counts.sum() == n
    assert edges[0] == -1.2 and edges[-1] == 1.2
    # the counts are over (ay, ax): the marginal over ax is the histogram of ay alone
    ay_g = rec["ay_mps2"] / G_MPS2
    np.testing.assert_array_equal(counts.sum(axis=1), np.histogram(ay_g, bins=edges)[0])
    # a recording with |ay| up to 1.63 g: the bins widen to 1.7 g, no sample is dropped
    hard = rec.with_channels(ay_mps2=rec["ay_mps2"] * (1.63 * G_MPS2 / np.abs(rec["ay_mps2"]).max()))
    counts, edges = friction_circle_histogram([rec, hard], bins=60, limit_g=1.2)
    assert counts.sum() == 2 * n
    assert edges[-1] == -edges[0] and abs(edges[-1] - 1.7) < 1e-12


def test_beta_histogram_counts_the_moving_samples_with_a_reference(tmp_path):
    rec = turning_recording(v_mps=15.0)
    # the first second standing still: those samples have no usable β and are not counted
    v_ref = np.hypot(rec["vx_ref_mps"], rec["vy_ref_mps"])
    slow = rec.t_s < 1.0
    parked = rec.with_channels(vx_ref_mps=np.where(slow, 0.5 * MIN_SPEED_MPS, rec["vx_ref_mps"]),
                               vy_ref_mps=np.where(slow, 0.0, rec["vy_ref_mps"]))
    n_moving = int(np.sum(~slow & (v_ref >= MIN_SPEED_MPS)))
    no_ref = turning_recording(seed=3).without("beta_ref_rad", "vx_ref_mps", "vy_ref_mps")
    counts, edges = beta_histogram([no_ref, parked], bin_width_deg=0.5)
    assert counts.sum() == n_moving
    beta_deg = np.degrees(rec["beta_ref_rad"])
    assert edges[0] <= beta_deg.min() and beta_deg.max() <= edges[-1]
    np.testing.assert_allclose(np.diff(edges), 0.5)
    assert plot_beta_histogram([no_ref, parked], tmp_path / "b.png").stat().st_size > 10_000


def test_plots_accept_logs_without_reference_and_other_suffixes(tmp_path):
    rec = turning_recording().without("beta_ref_rad", "vx_ref_mps", "vy_ref_mps")
    p = plot_friction_circle([rec], tmp_path / "fc.pdf")
    assert p.read_bytes()[:4] == b"%PDF"
    # no recording with a reference: an empty β histogram, still a figure
    counts, _ = beta_histogram([rec])
    assert counts.sum() == 0
    q = plot_beta_histogram([rec], tmp_path / "b.png")
    assert _png_size(q.read_bytes()) == (840, 540)


def test_a_log_without_ax_gets_the_histogram_and_a_warning_instead_of_the_circle(tmp_path):
    import pytest

    from sideslip.signals import Recording

    rec = turning_recording()
    no_ax = Recording(rec.t_s, {k: v for k, v in rec.channels.items() if k != "ax_mps2"},
                      rec.meta)
    with pytest.warns(UserWarning, match="friction circle not drawn: no recording has ax_mps2"):
        paths = plot_dataset([no_ax], tmp_path / "figs")
    assert [p.name for p in paths] == ["beta_histogram.png"]
