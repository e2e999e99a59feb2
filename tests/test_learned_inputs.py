"""Learned observers on the channels a log has: the automatic input rule, explicit ``inputs``,
refusal of a log that lacks an input, the GRU's β̇_kin without a_x, and today's default."""

import numpy as np
import pytest
import torch
from tests.conftest import turning_recording

from sideslip.artifacts import load_artifact
from sideslip.errors import ArtifactError, ChannelMissingError, ConfigError
from sideslip.observers import (
    Monitored,
    kinematic_sideslip_for,
    load_observer,
    make_observer,
    stream,
)
from sideslip.signals import Recording
from sideslip.signals.schema import PAPER_INPUTS, WHEEL_SPEEDS, check_inputs, input_channels
from sideslip.vehicle import get_vehicle

VEHICLE = "stadtpilot-a6"
MLP = dict(preset="quick", epochs=25, progress=False)
GRU = dict(preset="quick", hidden=16, projection=16, head=(8,), chunk_len=50, epochs=40,
           lr=1e-2, progress=False)
NO_AX = ("ay_mps2", "yaw_rate_radps", *WHEEL_SPEEDS, "steer_angle_rad")
SPEED_ONLY = ["ay_mps2", "yaw_rate_radps", "speed_mps", "steer_angle_rad"]


def _with_speed(rec: Recording) -> Recording:
    """The log with a ``speed_mps`` channel besides its wheel speeds (as a CAN export has)."""
    return rec.with_channels(speed_mps=0.5 * (rec["wheel_speed_rl_mps"]
                                              + rec["wheel_speed_rr_mps"]))


def _logs(seed: int = 0) -> list[Recording]:
    return [_with_speed(turning_recording(n=1500, seed=seed, name="a")),
            _with_speed(turning_recording(n=1000, seed=seed + 1, name="b", v_mps=12.0,
                                          period_s=6.0))]


def _no_ax(recs: list[Recording]) -> list[Recording]:
    return [r.without("ax_mps2") for r in recs]


def _mae_mrad(beta: np.ndarray, rec: Recording, skip: int = 0) -> float:
    return float(np.mean(np.abs(beta - rec["beta_ref_rad"])[skip:])) * 1e3


def _kin_mae_mrad(rec: Recording, skip: int = 0) -> float:
    beta_kin = kinematic_sideslip_for(get_vehicle(VEHICLE), rec["steer_angle_rad"])
    return _mae_mrad(beta_kin, rec, skip)


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.fixture(scope="module")
def no_ax_models():
    recs = _no_ax(_logs())
    return {"hybrid-mlp": make_observer("hybrid-mlp", VEHICLE, **MLP).fit(recs),
            "hybrid-gru": make_observer("hybrid-gru", VEHICLE, **GRU).fit(recs)}


@pytest.fixture(scope="module")
def speed_model():
    obs = make_observer("hybrid-mlp", VEHICLE, inputs=SPEED_ONLY, **MLP)
    return obs.fit(_logs())


# ---------------------------------------------------------------- the rule in the schema
def test_automatic_rule_takes_the_paper_vector_else_what_the_log_has():
    assert input_channels(PAPER_INPUTS) == PAPER_INPUTS
    assert input_channels((*PAPER_INPUTS, "speed_mps")) == PAPER_INPUTS
    assert input_channels([c for c in PAPER_INPUTS if c != "ax_mps2"]) == NO_AX
    assert input_channels(["steer_angle_rad", "speed_mps", "ay_mps2", "yaw_rate_radps",
                           "wheel_speed_fl_mps"]) == ("ay_mps2", "yaw_rate_radps", "speed_mps",
                                                      "steer_angle_rad")
    assert input_channels(["steer_angle_rad", "speed_mps"]) == ("speed_mps", "steer_angle_rad")
    with pytest.raises(ChannelMissingError, match="steer_angle_rad"):
        input_channels(["ax_mps2", "ay_mps2", "speed_mps"])
    with pytest.raises(ChannelMissingError, match="speed"):
        input_channels(["ay_mps2", "steer_angle_rad", "wheel_speed_fl_mps"])


@pytest.mark.parametrize("inputs, match", [
    ("ay_mps2,steer_angle_rad,speed_mps", "list of channel names"),
    (["ay_mps", "steer_angle_rad", "speed_mps"], r"'ay_mps' is not a channel.*ay_mps2"),
    (["beta_ref_rad", "steer_angle_rad", "speed_mps"], "'beta_ref_rad' is a reference"),
    (["t_s", "steer_angle_rad", "speed_mps"], "'t_s' is a time"),
    (["ay_mps2", "ay_mps2", "steer_angle_rad", "speed_mps"], "ay_mps2 given more than once"),
    (["ay_mps2", "speed_mps"], r"steer_angle_rad(, yaw_rate_radps)? missing"),
    (["ay_mps2", "steer_angle_rad", "wheel_speed_fl_mps"], "no speed"),
])
def test_explicit_inputs_are_validated_by_name(inputs, match):
    for name in ("hybrid-mlp", "hybrid-mlp-stage1", "hybrid-gru"):
        with pytest.raises(ConfigError, match=match):
            make_observer(name, VEHICLE, inputs=inputs)


def test_the_gru_needs_ay_and_yaw_rate_for_its_rate_input():
    with pytest.raises(ConfigError, match="hybrid-gru.*yaw_rate_radps missing"):
        make_observer("hybrid-gru", VEHICLE, inputs=["ay_mps2", "speed_mps", "steer_angle_rad"])
    recs = [r.without("yaw_rate_radps") for r in _logs()]
    with pytest.raises(ChannelMissingError, match="hybrid-gru: the training logs lack "
                                                  "yaw_rate_radps"):
        make_observer("hybrid-gru", VEHICLE, **GRU).fit(recs)
    # the MLP does without
    obs = make_observer("hybrid-mlp", VEHICLE, inputs=["speed_mps", "steer_angle_rad"])
    assert obs.input_channels() == ("speed_mps", "steer_angle_rad")
    assert check_inputs(["steer_angle_rad", *WHEEL_SPEEDS]) == ("steer_angle_rad", *WHEEL_SPEEDS)


# ---------------------------------------------------------------- a log without ax
@pytest.mark.parametrize("name", ["hybrid-mlp", "hybrid-gru"])
def test_trains_and_estimates_on_a_log_without_ax(no_ax_models, name):
    obs = no_ax_models[name]
    assert obs.input_channels() == NO_AX
    info = obs.describe()
    assert info["channels"] == list(NO_AX)
    assert info["inputs_chosen"] == ("automatic: the paper's measurement vector without "
                                    "ax_mps2 (not in the training logs)")
    assert "inputs" not in obs.get_config()  # automatic: nothing configured
    rec = turning_recording(n=1500, seed=10).without("ax_mps2")
    beta = obs.estimate(rec).beta_rad
    # β_ref = β_kin − 0.004·ay: the network learns the correction the kinematic model lacks
    skip = 25
    assert _kin_mae_mrad(rec, skip) > 4.0
    assert _mae_mrad(beta, rec, skip) < 0.35 * _kin_mae_mrad(rec, skip)
    for o in (obs, Monitored(obs)):
        batch, streamed = o.estimate(rec), stream(o, rec)
        np.testing.assert_allclose(streamed.beta_rad, batch.beta_rad, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(streamed.valid, batch.valid)
    # a log that has ax as well: ax is not read, the numbers are the same
    full = turning_recording(n=1500, seed=10)
    np.testing.assert_array_equal(obs.estimate(full).beta_rad, beta)


def test_training_logs_missing_ax_in_one_drive_train_without_it():
    recs = _logs()
    obs = make_observer("hybrid-mlp", VEHICLE, preset="quick", epochs=1, progress=False)
    obs.fit([recs[0], recs[1].without("ax_mps2")])
    assert obs.input_channels() == NO_AX
    assert obs.describe()["inputs_chosen"].endswith(
        "(missing in 1 of 2 training recordings: b)")


def test_gru_rate_without_ax_drops_the_ax_term(no_ax_models):
    """β̇_kin = a_y cos β_kin / max(v, 3 m/s) − ψ̇ without a_x (written out here), within
    |a_x sin β_kin| / v of the full kinematic rate."""
    obs = no_ax_models["hybrid-gru"]
    rec = turning_recording(n=600, seed=11, v_mps=14.0)
    n = len(rec)
    ax = 2.0 * np.sin(np.arange(n) / 40.0)  # braking and accelerating up to 2 m/s²
    rec = rec.with_channels(ax_mps2=ax)
    beta_kin = kinematic_sideslip_for(get_vehicle(VEHICLE), rec["steer_angle_rad"])
    v = np.maximum(np.mean([rec["wheel_speed_fl_mps"], rec["wheel_speed_fr_mps"]], axis=0), 3.0)
    expected = rec["ay_mps2"] * np.cos(beta_kin) / v - rec["yaw_rate_radps"]
    rate = obs.estimate(rec).diagnostics["beta_dot_kin_radps"]
    np.testing.assert_allclose(rate, expected, rtol=0, atol=1e-15)
    full = expected - ax * np.sin(beta_kin) / v
    gap = np.abs(rate - full)
    assert np.all(gap <= np.abs(ax * np.sin(beta_kin)) / v + 1e-15) and gap.max() > 1e-4


# ---------------------------------------------------------------- explicit inputs
def test_explicit_inputs_are_honoured(speed_model):
    obs = speed_model
    assert obs.input_channels() == tuple(SPEED_ONLY)
    assert obs.get_config()["inputs"] == SPEED_ONLY
    assert obs.describe()["inputs_chosen"].startswith("explicit")
    desc = obs.export_description()
    assert desc.channels == tuple(SPEED_ONLY) and desc.inputs.mean.shape == (5,)
    np.testing.assert_array_equal(desc.speed_weights, [0.0, 0.0, 1.0, 0.0])
    rec = _with_speed(turning_recording(n=800, seed=12))
    beta = obs.estimate(rec).beta_rad
    assert _mae_mrad(beta, rec) < 0.35 * _kin_mae_mrad(rec)
    # channels outside the inputs are not read: other ax and wheel speeds, same numbers;
    # another ay, other numbers
    other = rec.with_channels(ax_mps2=rec["ax_mps2"] + 1.0,
                              **{w: rec[w] * 1.1 for w in WHEEL_SPEEDS})
    np.testing.assert_array_equal(obs.estimate(other).beta_rad, beta)
    np.testing.assert_array_equal(obs.estimate(other.without(*WHEEL_SPEEDS, "ax_mps2")).beta_rad,
                                  beta)
    assert not np.array_equal(obs.estimate(rec.with_channels(ay_mps2=rec["ay_mps2"] * 1.1))
                              .beta_rad, beta)
    for o in (obs, Monitored(obs)):
        batch, streamed = o.estimate(other), stream(o, other)
        np.testing.assert_allclose(streamed.beta_rad, batch.beta_rad, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(streamed.valid, batch.valid)


def test_explicit_inputs_keep_their_order():
    order = ["steer_angle_rad", "speed_mps", "yaw_rate_radps", "ay_mps2"]
    obs = make_observer("hybrid-gru", VEHICLE, inputs=order, **{**GRU, "epochs": 1})
    obs.fit(_logs())
    assert obs.input_channels() == tuple(order)
    # β̇_kin reads the configured speed (speed_mps, here 3 % above the wheels) and no a_x
    rec = turning_recording(n=300, seed=15)
    rec = rec.with_channels(speed_mps=1.03 * rec["wheel_speed_rl_mps"])
    beta_kin = kinematic_sideslip_for(get_vehicle(VEHICLE), rec["steer_angle_rad"])
    expected = rec["ay_mps2"] * np.cos(beta_kin) / rec["speed_mps"] - rec["yaw_rate_radps"]
    np.testing.assert_allclose(obs.estimate(rec).diagnostics["beta_dot_kin_radps"], expected,
                               rtol=0, atol=1e-15)


def test_a_training_log_without_a_configured_input_is_refused_by_name():
    obs = make_observer("hybrid-mlp", VEHICLE, inputs=list(PAPER_INPUTS), **MLP)
    recs = _logs()
    with pytest.raises(ChannelMissingError, match=r"b lacks ax_mps2"):
        obs.fit([recs[0], recs[1].without("ax_mps2")])


def test_explicit_inputs_survive_the_artifact(speed_model, tmp_path):
    path = speed_model.save(tmp_path / "mlp.safetensors")
    assert load_artifact(path).channels == SPEED_ONLY
    loaded = load_observer(path)
    assert loaded.input_channels() == tuple(SPEED_ONLY)
    assert loaded.get_config() == speed_model.get_config()
    rec = _with_speed(turning_recording(n=300, seed=13))
    np.testing.assert_array_equal(loaded.estimate(rec).beta_rad,
                                  speed_model.estimate(rec).beta_rad)


# ---------------------------------------------------------------- refusing a log
@pytest.mark.parametrize("drop", ["speed_mps", "yaw_rate_radps"])
def test_a_log_lacking_an_input_is_refused_by_name(speed_model, no_ax_models, drop):
    rec = _with_speed(turning_recording(n=200, seed=14)).without(drop)
    for obs in (speed_model, no_ax_models["hybrid-gru"]):
        if drop not in obs.input_channels():
            continue
        for o in (obs, Monitored(obs)):
            with pytest.raises(ArtifactError, match=f"this log lacks {drop}"):
                o.estimate(rec)
            o.reset()
            with pytest.raises(ArtifactError, match=f"t=0.000 s: .*lacks {drop}"):
                o.step(rec.sample(0))


def test_a_no_ax_model_refuses_a_log_without_wheel_speeds(no_ax_models, tmp_path):
    loaded = load_observer(no_ax_models["hybrid-mlp"].save(tmp_path / "m.safetensors"))
    rec = _with_speed(turning_recording(n=200)).without(*WHEEL_SPEEDS)
    with pytest.raises(ArtifactError, match="lacks wheel_speed_fl_mps, wheel_speed_fr_mps"):
        loaded.estimate(rec)


# ---------------------------------------------------------------- today's default
@pytest.mark.parametrize("name", ["hybrid-mlp", "hybrid-mlp-stage1", "hybrid-gru"])
def test_the_default_on_a_full_log_is_the_paper_vector_to_the_bit(name, tmp_path):
    recs = [turning_recording(n=1200, seed=0, name="a"),
            turning_recording(n=800, seed=1, name="b", v_mps=11.0)]
    kw = {**(GRU if name == "hybrid-gru" else MLP), "epochs": 2}
    plain = make_observer(name, VEHICLE, **kw).fit(recs)
    auto = make_observer(name, VEHICLE, inputs=None, **kw).fit(recs)
    listed = make_observer(name, VEHICLE, inputs=list(PAPER_INPUTS), **kw).fit(recs)
    assert plain.input_channels() == auto.input_channels() == listed.input_channels() \
        == PAPER_INPUTS
    assert plain.describe()["inputs_chosen"] == "automatic: the paper's measurement vector"
    # the configuration of a default observer is what it was before the key existed
    assert "inputs" not in plain.get_config() and plain.get_config() == auto.get_config()
    assert "inputs" not in load_artifact(plain.save(tmp_path / "a.safetensors")).config
    rec = turning_recording(n=500, seed=5)
    ref = plain.estimate(rec)
    for other in (auto, listed):
        est = other.estimate(rec)
        np.testing.assert_array_equal(est.beta_rad, ref.beta_rad)
        np.testing.assert_array_equal(est.valid, ref.valid)
