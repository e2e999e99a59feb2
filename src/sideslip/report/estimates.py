"""Writing estimates to files: the time base, β̂, σ and validity per sample."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ConfigError
from ..observers.base import Estimate
from ..signals.recording import Recording

#: Columns of an estimate file (units in the names).
COLUMNS = ("recording", "t_s", "beta_hat_rad", "sigma_rad", "valid")


def estimates_frame(recordings: Sequence[Recording], estimates: Sequence[Estimate]) -> pd.DataFrame:
    frames = []
    for rec, est in zip(recordings, estimates, strict=True):
        sigma = est.sigma_rad if est.sigma_rad is not None else np.full(len(est), np.nan)
        d = {"recording": rec.meta.name, "t_s": est.t_s, "beta_hat_rad": est.beta_rad,
             "sigma_rad": sigma, "valid": np.asarray(est.valid, dtype=bool)}
        if "beta_ref_rad" in rec:
            d["beta_ref_rad"] = rec["beta_ref_rad"]
        for k, v in est.diagnostics.items():
            if np.shape(v) == (len(est),):
                d[f"diag_{k}"] = v
        frames.append(pd.DataFrame(d))
    return pd.concat(frames, ignore_index=True)


def write_estimates(recordings: Sequence[Recording], estimates: Sequence[Estimate],
                    path: str | Path) -> Path:
    """Write estimates as Parquet (``.parquet``) or CSV (``.csv``), full float64 precision."""
    p = Path(path)
    df = estimates_frame(recordings, estimates)
    p.parent.mkdir(parents=True, exist_ok=True)
    if p.suffix.lower() == ".parquet":
        df.to_parquet(p, index=False)
    elif p.suffix.lower() == ".csv":
        df.to_csv(p, index=False, float_format="%.17g")
    else:
        raise ConfigError(f"output {p}: use a .parquet or .csv file name")
    return p


def read_estimates(path: str | Path) -> pd.DataFrame:
    p = Path(path)
    return pd.read_parquet(p) if p.suffix.lower() == ".parquet" else pd.read_csv(p)
