"""Training building blocks: the kinematic side-slip rate (physics), standardisation,
configuration, thread policy and the grid search."""

import numpy as np
import pytest
import torch
from tests.conftest import turning_recording

from sideslip.errors import ConfigError
from sideslip.evaluation.selection import (
    default_grid,
    grid_points,
    grid_search,
    parse_grid,
)
from sideslip.observers.learned.features import Standardizer, kinematic_sideslip_rate
from sideslip.observers.learned_presets import GRU_PRESETS, MLP_PRESETS, PAPER_GRID
from sideslip.training.config import TrainConfig, resolve
from sideslip.training.loop import thread_limit


def test_rate_is_zero_in_steady_circular_motion_for_any_beta():
    """Constant v, r, β: the acceleration is centripetal, v·r perpendicular to the velocity,
    i.e. a = v·r·(−sin β, cos β) in the body frame, and β̇ must vanish."""
    v, r = 20.0, 0.3
    beta = np.linspace(-0.3, 0.3, 13)
    ax, ay = -v * r * np.sin(beta), v * r * np.cos(beta)
    np.testing.assert_allclose(kinematic_sideslip_rate(ax, ay, r, v, beta), 0.0, atol=1e-14)


def test_rate_matches_the_derivative_of_a_planar_motion():
    """Body velocities vx(t), vy(t), yaw rate r(t): a_x = v̇x − r·vy, a_y = v̇y + r·vx, and
    β = atan2(vy, vx) must have the derivative the formula gives."""
    t = np.linspace(0, 10, 20001)
    vx = 15 + 3 * np.sin(0.4 * t)
    vy = 1.2 * np.sin(0.9 * t) + 0.3
    r = 0.2 * np.cos(0.7 * t)
    dvx, dvy = 1.2 * np.cos(0.4 * t), 1.08 * np.cos(0.9 * t)
    ax, ay = dvx - r * vy, dvy + r * vx
    beta = np.arctan2(vy, vx)
    rate = kinematic_sideslip_rate(ax, ay, r, np.hypot(vx, vy), beta)
    np.testing.assert_allclose(rate[1:-1], np.gradient(beta, t)[1:-1], atol=1e-6)
    small = kinematic_sideslip_rate(ax, ay, r, np.hypot(vx, vy), beta, small_angle=True)
    assert np.max(np.abs(small - rate)) < 0.02 * np.max(np.abs(rate))


def test_rate_speed_guard():
    out = kinematic_sideslip_rate(0.0, 1.5, 0.1, np.array([0.0, 1.0, 3.0, 6.0]), 0.0)
    np.testing.assert_allclose(out, [0.5 - 0.1, 0.5 - 0.1, 0.5 - 0.1, 0.25 - 0.1])


def test_standardizer():
    rng = np.random.default_rng(0)
    x = np.column_stack([rng.normal(5, 2, 1000), np.full(1000, 7.0)])
    s = Standardizer.fit(x)
    xs = s.transform(x)
    np.testing.assert_allclose(xs[:, 0].mean(), 0, atol=1e-12)
    np.testing.assert_allclose(xs[:, 0].std(), 1, atol=1e-12)
    np.testing.assert_array_equal(xs[:, 1], 0.0)  # constant column: no division by zero
    np.testing.assert_allclose(s.inverse(xs), x)
    assert s.inside(xs, 0.0).all()
    out = np.array([[s.hi[0] + 0.5, 0.0], [s.hi[0] + 1.5, 0.0], [0.0, np.nan]])
    np.testing.assert_array_equal(s.inside(out, 1.0), [True, False, False])
    with pytest.raises(ConfigError, match="at least 2"):
        Standardizer.fit(np.zeros((1, 3)))


def test_presets_and_overrides():
    assert MLP_PRESETS["paper"].epochs == 30 and MLP_PRESETS["paper"].batch_size == 64
    assert MLP_PRESETS["paper"].weight_decay == 1e-5
    assert MLP_PRESETS["quick"].epochs < 10 and GRU_PRESETS["quick"].epochs < 10
    cfg = resolve(MLP_PRESETS, "paper", {"epochs": 3, "stage1": (8,)})
    assert cfg.epochs == 3 and cfg.batch_size == 64
    with pytest.raises(ConfigError, match="unknown training preset"):
        resolve(MLP_PRESETS, "fast", {})
    with pytest.raises(ConfigError):
        TrainConfig(epochs=0)


def test_thread_limit_restores():
    before = torch.get_num_threads()
    with thread_limit(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == before


def _tiny():
    train = [turning_recording(n=1200, seed=0), turning_recording(n=800, seed=1, v_mps=11.0)]
    val = [turning_recording(n=600, seed=2, v_mps=13.0)]
    return train, val


GRID = {"stage1": [(4,), (16, 32)], "stage2": [(8,)]}


def test_grid_search_selects_on_validation():
    train, val = _tiny()
    res = grid_search(train, val, GRID, vehicle="stadtpilot-a6",
                      base_config={"preset": "quick", "epochs": 2})
    assert len(res.trials) == len(grid_points(GRID)) == 2
    assert res.best_val_mae_mrad == min(t.val_mae_mrad for t in res.trials)
    assert res.best_params in [t.params for t in res.trials]
    with pytest.raises(ConfigError, match="validation"):
        grid_search(train, [], GRID, vehicle="stadtpilot-a6")


def test_optuna_backend_shares_a_study_through_storage(tmp_path):
    pytest.importorskip("optuna")
    train, val = _tiny()
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    kw = dict(vehicle="stadtpilot-a6", base_config={"preset": "quick", "epochs": 2},
              backend="optuna", storage=storage, study_name="s")
    # two "machines" share one study: each runs one trial, the study holds both
    first = grid_search(train, val, GRID, n_trials=1, **kw)
    second = grid_search(train, val, GRID, n_trials=1, **kw)
    assert len(first.trials) == 1 and len(second.trials) == 2
    assert {tuple(t.params["stage1"]) for t in second.trials} == {(4,), (16, 32)}
    seq = grid_search(train, val, GRID, vehicle="stadtpilot-a6",
                      base_config={"preset": "quick", "epochs": 2})
    assert second.best_params == seq.best_params
    assert second.best_val_mae_mrad == pytest.approx(seq.best_val_mae_mrad, rel=1e-9)


def test_every_learned_observer_has_a_default_grid_of_its_own_keywords():
    """The default grid of each learned observer names only keywords its constructor takes."""
    from sideslip.observers import make_observer, observer_names

    for name in observer_names(learned=True):
        grid = default_grid(name)
        point = {k: v[0] for k, v in grid.items()}
        make_observer(name, "stadtpilot-a6", **point)  # raises for an unknown keyword
    with pytest.raises(ConfigError, match="no default grid"):
        default_grid("kinematic")


def test_parse_grid():
    g = parse_grid("stage1=16-32-64-128,32-64-128; stage2=32-16 ;lr=0.001")
    assert g == {"stage1": [(16, 32, 64, 128), (32, 64, 128)], "stage2": [(32, 16)],
                 "lr": [0.001]}
    assert (16, 32, 64, 128) in PAPER_GRID["stage1"] and (32, 16) in PAPER_GRID["stage2"]
    with pytest.raises(ConfigError, match="KEY=V1"):
        parse_grid("stage1")
