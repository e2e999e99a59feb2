"""The hybrid MLP observer: learning, determinism, streaming, artifacts, compatibility."""

import json

import numpy as np
import pytest
import torch
from tests.conftest import turning_recording

from sideslip.errors import ArtifactError, ConfigError
from sideslip.observers import (
    Monitored,
    kinematic_sideslip_for,
    load_observer,
    make_observer,
    stream,
)
from sideslip.observers.learned.networks import HybridMLP, load_mlp_spec, mlp_spec
from sideslip.training.config import TrainConfig
from sideslip.training.loop import MLPData, train_mlp, train_mlp_autograd
from sideslip.vehicle import get_vehicle

VEHICLE = "stadtpilot-a6"


def _train_recs():
    return [turning_recording(n=1500, seed=0, name="a"),
            turning_recording(n=1000, seed=1, name="b", v_mps=12.0, period_s=6.0)]


def _mae_mrad(obs, rec):
    return float(np.mean(np.abs(obs.estimate(rec).beta_rad - rec["beta_ref_rad"]))) * 1e3


@pytest.fixture(scope="module")
def trained():
    obs = make_observer("hybrid-mlp", VEHICLE, preset="quick", epochs=25, progress=False)
    return obs.fit(_train_recs(), [turning_recording(n=500, seed=2, name="val")])


def test_overfits_a_tiny_data_set(trained):
    rec = _train_recs()[0]
    kin = float(np.mean(np.abs(kinematic_sideslip_for(get_vehicle(VEHICLE),
                                                       rec["steer_angle_rad"])
                               - rec["beta_ref_rad"]))) * 1e3
    mae = _mae_mrad(trained, rec)
    # β_ref = β_kin − 0.004·ay: the kinematic model is off by several mrad, the net learns it
    assert kin > 4.0
    assert mae < 0.15 * kin
    assert trained.history.train_loss[-1] < 0.05 * trained.history.train_loss[0]
    assert len(trained.history.val_loss) == 25


def test_training_is_deterministic_by_seed():
    recs = _train_recs()
    kw = dict(preset="quick", epochs=2, progress=False)
    a = make_observer("hybrid-mlp", VEHICLE, seed=7, **kw).fit(recs)
    b = make_observer("hybrid-mlp", VEHICLE, seed=7, **kw).fit(recs)
    c = make_observer("hybrid-mlp", VEHICLE, seed=8, **kw).fit(recs)
    np.testing.assert_array_equal(a.estimate(recs[0]).beta_rad, b.estimate(recs[0]).beta_rad)
    assert not np.array_equal(a.estimate(recs[0]).beta_rad, c.estimate(recs[0]).beta_rad)


def test_streaming_equals_batch(trained):
    rec = turning_recording(n=300, seed=5)
    for obs in (trained, Monitored(trained)):
        batch = obs.estimate(rec)
        streamed = stream(obs, rec)
        np.testing.assert_allclose(streamed.beta_rad, batch.beta_rad, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(streamed.valid, batch.valid)


def test_beta_kin_input_is_eq1(trained):
    rec = turning_recording(n=200, seed=3)
    est = trained.estimate(rec)
    np.testing.assert_array_equal(est.diagnostics["beta_kin_rad"],
                                  kinematic_sideslip_for(get_vehicle(VEHICLE),
                                                         rec["steer_angle_rad"]))


def test_artifact_round_trip_gives_identical_predictions(trained, tmp_path):
    path = trained.save(tmp_path / "mlp.safetensors")
    loaded = load_observer(path)
    rec = turning_recording(n=400, seed=4)
    np.testing.assert_array_equal(loaded.estimate(rec).beta_rad, trained.estimate(rec).beta_rad)
    assert loaded.input_channels() == trained.input_channels()
    assert loaded.get_config() == trained.get_config()
    json.dumps(loaded.get_config())


def test_tampered_artifact_is_rejected(trained, tmp_path):
    path = trained.save(tmp_path / "mlp.safetensors")
    raw = bytearray(path.read_bytes())
    raw[-10] ^= 0xFF  # flip bits in the last weights
    path.write_bytes(bytes(raw))
    with pytest.raises(ArtifactError, match="checksum"):
        load_observer(path)


def test_other_channel_set_is_rejected(trained, tmp_path):
    loaded = load_observer(trained.save(tmp_path / "mlp.safetensors"))
    rec = turning_recording(n=200)
    speed_only = rec.with_channels(speed_mps=rec["wheel_speed_rl_mps"],
                                   wheel_speed_fl_mps=None, wheel_speed_fr_mps=None,
                                   wheel_speed_rl_mps=None, wheel_speed_rr_mps=None)
    with pytest.raises(ArtifactError, match="trained on channels"):
        loaded.estimate(speed_only)
    loaded.reset()
    with pytest.raises(ArtifactError, match="trained on channels"):
        loaded.step(speed_only.sample(0))


def test_other_vehicle_is_rejected(trained):
    rec = turning_recording(n=200, vehicle="revs-250lm")
    with pytest.raises(ArtifactError, match="revs-250lm"):
        trained.estimate(rec)


def test_inputs_outside_the_training_envelope_are_flagged(trained):
    rec = turning_recording(n=600, seed=6)
    ay = np.array(rec["ay_mps2"])
    ay[100:120] = 25.0  # ~2.5 g: far outside a training range of ±3.4 m/s²
    bad = rec.with_channels(ay_mps2=ay)
    est = Monitored(trained).estimate(bad)
    assert not est.valid[100:120].any()
    # the envelope check alone (the observer's own validity) clears right after the fault;
    # the shared input monitor keeps flagging while its 2 s ay − v·r average decays below
    # the limit fitted on the clean training drives (here its floor, 0.3 m/s²: about 5 s)
    own = trained.estimate(bad)
    assert not own.valid[100:120].any()
    assert own.valid[:100].all() and own.valid[130:].all()
    assert trained.monitor_thresholds.consistency_mps2 >= 0.3
    assert est.valid[:100].all() and est.valid[450:].all()
    assert est.diagnostics["input_faults"][120:130].any()


def test_statistics_come_from_the_training_split_only():
    train = [turning_recording(n=800, seed=0)]
    val = [turning_recording(n=800, seed=1, v_mps=30.0)]
    a = make_observer("hybrid-mlp", VEHICLE, preset="quick", epochs=1, progress=False)
    a.fit(train, val)
    b = make_observer("hybrid-mlp", VEHICLE, preset="quick", epochs=1, progress=False)
    b.fit(train)
    da, db = a.export_description(), b.export_description()
    np.testing.assert_array_equal(da.inputs.mean, db.inputs.mean)
    np.testing.assert_array_equal(da.inputs.std, db.inputs.std)
    np.testing.assert_array_equal(da.target.std, db.target.std)
    # and they are those of the training samples (β_ref of the usable samples, all usable)
    np.testing.assert_allclose(da.target.mean, [np.mean(train[0]["beta_ref_rad"])], rtol=1e-12)


def test_low_speed_samples_are_not_trained_on():
    rec = turning_recording(n=1000)
    slow = rec.with_channels(vx_ref_mps=np.where(np.arange(1000) < 300, 1.0, rec["vx_ref_mps"]),
                             vy_ref_mps=np.where(np.arange(1000) < 300, 0.0, rec["vy_ref_mps"]))
    obs = make_observer("hybrid-mlp", VEHICLE, preset="quick", epochs=1, progress=False)
    obs.fit([slow])
    assert obs.history.n_train == 700


def test_ablation_observer_and_config():
    obs = make_observer("hybrid-mlp-stage1", VEHICLE, preset="quick", epochs=1, progress=False)
    obs.fit([turning_recording(n=500)])
    assert obs.model.kin_stage == 1 and obs.model.inject_layer == 0
    assert obs.get_config()["kin_stage"] == 1
    with pytest.raises(ConfigError, match="kin_stage"):
        make_observer("hybrid-mlp-stage1", VEHICLE, kin_stage=2)
    with pytest.raises(ConfigError, match="unknown configuration"):
        make_observer("hybrid-mlp", VEHICLE, epochz=3)
    paper = make_observer("hybrid-mlp", VEHICLE).train_config
    assert (paper.epochs, paper.batch_size, paper.weight_decay) == (30, 64, 1e-5)
    assert paper.early_stopping_patience is None


def test_retired_training_kernel_setting():
    """Configurations of earlier versions (artifacts) may name the MLP training kernel: the
    compiled one is accepted and dropped, the removed NumPy loop is refused clearly."""
    obs = make_observer("hybrid-mlp", VEHICLE, preset="quick", mlp_kernel="numba")
    assert "mlp_kernel" not in obs.get_config()
    assert obs.train_config == make_observer("hybrid-mlp", VEHICLE, preset="quick").train_config
    with pytest.raises(ConfigError, match="mlp_kernel"):
        make_observer("hybrid-mlp", VEHICLE, mlp_kernel="numpy")


@pytest.mark.parametrize("kin_stage", [1, 2])
def test_compiled_loop_equals_autograd_and_torch_adam(kin_stage):
    """The compiled forward/backward + flat Adam computes what autograd + torch Adam do."""
    rng = np.random.default_rng(0)
    # 650 samples: ten full batches and a last one of 10
    x = rng.standard_normal((650, 8))
    data = MLPData.of(x, rng.standard_normal(650), np.tanh(x[:, 0] - x[:, 3]))
    cfg = TrainConfig(epochs=2, batch_size=64, lr=1e-3, weight_decay=1e-2, progress=False)
    torch.manual_seed(0)
    a = HybridMLP(8, kin_stage=kin_stage)
    b = HybridMLP(8, kin_stage=kin_stage)
    b.load_state_dict(a.state_dict())
    init = {k: v.clone() for k, v in a.state_dict().items()}
    chain = mlp_spec(a)
    weights, hist = train_mlp(chain, data, None, cfg, rng=np.random.default_rng(5))
    load_mlp_spec(a, chain.with_weights(weights))
    train_mlp_autograd(b, data, cfg, rng=np.random.default_rng(5))
    for (name, pa), pb in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        np.testing.assert_allclose(pa.numpy(), pb.numpy(), rtol=0, atol=1e-6, err_msg=name)
    moved = max(float((v - init[k]).abs().max()) for k, v in a.state_dict().items())
    assert moved > 1e-3  # the parameters did move (not a vacuous comparison)
    assert len(hist.train_loss) == 2 and hist.best_epoch == 1 and not hist.stopped_early


def test_early_stopping_keeps_the_best_validation_weights():
    train = _train_recs()
    val = [turning_recording(n=500, seed=2, name="val")]
    kw = dict(preset="quick", lr=5e-2, progress=False)
    obs = make_observer("hybrid-mlp", VEHICLE, epochs=12, early_stopping_patience=2,
                        **kw).fit(train, val)
    h = obs.history
    # it did stop early (this set-up overfits at lr 5e-2), two epochs after the best one,
    # and the best epoch is not the last one run: restoring its weights changes the model
    assert h.stopped_early and len(h.val_loss) < 12
    assert h.best_epoch == int(np.argmin(h.val_loss)) == len(h.val_loss) - 3
    # the kept weights are those after the best epoch: the same training stopped there by
    # its epoch count (same seed, same shuffles) ends with the same bits
    short = make_observer("hybrid-mlp", VEHICLE, epochs=h.best_epoch + 1, **kw).fit(train)
    for (name, w), w_short in zip(obs.model.state_dict().items(),
                                  short.model.state_dict().values(), strict=True):
        np.testing.assert_array_equal(w.numpy(), w_short.numpy(), err_msg=name)
    np.testing.assert_array_equal(short.history.train_loss, h.train_loss[:h.best_epoch + 1])
