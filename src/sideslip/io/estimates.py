"""The estimate file: per sample, the recording, the time base, β̂, σ and validity.

One row per sample, units in the column names (:data:`COLUMNS`, then ``beta_ref_rad`` where the
recording has a reference and one ``diag_<name>`` column per per-sample diagnostic). Parquet
(``.parquet``) or CSV (``.csv``, full float64 precision). Any object with the fields of
:class:`sideslip.observers.Estimate` can be written (:class:`EstimateColumns`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..errors import ConfigError
from ..signals.recording import Recording

#: Columns of an estimate file (units in the names).
COLUMNS = ("recording", "t_s", "beta_hat_rad", "sigma_rad", "valid")


class EstimateColumns(Protocol):
    """What the writer reads of an estimate (the fields of :class:`sideslip.observers.Estimate`)."""

    @property
    def t_s(self) -> NDArray[np.float64]: ...
    @property
    def beta_rad(self) -> NDArray[np.float64]: ...
    @property
    def sigma_rad(self) -> NDArray[np.float64] | None: ...
    @property
    def valid(self) -> NDArray[np.bool_] | None: ...
    @property
    def diagnostics(self) -> Mapping[str, NDArray[np.float64]]: ...
    def __len__(self) -> int: ...


def estimates_frame(recordings: Sequence[Recording],
                    estimates: Sequence[EstimateColumns]) -> pd.DataFrame:
    """One table of the estimates of ``recordings`` (in order), the columns of the file."""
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


def write_estimates(recordings: Sequence[Recording], estimates: Sequence[EstimateColumns],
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
    """An estimate file written by :func:`write_estimates` (Parquet or CSV) as a table."""
    p = Path(path)
    return pd.read_parquet(p) if p.suffix.lower() == ".parquet" else pd.read_csv(p)


__all__ = ["COLUMNS", "EstimateColumns", "estimates_frame", "read_estimates", "write_estimates"]
