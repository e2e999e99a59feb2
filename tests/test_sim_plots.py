"""Data-set figures (paper Fig. 3 and Fig. 4) are written for simulated or real recordings."""

from __future__ import annotations

import numpy as np
from tests.conftest import turning_recording

from sideslip.report.dataset_plots import plot_beta_histogram, plot_dataset, plot_friction_circle

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_plot_dataset_writes_both_figures(tmp_path):
    recs = [turning_recording(seed=s, v_mps=v) for s, v in ((0, 10.0), (1, 20.0))]
    paths = plot_dataset(recs, tmp_path / "figs")
    assert [p.name for p in paths] == ["friction_circle.png", "beta_histogram.png"]
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 10_000


def test_plots_accept_logs_without_reference_and_other_suffixes(tmp_path):
    rec = turning_recording().without("beta_ref_rad", "vx_ref_mps", "vy_ref_mps")
    p = plot_friction_circle([rec], tmp_path / "fc.pdf")
    assert p.read_bytes()[:4] == b"%PDF"
    # β histogram over the recordings that have a reference only
    with_ref = turning_recording(seed=3)
    q = plot_beta_histogram([rec, with_ref], tmp_path / "b.png")
    assert q.is_file()
    assert np.isfinite(with_ref["beta_ref_rad"]).all()
