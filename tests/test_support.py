"""Few labels: the first N seconds of labelled driving, folds of whole drives, and the hybrids'
correction gain toward their physics core chosen on drives held out of their training (never on
scored drives): the TCN's filter, the MLP's and GRU's ``physics_core="ekf-dbm"``."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import turning_recording
from sideslip.errors import ConfigError
from sideslip.evaluation.protocol import run_transfer
from sideslip.evaluation.split import first_labelled, split_recordings
from sideslip.observers import Monitored, load_observer, make_observer, stream
from sideslip.observers.learned.support import (
    TWIN_CAR_KEY,
    best_gain,
    drive_folds,
    drive_of,
    held_out_unit,
)
from sideslip.vehicle.presets import get_vehicle

VEH = get_vehicle("stadtpilot-a6")  # the vehicle of turning_recording
SMALL = {"preset": "quick", "progress": False, "channels": 8, "dilations": (1, 2, 4),
         "head": (8,), "window_len": 64, "ekf": {"fit_max_evals": 20}}
#: Small hybrids of each kind with their physics core (the TCN's is built in).
CORED = {
    "hybrid-tcn": SMALL,
    "hybrid-mlp": {"preset": "quick", "progress": False, "epochs": 4, "stage1": (8, 8),
                   "stage2": (8,), "physics_core": "ekf-dbm", "ekf": {"fit_max_evals": 20}},
    "hybrid-gru": {"preset": "quick", "progress": False, "epochs": 3, "hidden": 8,
                   "projection": 8, "head": (8,), "physics_core": "ekf-dbm",
                   "ekf": {"fit_max_evals": 20}},
}


def _drive(seed: int, n: int = 1500):
    return turning_recording(n=n, seed=seed, name=f"drive{seed}", v_mps=10.0 + 2.0 * seed,
                             amplitude_rad=0.05)


def test_first_labelled_takes_the_drives_in_order_until_the_budget():
    drives = [_drive(s, n=1000) for s in range(3)]  # 50 Hz: 20 s each, all moving
    dt = float(np.diff(drives[0].t_s)[0])
    got = first_labelled(drives, 30.0)
    assert [drive_of(r) for r in got] == ["drive0", "drive1"]
    assert len(got[0]) == 1000 and abs(len(got[1]) * dt - 10.0) <= dt
    assert got[1].meta.name == "drive1[first 30 s]"
    assert first_labelled(drives, 20.0)[0] is drives[0]
    # samples without a usable reference do not count toward the budget
    beta = drives[0]["beta_ref_rad"].copy()
    beta[:500] = np.nan
    half = drives[0].with_channels(beta_ref_rad=beta)
    got = first_labelled([half, drives[1]], 15.0)
    assert len(got) == 2 and abs(len(got[1]) * dt - 5.0) <= dt
    with pytest.raises(ConfigError, match="only 60.0 s of labelled driving"):
        first_labelled(drives, 90.0)
    with pytest.raises(ConfigError, match="positive"):
        first_labelled(drives, 0.0)


def test_drive_folds_keep_each_drive_whole_and_balance_the_samples():
    recs = [_drive(s, n=600 + 100 * s) for s in range(5)]
    pieces = [p for p in split_recordings(recs).train]
    folds = drive_folds(pieces, 3)
    assert len(folds) == 3 and sorted(i for f in folds for i in f) == list(range(len(pieces)))
    owner = {drive_of(pieces[i]): k for k, f in enumerate(folds) for i in f}
    for k, f in enumerate(folds):
        assert all(owner[drive_of(pieces[i])] == k for i in f)  # a drive in one fold only
    sizes = [sum(len(pieces[i]) for i in f) for f in folds]
    assert max(sizes) < 2 * min(sizes)
    assert len(drive_folds(pieces[:1], 3)) == 1  # one drive: one fold (nothing to hold out)


def test_a_twin_of_several_cars_is_held_out_car_by_car():
    """Drives of one randomised twin car share its plant: the folds keep each car whole."""
    recs = []
    for s in range(6):  # six drives, two per car
        r = _drive(s, n=6000)
        recs.append(r.with_channels(r.meta.replace(name=f"car{s // 2}:{r.meta.name}",
                                                   extra=((TWIN_CAR_KEY, str(s // 2)),))))
    pieces = split_recordings(recs).train
    folds = drive_folds(pieces, 3)
    assert len(folds) == 3
    cars = [{held_out_unit(pieces[i]) for i in f} for f in folds]
    assert sorted(c for f in cars for c in f) == ["car 0", "car 1", "car 2"]  # one car a fold
    assert all(len({drive_of(pieces[i]) for i in f}) == 2 for f in folds)  # both its drives


def test_best_gain_is_the_least_absolute_error_shrinkage():
    rng = np.random.default_rng(0)
    delta = rng.normal(0.0, 0.01, 4000)
    assert best_gain(delta, delta) == 1.0  # a correction that is right: kept
    assert best_gain(delta, 2.0 * delta) == 0.5  # twice too strong: halved
    assert best_gain(delta, rng.normal(0.0, 0.01, 4000)) == 0.0  # unrelated: dropped
    assert best_gain(delta, np.zeros(4000)) == 0.0  # no correction: ties go to the core


@pytest.fixture(scope="module", params=sorted(CORED))
def transfer(request):
    """A hybrid with its physics core and automatic gain, fitted on four drives and scored
    on two others; and the same with the scored drives' references replaced."""
    train = [_drive(s) for s in range(4)]
    scored = [_drive(s) for s in (7, 8)]
    changed = [r.with_channels(beta_ref_rad=np.full(len(r), 0.3)) for r in scored]
    out = []
    for sc in (scored, changed):
        obs = make_observer(request.param, VEH, **CORED[request.param])
        res = run_transfer(obs, train, sc)
        out.append((obs, res))
    return out


@pytest.mark.slow
def test_the_gain_is_cross_fitted_on_whole_training_drives(transfer):
    (obs, res), _ = transfer
    info = obs.describe()
    assert 0.0 <= info["correction_gain"] <= 1.0
    assert info["correction_gain_chosen"].startswith("cross-fitted: 3 folds of whole")
    assert len(obs._crossfit) == 3
    for copy, held in obs._crossfit:
        assert copy._gain == info["correction_gain"]
        # fitted through the public fit, seeing the inputs as the observer does: with the
        # input monitor's limits of all its training drives, not unfitted ones
        assert copy.monitor_thresholds is obs.monitor_thresholds
        assert copy._sigma_note == "not calibrated (fitted with calibrate=False)"
        held_drives = {drive_of(p) for p in held}
        trained = set(copy.describe()["drives"])
        assert trained and not held_drives & trained
        assert trained | held_drives == set(info["drives"])
    # σ's scale rests on those whole held-out drives (a short validation part)
    assert "out-of-fold" in obs.describe()["sigma"]["note"]
    assert res.scenarios["overall"].n > 0


@pytest.mark.slow
def test_nothing_is_chosen_on_the_scored_drives(transfer):
    (a, ra), (b, rb) = transfer
    assert a.describe()["correction_gain"] == b.describe()["correction_gain"]
    for (k, x), (_, y) in zip(sorted(a._get_state()[0].items()),
                              sorted(b._get_state()[0].items()), strict=True):
        assert np.array_equal(x, y), k
    assert a._core_state()["ekf_params"] == b._core_state()["ekf_params"]  # the core's fit
    assert a.sigma_model.to_dict() == b.sigma_model.to_dict()
    assert ra.scenarios["overall"].mae_mrad != rb.scenarios["overall"].mae_mrad


def test_one_drive_chooses_the_gain_on_its_validation_part_or_keeps_it(monkeypatch):
    """No second drive to hold out: the gain from the validation part where it is long
    enough (here: the threshold lowered), else 1, and the observer says which."""
    import sideslip.observers.learned.support as tcn

    sp = split_recordings([_drive(3, n=9000)])  # six blocks: one of them validation
    monkeypatch.setattr(tcn, "MIN_HELD_OUT_SAMPLES", 100)
    obs = make_observer("hybrid-tcn", VEH, **SMALL).fit(sp.train, sp.validation)
    info = obs.describe()
    assert info["correction_gain_chosen"].startswith("chosen on the validation part")
    assert 0.0 <= info["correction_gain"] <= 1.0 and not obs._crossfit
    monkeypatch.setattr(tcn, "MIN_HELD_OUT_SAMPLES", 10**9)
    obs = make_observer("hybrid-tcn", VEH, **SMALL).fit(sp.train, sp.validation)
    assert obs.describe()["correction_gain"] == 1.0
    assert obs.describe()["correction_gain_chosen"].startswith("1: too few drives")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["hybrid-mlp", "hybrid-gru"])
def test_a_physics_core_is_the_ekf_plus_the_shrunk_correction(name, tmp_path):
    """β̂ = β̂_EKF + g·(β̂_net − β̂_EKF): g = 0 is the EKF fitted on the same drives, g = 1 the
    network alone; streaming equals batch (also monitored) and the artifact keeps the
    filter and the gain; a streamed fit and an export say they cannot."""
    train = [_drive(s) for s in range(3)]
    rec = _drive(9, n=600)
    cfg = {**CORED[name], "correction_gain": 0.4}
    obs = make_observer(name, VEH, **cfg).fit(train)
    plain = make_observer(name, VEH, **{**cfg, "physics_core": None}).fit(train)
    ekf = make_observer("ekf-dbm", VEH, fit_max_evals=20).fit(train)
    est, net = obs.estimate(rec), plain.estimate(rec)
    core = ekf.estimate(rec).beta_rad
    np.testing.assert_array_equal(est.diagnostics["ekf_beta_rad"], core)
    np.testing.assert_allclose(est.beta_rad, core + 0.4 * (net.beta_rad - core),
                               rtol=0, atol=1e-15)
    assert obs.describe()["correction_gain_chosen"] == "configured (correction_gain)"
    assert not plain.has_physics_core and "correction_gain" not in plain.describe()
    for o in (obs, Monitored(obs)):
        batch, streamed = o.estimate(rec), stream(o, rec)
        np.testing.assert_allclose(streamed.beta_rad, batch.beta_rad, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(streamed.valid, batch.valid)
        np.testing.assert_allclose(streamed.sigma_rad, batch.sigma_rad, rtol=1e-12)
    loaded = load_observer(obs.save(tmp_path / "m.sideslip"))
    np.testing.assert_array_equal(loaded.estimate(rec).beta_rad, est.beta_rad)
    assert loaded.describe()["correction_gain"] == 0.4
    with pytest.raises(ConfigError, match="physics_core"):
        obs.export_description()
    with pytest.raises(ConfigError, match="physics_core must be"):
        make_observer(name, VEH, physics_core="kalman")
    with pytest.raises(ConfigError, match="correction_gain must be"):
        make_observer(name, VEH, physics_core="ekf-dbm", correction_gain=1.5)


@pytest.mark.slow
def test_capacity_auto_chooses_the_size_on_whole_held_out_drives(monkeypatch, tmp_path):
    """``capacity="auto"``: each candidate size cross-fitted on folds of whole training
    drives; the one with the lowest out-of-fold error is trained, and the gain reuses its
    copies. With one drive there is nothing to hold out: the configured size, said so."""
    import re

    import sideslip.observers.learned.tcn as tcn

    monkeypatch.setattr(tcn, "CAPACITIES", {"tiny": {"channels": 2, "head": (2,)},
                                            "small": {"channels": 8, "head": (8,)}})
    train = [_drive(s, n=600) for s in range(3)]
    obs = make_observer("hybrid-tcn", VEH, **{**SMALL, "capacity": "auto"})
    obs.fit(train, None)
    info = obs.describe()
    how = info["capacity_chosen"]
    errs = {k: float(v) for k, v in re.findall(r"(tiny|small) ([0-9.]+) mrad", how)}
    assert set(errs) == {"tiny", "small"}, how
    chosen = how.split(":")[0]
    assert chosen == min(errs, key=lambda k: errs[k])
    width = tcn.CAPACITIES[chosen]["channels"]
    assert obs.config.channels == width and obs.model.convs[0].out_channels == width
    assert info["correction_gain_chosen"].startswith("cross-fitted: 3 folds")
    assert all(c.config.channels == width for c, _ in obs._crossfit)
    # the chosen size is the model's: saved and loaded, the same estimates
    again = load_observer(obs.save(tmp_path / "auto.sideslip"))
    rec = _drive(9, n=600)
    np.testing.assert_array_equal(again.estimate(rec).beta_rad, obs.estimate(rec).beta_rad)
    one = make_observer("hybrid-tcn", VEH, **{**SMALL, "capacity": "auto"})
    one.fit([_drive(3, n=600)], None)
    assert one.describe()["capacity_chosen"].startswith("as configured: not chosen")
    assert one.config.channels == SMALL["channels"]
