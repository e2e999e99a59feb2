"""The hybrid TCN: mirror symmetry exactly, streaming == batch, its own σ, the causal
receptive field, artifact round trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import turning_recording
from sideslip.evaluation.split import split_recordings
from sideslip.observers import Monitored, load_observer, make_observer, stream
from sideslip.observers.learned.kernels import PackedTCN
from sideslip.observers.learned.networks import HybridTCN, tcn_spec
from sideslip.observers.learned.tcn import ODD_FEATURES, symmetric_standardizer
from sideslip.signals.mirror import mirror_columns, mirror_recording, mirror_rows
from sideslip.signals.recording import Recording
from sideslip.vehicle.presets import get_vehicle

VEH = get_vehicle("stadtpilot-a6")  # the vehicle of turning_recording
SMALL = {"preset": "quick", "progress": False, "channels": 8, "dilations": (1, 2, 4),
         "head": (8,), "window_len": 64, "ekf": {"fit_max_evals": 20},
         "correction_gain": 0.8}  # a gain below 1 exercised (auto: tests/test_support.py)


def _drive(seed: int, n: int = 3000) -> Recording:
    """A drive turning both ways at 10–18 m/s (the training drives are seeds 0–4)."""
    return turning_recording(n=n, seed=seed, v_mps=10.0 + 2.0 * (seed % 5),
                             amplitude_rad=0.05)


@pytest.fixture(scope="module")
def tcn() -> Monitored:
    recs = [_drive(s) for s in range(5)]
    sp = split_recordings(recs)
    return Monitored(make_observer("hybrid-tcn", VEH, **SMALL)).fit(sp.train, sp.validation)


def test_mirror_columns_negate_and_swap() -> None:
    names = ("ax_mps2", "ay_mps2", "wheel_speed_fl_mps", "wheel_speed_fr_mps", "x_odd")
    signs, source = mirror_columns(names, frozenset({"ay_mps2", "x_odd"}))
    x = np.array([[1.0, 2.0, 3.0, 4.0, 5.0]])
    np.testing.assert_array_equal(mirror_rows(x, signs, source), [[1.0, -2.0, 4.0, 3.0, -5.0]])
    with pytest.raises(ValueError, match="wheel_speed_rr_mps"):
        mirror_columns(("wheel_speed_rl_mps",))


def test_symmetric_statistics_commute_with_the_mirror() -> None:
    names = ("ay_mps2", "wheel_speed_fl_mps", "wheel_speed_fr_mps", "ax_mps2")
    signs, source = mirror_columns(names, ODD_FEATURES)
    x = np.random.default_rng(0).normal([1.0, 10.0, 11.0, 0.3], [2.0, 1.0, 3.0, 0.5],
                                        size=(500, 4))
    st = symmetric_standardizer(x, signs, source)
    assert st.mean[0] == 0.0 and st.mean[1] == st.mean[2] and st.std[1] == st.std[2]
    np.testing.assert_array_equal(st.transform(mirror_rows(x, signs, source)),
                                  mirror_rows(st.transform(x), signs, source))


def test_the_network_is_odd_in_the_mean_and_even_in_sigma() -> None:
    names = ("ay_mps2", "yaw_rate_radps", "ax_mps2")
    mirror = mirror_columns(names, ODD_FEATURES)
    torch.manual_seed(0)
    net = HybridTCN(3, channels=6, dilations=(1, 2), head=(4,), mirror=mirror)
    x = torch.randn(1, 40, 3)
    xm = x[..., torch.as_tensor(mirror[1])] * torch.as_tensor(mirror[0], dtype=torch.float32)
    with torch.no_grad():
        a, b = net(x), net(xm)
    torch.testing.assert_close(b[..., 0], -a[..., 0], rtol=0, atol=0)
    torch.testing.assert_close(b[..., 1], a[..., 1], rtol=0, atol=0)


def test_an_even_offset_is_the_one_even_part_of_the_mean() -> None:
    names = ("ay_mps2", "yaw_rate_radps", "ax_mps2")
    mirror = mirror_columns(names, ODD_FEATURES)
    torch.manual_seed(0)
    net = HybridTCN(3, channels=6, dilations=(1, 2), head=(4,), mirror=mirror, even_offset=True)
    with torch.no_grad():
        net.output.bias[0] = 0.25
    x = torch.randn(1, 40, 3)
    xm = x[..., torch.as_tensor(mirror[1])] * torch.as_tensor(mirror[0], dtype=torch.float32)
    with torch.no_grad():
        a, b = net(x), net(xm)
    torch.testing.assert_close(a[..., 0] + b[..., 0], torch.full((1, 40), 0.5), rtol=0,
                               atol=1e-6)
    assert tcn_spec(net).even_offset == 0.25
    plain = HybridTCN(3, channels=6, dilations=(1, 2), head=(4,), mirror=mirror)
    assert tcn_spec(plain).even_offset == 0.0  # without: the bias cancels, as before


def test_the_packed_network_is_causal_with_the_receptive_field() -> None:
    """Changing the input at step t changes outputs at t … t + R − 1 only."""
    torch.manual_seed(1)
    net = HybridTCN(4, channels=5, kernel=3, dilations=(1, 2, 4), head=(4,))
    pk = PackedTCN.of(tcn_spec(net))
    r = tcn_spec(net).receptive_field
    assert r == 1 + 2 * (1 + 2 + 4)
    x = np.random.default_rng(2).normal(size=(80, 4))
    y = x.copy()
    y[30] += 1.0
    changed = np.flatnonzero(np.any(pk.run(x) != pk.run(y), axis=1))
    assert changed.min() == 30 and changed.max() == 30 + r - 1
    with torch.no_grad():  # the float32 torch module agrees with the packed float64 one
        ref = net(torch.from_numpy(x.astype(np.float32))[None])[0].numpy()
    np.testing.assert_allclose(pk.run(x), ref, atol=1e-5)


def test_the_mirrored_drive_gets_the_negated_estimate(tcn: Monitored) -> None:
    rec = _drive(7, n=1500)
    est = tcn.estimate(rec)
    mir = tcn.estimate(mirror_recording(rec))
    np.testing.assert_allclose(mir.beta_rad, -est.beta_rad, rtol=0, atol=1e-15)
    np.testing.assert_allclose(mir.sigma_rad, est.sigma_rad, rtol=1e-14)
    np.testing.assert_array_equal(mir.valid, est.valid)


def test_streaming_equals_batch_and_sigma_is_positive(tcn: Monitored) -> None:
    rec = _drive(8, n=1200)
    batch = tcn.estimate(rec)
    streamed = stream(tcn, rec)
    np.testing.assert_allclose(streamed.beta_rad, batch.beta_rad, rtol=0, atol=1e-12)
    assert batch.sigma_rad is not None and streamed.sigma_rad is not None
    np.testing.assert_allclose(streamed.sigma_rad, batch.sigma_rad, rtol=1e-10)
    np.testing.assert_array_equal(streamed.valid, batch.valid)
    assert batch.valid is not None
    s = batch.sigma_rad[batch.valid]
    assert s.size > 500 and np.all(np.isfinite(s)) and np.all(s > 0)
    # the first R − 1 steps lack history: invalid
    assert not batch.valid[:tcn.observer.receptive_field - 1].any()


def test_it_learns_more_than_its_filter(tcn: Monitored) -> None:
    rec = _drive(9)
    est = tcn.estimate(rec)
    e_tcn = np.abs(est.beta_rad - rec["beta_ref_rad"])[200:].mean()
    e_ekf = np.abs(est.diagnostics["ekf_beta_rad"] - rec["beta_ref_rad"])[200:].mean()
    assert e_tcn < 0.85 * e_ekf


def test_the_artifact_round_trips(tcn: Monitored, tmp_path: Path) -> None:
    p = tcn.save(tmp_path / "tcn.npz")
    back = Monitored(load_observer(p))
    rec = _drive(10, n=800)
    a, b = tcn.estimate(rec), back.estimate(rec)
    np.testing.assert_array_equal(a.beta_rad, b.beta_rad)
    np.testing.assert_array_equal(a.sigma_rad, b.sigma_rad)
