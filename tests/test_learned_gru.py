"""The hybrid GRU observer (Graber et al. 2019): learning, streaming, artifacts, chunks."""

import numpy as np
import pytest
from tests.conftest import turning_recording

from sideslip.errors import ArtifactError
from sideslip.observers import (
    Monitored,
    kinematic_sideslip_for,
    load_observer,
    make_observer,
    stream,
)
from sideslip.observers.learned.features import rate_input
from sideslip.training.sequences import SequenceData, make_chunks
from sideslip.vehicle import get_vehicle

VEHICLE = "stadtpilot-a6"
SMALL = dict(preset="quick", hidden=16, projection=16, head=(8,), chunk_len=50,
             progress=False)


def _train_recs():
    return [turning_recording(n=1500, seed=0, name="a"),
            turning_recording(n=1000, seed=1, name="b", v_mps=12.0, period_s=6.0)]


@pytest.fixture(scope="module")
def trained():
    obs = make_observer("hybrid-gru", VEHICLE, **{**SMALL, "epochs": 40, "lr": 1e-2})
    return obs.fit(_train_recs(), [turning_recording(n=500, seed=2, name="val")])


def test_learns_the_correction_to_the_kinematic_model(trained):
    rec = _train_recs()[0]
    kin = np.abs(kinematic_sideslip_for(get_vehicle(VEHICLE), rec["steer_angle_rad"])
                 - rec["beta_ref_rad"])
    err = np.abs(trained.estimate(rec).beta_rad - rec["beta_ref_rad"])
    assert np.mean(err[25:]) < 0.35 * np.mean(kin[25:])
    assert trained.history.train_loss[-1] < 0.1 * trained.history.train_loss[0]


def test_streaming_equals_batch_and_carries_the_hidden_state(trained):
    rec = turning_recording(n=300, seed=5)
    for obs in (trained, Monitored(trained)):
        batch = obs.estimate(rec)
        streamed = stream(obs, rec)
        np.testing.assert_allclose(streamed.beta_rad, batch.beta_rad, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(streamed.valid, batch.valid)
        # the first warm-up steps after a reset are flagged, the rest is valid
        assert not batch.valid[:25].any() and batch.valid[25:].all()
    batch = trained.estimate(rec)
    # a recurrent state: the estimate at k depends on earlier samples
    late = trained.estimate(rec.slice(150, 300)).beta_rad
    assert np.max(np.abs(late[:5] - batch.beta_rad[150:155])) > 1e-6


def test_rate_input_is_fed_to_the_network(trained):
    rec = turning_recording(n=200, seed=3)
    est = trained.estimate(rec)
    np.testing.assert_array_equal(est.diagnostics["beta_dot_kin_radps"],
                                  rate_input(rec, get_vehicle(VEHICLE)))
    assert trained.model.projection[0].in_features == len(trained.input_channels()) + 1


def test_training_is_deterministic_by_seed():
    recs = _train_recs()
    a = make_observer("hybrid-gru", VEHICLE, seed=3, **{**SMALL, "epochs": 1}).fit(recs)
    b = make_observer("hybrid-gru", VEHICLE, seed=3, **{**SMALL, "epochs": 1}).fit(recs)
    c = make_observer("hybrid-gru", VEHICLE, seed=4, **{**SMALL, "epochs": 1}).fit(recs)
    r = recs[1]
    np.testing.assert_array_equal(a.estimate(r).beta_rad, b.estimate(r).beta_rad)
    assert not np.array_equal(a.estimate(r).beta_rad, c.estimate(r).beta_rad)


def test_artifact_round_trip_and_rejections(trained, tmp_path):
    path = trained.save(tmp_path / "gru.safetensors")
    loaded = load_observer(path)
    rec = turning_recording(n=300, seed=4)
    np.testing.assert_array_equal(loaded.estimate(rec).beta_rad, trained.estimate(rec).beta_rad)
    assert loaded.get_config() == trained.get_config()
    with pytest.raises(ArtifactError, match="me227-2021"):
        loaded.estimate(rec.with_meta(vehicle="me227-2021"))
    with pytest.raises(ArtifactError, match="trained on channels"):
        loaded.estimate(rec.without("wheel_speed_fl_mps"))
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0x01
    path.write_bytes(bytes(raw))
    with pytest.raises(ArtifactError):
        load_observer(path)


def test_chunks_are_contiguous_and_offsets_move():
    n, f, L = 530, 3, 100
    x = np.arange(n * f, dtype=np.float32).reshape(n, f)
    seq = SequenceData(x, np.arange(n, dtype=np.float32), np.ones(n, dtype=bool))
    short = SequenceData(x[:40], np.arange(40, dtype=np.float32), np.ones(40, dtype=bool))
    rng = np.random.default_rng(0)
    starts = set()
    for _ in range(5):
        xc, yc, mc = make_chunks([seq, short], L, rng)
        assert xc.shape[1:] == (L, f) and yc.shape[1] == L
        long = yc[:-1]
        # each chunk is a contiguous run of the sequence, chunks do not overlap
        np.testing.assert_array_equal(np.diff(long, axis=1), 1.0)
        assert np.all(np.diff(long[:, 0]) == L)
        starts.add(int(long[0, 0]))
        # the short sequence is one chunk, zero-padded and masked out beyond its end
        np.testing.assert_array_equal(mc[-1], np.r_[np.ones(40), np.zeros(L - 40)])
    assert len(starts) > 1
