import json

import numpy as np
import pytest
from tests.conftest import turning_recording

from sideslip.errors import SideslipError
from sideslip.evaluation import error_stats, run_protocol, score, split_recordings
from sideslip.observers import Estimate, KinematicObserver
from sideslip.units import G_MPS2
from sideslip.vehicle import get_vehicle


def test_error_stats_in_mrad():
    s = error_stats(np.array([0.001, -0.003, 0.002]))
    assert s.mae_mrad == pytest.approx(2.0)
    assert s.rmse_mrad == pytest.approx(np.sqrt((1 + 9 + 4) / 3))
    assert s.max_mrad == pytest.approx(3.0)
    assert s.bias_mrad == pytest.approx(0.0)
    assert s.mae_deg == pytest.approx(2e-3 * 180 / np.pi)
    assert error_stats(np.empty(0)).to_dict()["mae_mrad"] is None


class _Constant(KinematicObserver):
    """Always answers β̂ = β_ref + 1 mrad: its MAE is 1 mrad by construction."""

    name = "constant"

    def _estimate(self, recording, faults):
        return Estimate(recording.t_s, recording["beta_ref_rad"] + 1e-3)


def _recs():
    gentle = [turning_recording(n=3000, v_mps=10, amplitude_rad=0.02, seed=i, name=f"g{i}")
              for i in range(5)]
    hard = [turning_recording(n=3000, v_mps=20, amplitude_rad=0.06, seed=i, name=f"h{i}")
            for i in range(5)]
    return gentle + hard


def test_known_error_is_reported_exactly_per_scenario():
    res = run_protocol(_Constant(get_vehicle("stadtpilot-a6")), _recs())
    for s in ("overall", "normal", "dynamic"):
        assert res.scenarios[s].mae_mrad == pytest.approx(1.0)
        assert res.scenarios[s].n > 0
    assert res.scenarios["overall"].n == res.scenarios["normal"].n + res.scenarios["dynamic"].n
    for seg in res.segments:
        assert (seg.scenario == "dynamic") == (seg.max_ay_g > 0.5)
    assert all(b["stats"].mae_mrad == pytest.approx(1.0) for b in res.bins)
    json.dumps(res.to_dict())  # serialisable


def test_low_speed_samples_are_excluded_and_counted():
    rec = turning_recording(n=3000, v_mps=2.0)
    res = run_protocol(KinematicObserver(get_vehicle("stadtpilot-a6")), [rec] * 1, part="all")
    assert res.counts["n_scored"] == 0
    assert res.counts["n_low_speed_excluded"] == 3000


def test_kinematic_error_grows_with_lateral_acceleration():
    # β_ref = β_kin − 0.004·ay in the fixture: the kinematic error is 4 mrad per m/s² of |ay|
    res = run_protocol(KinematicObserver(get_vehicle("stadtpilot-a6")), _recs(), part="all")
    maes = [b["stats"].mae_mrad for b in res.bins]
    assert maes[-1] > maes[0]
    assert res.scenarios["dynamic"].mae_mrad > res.scenarios["normal"].mae_mrad


def test_non_finite_estimate_is_an_error():
    class _Nan(_Constant):
        def _estimate(self, recording, faults):
            b = np.full(len(recording), np.nan)
            return Estimate(recording.t_s, b)

    recs = _recs()
    sp = split_recordings(recs)
    obs = _Nan(get_vehicle("stadtpilot-a6"))
    with pytest.raises(SideslipError, match="non-finite"):
        score("nan", sp, [obs.estimate(r) for r in recs])


def test_dynamic_threshold_is_half_g():
    from sideslip.evaluation import DYNAMIC_AY_MPS2

    assert DYNAMIC_AY_MPS2 == pytest.approx(0.5 * G_MPS2)


# ------------------------------------------------------------------ nothing fitted on scored data
class _Spy(KinematicObserver):
    """The kinematic observer, remembering which recordings it was fitted on."""

    name = "spy"

    def fit(self, train, validation=None):
        self.fitted_on = [r.meta.name for r in train]
        self.validated_on = [r.meta.name for r in validation or ()]
        return super().fit(train, validation)


def test_split_all_fits_nothing_and_says_so():
    from sideslip.observers import make_observer

    ekf = make_observer("ekf-dbm", "stadtpilot-a6", fit_max_evals=20)
    res = run_protocol(ekf, _recs()[:4], part="all")
    assert ekf.fit_info == {}  # the EKF's fit records what it tuned; nothing was
    assert ekf.params == ekf.default_params()
    assert "preset parameters" in res.trained_on and res.to_dict()["trained_on"] == res.trained_on
    assert res.counts["n_guard"] == 0  # every sample is in the scored part
    spy = _Spy(get_vehicle("stadtpilot-a6"))
    run_protocol(spy, _recs()[:2], part="all")
    assert not hasattr(spy, "fitted_on")


def test_split_all_refuses_an_observer_that_must_learn():
    from sideslip.errors import ConfigError
    from sideslip.observers import make_observer

    with pytest.raises(ConfigError, match="nothing may be fitted on them"):
        run_protocol(make_observer("hybrid-mlp", "stadtpilot-a6", preset="quick"), _recs()[:2],
                     part="all")


def test_transfer_fits_on_the_training_drives_only_and_scores_all_of_the_others():
    from sideslip.evaluation import run_transfer

    train = [turning_recording(n=3000, v_mps=12, seed=i, name=f"a{i}") for i in range(4)]
    scored = [turning_recording(n=2000, v_mps=14, seed=10 + i, name=f"b{i}") for i in range(2)]
    spy = _Spy(get_vehicle("stadtpilot-a6"))
    res = run_transfer(spy, train, scored, data="B", train_data="A")
    bases = {n.split("[")[0] for n in spy.fitted_on + spy.validated_on}
    assert bases == {"a0", "a1", "a2", "a3"} and spy.validated_on  # validation carved from A
    # every sample of B is scored (all faster than 3 m/s), none of A
    assert res.counts["n_scored"] == 4000 and res.counts["n_guard"] == 0
    assert {s.recording for s in res.segments} == {"b0", "b1"}
    assert res.part == "all" and res.trained_on.startswith("all of A")


def test_training_and_scoring_splits():
    from sideslip.evaluation import TEST, TRAIN, VALIDATION, scoring_split, training_split

    recs = _recs()
    tr = training_split(recs)
    c = tr.counts()
    assert c["test"] == 0 and c["train"] > 0 and c["validation"] > 0
    parts = np.concatenate([rs.part for rs in tr.recordings])
    assert set(np.unique(parts)) <= {TRAIN, VALIDATION, -1}
    sc = scoring_split(recs)
    assert all((rs.part == TEST).all() for rs in sc.recordings)
    assert sc.counts()["test"] == sum(len(r) for r in recs)
    # the scored blocks keep the protocol's scenarios: 30 s blocks, dynamic above 0.5 g
    res = score("constant", sc, [_Constant(get_vehicle("stadtpilot-a6")).estimate(r)
                                 for r in recs], part="all")
    assert res.scenarios["normal"].n > 0 and res.scenarios["dynamic"].n > 0
    assert res.scenarios["overall"].mae_mrad == pytest.approx(1.0)
