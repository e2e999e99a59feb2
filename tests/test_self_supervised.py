"""The self-supervised loss (:mod:`sideslip.training.self_supervised`) on known truths.

A planar motion written in closed form (speed, side-slip and yaw rate smooth functions of
time, the accelerations derived from them exactly: a_x = v̇_x − r·v_y, a_y = v̇_y + r·v_x) satisfies
the rigid-body identity; its true β leaves a residual of the discretisation only, a β̂ off by a
scale or a drift leaves one of its own size. The low-excitation term vanishes where β = β_kin.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sideslip.errors import ConfigError
from sideslip.training.self_supervised import (
    SSL_COLUMNS,
    SelfSupervision,
    _parts,
    ssl_columns,
)

RATE_HZ = 100.0


def _motion(n: int = 2000) -> dict[str, np.ndarray]:
    t = np.arange(n) / RATE_HZ
    v = 12.0 + 2.0 * np.sin(0.2 * t)
    beta = 0.04 * np.sin(0.9 * t) + 0.01 * np.sin(2.3 * t)
    r = 0.3 * np.sin(0.5 * t)
    dv = 0.4 * np.cos(0.2 * t)
    dbeta = 0.036 * np.cos(0.9 * t) + 0.023 * np.cos(2.3 * t)
    vx, vy = v * np.cos(beta), v * np.sin(beta)
    dvx = dv * np.cos(beta) - v * np.sin(beta) * dbeta
    dvy = dv * np.sin(beta) + v * np.cos(beta) * dbeta
    return {"beta": beta, "v": v, "r": r, "ax": dvx - r * vy, "ay": dvy + r * vx}


def _identity_rms(beta_hat: np.ndarray, m: dict[str, np.ndarray], horizon: int,
                  beta_kin: np.ndarray | None = None) -> tuple[float, float, int]:
    """(RMS of the identity's residual in rad, RMS of β̂ − β_kin where anchored, anchored
    steps) for the estimate β̂ = core (μ = 0)."""
    s = SelfSupervision(anchor_ay_mps2=10.0)  # every step anchored
    bkin = m["beta"] if beta_kin is None else beta_kin
    cols = ssl_columns(beta_hat, m["ay"], m["ax"], m["r"], m["v"], 1.0 / RATE_HZ, bkin,
                       np.zeros_like(beta_hat), s)
    pred = torch.from_numpy(np.concatenate([np.zeros((len(beta_hat), 2), np.float32), cols],
                                           axis=1)[None].astype(np.float64))
    mask = torch.ones((1, len(beta_hat)), dtype=torch.float64)
    e2, ne, k2, nk, _, _ = (float(x) for x in _parts(pred, mask, 1.0, horizon))
    return float(np.sqrt(e2 / ne)), float(np.sqrt(k2 / nk)), int(nk)


def test_the_true_side_slip_satisfies_the_identity_a_wrong_one_does_not() -> None:
    m = _motion()
    h = 50  # 0.5 s
    true_rms, kin_rms, n = _identity_rms(m["beta"], m, h)
    assert true_rms < 2e-4  # the left Riemann sum's error over 0.5 s: a fraction of a mrad
    assert kin_rms == 0.0 and n == len(m["beta"])
    scaled, _, _ = _identity_rms(1.3 * m["beta"], m, h)
    drift = m["beta"] + 0.02 * np.arange(len(m["beta"])) / RATE_HZ  # 20 mrad/s
    drifting, _, _ = _identity_rms(drift, m, h)
    assert scaled > 20 * true_rms
    assert drifting == pytest.approx(0.02 * h / RATE_HZ, rel=0.1)  # the ramp over h steps
    # the anchor measures β̂ − β_kin exactly
    _, kin_off, _ = _identity_rms(m["beta"] + 0.003, m, h, beta_kin=m["beta"])
    assert kin_off == pytest.approx(0.003, rel=1e-6)


def test_slow_and_non_finite_steps_leave_the_identity() -> None:
    m = _motion(400)
    m["v"][100:110] = 1.0  # below min_speed_mps
    m["ay"][300] = np.nan
    s = SelfSupervision()
    cols = ssl_columns(m["beta"], m["ay"], m["ax"], m["r"], m["v"], 1.0 / RATE_HZ, m["beta"],
                       np.zeros(400), s)
    ok = cols[:, SSL_COLUMNS.index("identity_ok")]
    assert not ok[100:110].any() and not ok[300] and ok[:100].all()
    assert np.all(np.isfinite(cols))
    # a window touching a slow step is not scored: the residual is that of the clean windows
    pred = torch.from_numpy(np.concatenate([np.zeros((400, 2), np.float32), cols], axis=1)[None])
    e2, ne, *_ = _parts(pred, torch.ones((1, 400)), 1.0, 20)
    assert int(ne) == (400 - 20) - (10 + 20) - (1 + 20)
    assert float(e2) / float(ne) < 1e-7


def test_settings_are_checked() -> None:
    with pytest.raises(ConfigError, match="horizon_s"):
        SelfSupervision(horizon_s=0.0)
    with pytest.raises(ConfigError, match="weights"):
        SelfSupervision(w_prior=-1.0)
