"""Error metrics. The paper's metric is the mean absolute error in mrad (Section VI)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..units import DEG_PER_RAD


@dataclass(frozen=True)
class ErrorStats:
    """Error statistics of β̂ − β_ref over ``n`` samples (NaN where ``n`` is 0)."""

    mae_mrad: float
    rmse_mrad: float
    max_mrad: float
    bias_mrad: float
    n: int

    @property
    def mae_deg(self) -> float:
        return self.mae_mrad * 1e-3 * DEG_PER_RAD

    @property
    def rmse_deg(self) -> float:
        return self.rmse_mrad * 1e-3 * DEG_PER_RAD

    @property
    def max_deg(self) -> float:
        return self.max_mrad * 1e-3 * DEG_PER_RAD

    def to_dict(self) -> dict[str, float | int | None]:
        d = asdict(self)
        d.update(mae_deg=self.mae_deg, rmse_deg=self.rmse_deg, max_deg=self.max_deg)
        # JSON has no NaN: an empty scenario is null
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}


def error_stats(error_rad: ArrayLike) -> ErrorStats:
    """MAE, RMSE, max |e| and mean e (bias) of an error array in rad, reported in mrad."""
    e = np.asarray(error_rad, dtype=np.float64)
    if e.size == 0:
        nan = float("nan")
        return ErrorStats(nan, nan, nan, nan, 0)
    a = np.abs(e)
    return ErrorStats(
        mae_mrad=float(a.mean() * 1e3),
        rmse_mrad=float(np.sqrt(np.mean(e * e)) * 1e3),
        max_mrad=float(a.max() * 1e3),
        bias_mrad=float(e.mean() * 1e3),
        n=int(e.size),
    )
