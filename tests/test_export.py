"""ONNX export of the learned observers: parity with the observers (float64 NumPy) and with
PyTorch, the calibrated σ against the observers and its closed form, the graph interface and
its metadata, the GRU cell's explicit hidden state, errors."""

import dataclasses
import json

import numpy as np
import pytest
import torch
from tests.conftest import BLOCK_HEAVY_IMPORTS, shared_path, turning_recording

from sideslip import __version__
from sideslip.errors import (
    ArtifactError,
    ChannelMissingError,
    ConfigError,
    NotFittedError,
    SideslipError,
)
from sideslip.export import OnnxStepper, export_onnx, read_metadata
from sideslip.observers import Monitored, make_observer, observer_names
from sideslip.observers.learned.features import kinematic_input, rate_input
from sideslip.observers.uncertainty import SigmaModel
from sideslip.signals import Recording
from sideslip.units import G_MPS2
from sideslip.vehicle import get_vehicle

# sideslip.export imports onnx / onnxruntime only when used
onnx = pytest.importorskip("onnx", reason="ONNX export needs the 'export' extra")
ort = pytest.importorskip("onnxruntime", reason="ONNX export needs the 'export' extra")

VEHICLE = "stadtpilot-a6"
#: The observers whose graph these tests share; the hybrid TCN's streaming graph (its filter
#: and input histories as state tensors) is tested in test_export_tcn.py.
LEARNED = tuple(n for n in observer_names(exportable=True) if n != "hybrid-tcn")
TOL_RAD = 1e-6  # max |Δβ| over a recorded drive
#: Relative tolerance of σ against the observer's, per graph dtype.
SIGMA_RTOL = {"float32": 1e-5, "float64": 1e-9}


def _concat(parts: list[Recording]) -> Recording:
    t = np.arange(sum(len(p) for p in parts)) / parts[0].meta.rate_hz
    return Recording(t, {k: np.concatenate([p[k] for p in parts]) for k in parts[0].names},
                     parts[0].meta)


def train_recs() -> list[Recording]:
    return [turning_recording(n=1200, seed=0, name="a"),
            turning_recording(n=800, seed=1, name="b", v_mps=11.0, period_s=6.0)]


def validation_recs() -> list[Recording]:
    """Held-out drives with a reference, at two speeds: ``fit`` calibrates σ on them (its
    speed term needs more than one speed)."""
    return [turning_recording(n=600, seed=20, name="val-a", v_mps=9.0, period_s=5.0),
            turning_recording(n=600, seed=21, name="val-b", v_mps=16.0, amplitude_rad=0.05)]


def make_drive() -> Recording:
    """A drive partly inside the training envelope (13 m/s), partly outside (larger steering,
    faster) and partly below 3 m/s (the low-speed guard of β̇_kin, invalid samples)."""
    return _concat([turning_recording(n=600, seed=7, v_mps=13.0),
                    turning_recording(n=300, seed=8, v_mps=19.0, amplitude_rad=0.07),
                    turning_recording(n=200, seed=9, v_mps=1.5, amplitude_rad=0.3)])


def _fit(name: str, vehicle=VEHICLE, recs=None, validation=None):
    torch.set_num_threads(1)
    obs = make_observer(name, vehicle, preset="quick", epochs=2, progress=False)
    return obs.fit(recs or train_recs(), validation or validation_recs())


@pytest.fixture(scope="module")
def fitted():
    return {name: _fit(name) for name in LEARNED}


@pytest.fixture(scope="module")
def files(fitted, tmp_path_factory):
    d = tmp_path_factory.mktemp("onnx")
    return {(name, dt): export_onnx(obs, d / f"{name}-{dt}.onnx", dtype=dt)
            for name, obs in fitted.items() for dt in ("float32", "float64")}


@pytest.fixture(scope="module")
def drive():
    return make_drive()


def observed(obs, rec: Recording):
    """The observer's estimate as the package runs it: with the input monitor, validity and
    hold-last of :class:`Monitored`."""
    return Monitored(obs).estimate(rec)


def stream_file(stepper: OnnxStepper, rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    return stream_with_sigma(stepper, rec)[:2]


def stream_with_sigma(stepper: OnnxStepper,
                      rec: Recording) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(β̂, valid, σ) of ``stepper.step`` over every sample after a reset."""
    stepper.reset()
    beta, valid, sigma = [], [], []
    for s in rec.samples():
        beta.append(stepper.step(s))
        valid.append(stepper.valid)
        sigma.append(stepper.sigma_rad)
    return np.array(beta), np.array(valid), np.array(sigma)


def assert_sigma_close(sigma: np.ndarray, want: np.ndarray, dtype: str) -> None:
    """σ equal to ``want`` within the dtype's relative tolerance, NaN where it is NaN."""
    np.testing.assert_array_equal(np.isnan(sigma), np.isnan(want))
    ok = ~np.isnan(want)
    assert np.max(np.abs(sigma[ok] / want[ok] - 1.0)) < SIGMA_RTOL[dtype]


@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize("name", LEARNED)
def test_onnx_equals_the_observer_over_a_drive(fitted, files, drive, name, dtype):
    est = observed(fitted[name], drive)
    # with the shared input monitor beside the graph, valid is the observer's exactly
    stepper = OnnxStepper(files[name, dtype], monitor=True)
    beta_s, valid_s, sigma_s = stream_with_sigma(stepper, drive)
    beta_b, valid_b, sigma_b = stepper.run_batch(drive, with_valid=True, with_sigma=True)
    # the drive exercises both sides of the validity rule
    assert 0.2 < est.valid.mean() < 0.8
    tol = TOL_RAD if dtype == "float32" else 1e-12
    assert np.max(np.abs(beta_s - est.beta_rad)) < tol
    assert np.max(np.abs(beta_b - est.beta_rad)) < tol
    np.testing.assert_array_equal(valid_s, est.valid)
    np.testing.assert_array_equal(valid_b, est.valid)
    # float32 is not the observer's arithmetic: the deviation is real but tiny
    if dtype == "float32":
        assert np.max(np.abs(beta_b - est.beta_rad)) > 0.0
    # the calibrated σ: the observer's, finite and positive on every valid sample, and
    # varying over the drive (|ay| and the speed change)
    assert est.sigma_rad is not None
    for sigma in (sigma_s, sigma_b):
        assert_sigma_close(sigma, est.sigma_rad, dtype)
        assert np.all(np.isfinite(sigma[valid_b])) and np.all(sigma[valid_b] > 0.0)
    assert np.ptp(est.sigma_rad) > 0.1 * np.min(est.sigma_rad)
    # without the monitor (numpy and onnxruntime only) σ is the graph's as well
    plain = OnnxStepper(files[name, dtype])
    assert_sigma_close(plain.run_batch(drive, with_sigma=True)[1], est.sigma_rad, dtype)
    assert_sigma_close(stream_with_sigma(plain, drive)[2], est.sigma_rad, dtype)


@pytest.mark.parametrize("name", ["hybrid-mlp", "hybrid-mlp-stage1"])
def test_mlp_graph_equals_the_pytorch_module(fitted, files, drive, name):
    """Two formulations: the float32 nn.Module on standardised inputs vs the float32 graph
    fed with raw measurements (β_kin and both standardisations inside the graph)."""
    obs = fitted[name]
    desc = obs.export_description()
    f = np.column_stack([drive.matrix(desc.channels), kinematic_input(drive, obs.vehicle)])
    xs = torch.from_numpy(desc.inputs.transform(f).astype(np.float32))
    with torch.no_grad():
        raw = obs.model(xs[:, :-1], xs[:, -1:]).double().numpy()
    beta_torch = desc.target.inverse(raw[:, None])[:, 0]
    beta_onnx = OnnxStepper(files[name, "float32"]).run_batch(drive)
    assert np.max(np.abs(beta_onnx - beta_torch)) < TOL_RAD


def test_gru_cell_equals_the_pytorch_module(fitted, files, drive):
    """The exported cell stepped through the drive equals nn.GRU over the whole sequence."""
    obs = fitted["hybrid-gru"]
    desc = obs.export_description()
    cfg = obs.get_config()
    rate = rate_input(drive, obs.vehicle, small_angle=cfg["small_angle"],
                      min_speed_mps=cfg["rate_min_speed_mps"])
    f = np.column_stack([drive.matrix(desc.channels), rate])
    xs = np.nan_to_num(desc.inputs.transform(f), nan=0.0, posinf=0.0, neginf=0.0)
    with torch.no_grad():
        raw, _ = obs.model(torch.from_numpy(xs.astype(np.float32))[None])
    beta_torch = desc.target.inverse(raw[0].double().numpy()[:, None])[:, 0]
    beta_onnx = OnnxStepper(files["hybrid-gru", "float32"]).run_batch(drive)
    assert np.max(np.abs(beta_onnx - beta_torch)) < TOL_RAD


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_gru_hidden_state_is_explicit_and_rows_are_independent_streams(files, dtype):
    """Raw onnxruntime: zeros in -> state out; two streams in one call equal two calls."""
    meta = read_metadata(files["hybrid-gru", dtype])
    sess = ort.InferenceSession(str(files["hybrid-gru", dtype]),
                                providers=["CPUExecutionProvider"])
    f = np.dtype(dtype)
    atol = 1e-14 if dtype == "float64" else 1e-6
    n_h = meta["config"]["hidden"]
    a = np.array([[s[c] for c in meta["channels"]] for s in
                  list(turning_recording(n=40, seed=3, v_mps=12.0).samples())])
    b = np.array([[s[c] for c in meta["channels"]] for s in
                  list(turning_recording(n=40, seed=4, v_mps=14.0).samples())])
    a, b = a.astype(f), b.astype(f)
    h2 = np.zeros((1, 2, n_h), dtype=f)
    ha = np.zeros((1, 1, n_h), dtype=f)
    for k in range(40):
        outs = ["beta_rad", "hidden_out"]
        beta2, h2 = sess.run(outs, {"measurements": np.stack([a[k], b[k]]), "hidden_in": h2})
        beta_a, ha_new = sess.run(outs, {"measurements": a[k:k + 1], "hidden_in": ha})
        assert ha_new.shape == (1, 1, n_h) and h2.shape == (1, 2, n_h)
        assert not np.array_equal(ha_new, ha)  # the state moves
        ha = ha_new
        np.testing.assert_allclose(beta2[0], beta_a[0], rtol=0, atol=atol)
        np.testing.assert_allclose(h2[0, 0], ha[0, 0], rtol=0, atol=atol)
    assert abs(beta2[0] - beta2[1]) > 1e-6  # the second stream is a different drive


def test_stepper_reset_restarts_the_drive(files, drive):
    st = OnnxStepper(files["hybrid-gru", "float32"])
    first, valid = stream_file(st, drive.slice(0, 100))
    again, _ = stream_file(st, drive.slice(0, 100))
    np.testing.assert_array_equal(first, again)
    # the GRU warm-up (25 steps = 0.5 s) is invalid after every reset
    assert not valid[:st.warmup_steps].any() and valid[st.warmup_steps:].any()


@pytest.mark.parametrize("axle", ["rear", "all"])
def test_gru_speed_uses_the_non_driven_wheels(tmp_path, axle):
    """β̇_kin divides by the in-car speed and the validity tests it: rear-driven cars use the
    front wheels, all-wheel drive the mean of four; with unequal wheel speeds a wrong choice
    would show."""
    # a car of its own name: the preset's parameters with another driven axle
    vehicle = dataclasses.replace(get_vehicle(VEHICLE), driven_axle=axle,
                                  name=f"{VEHICLE}-{axle}-driven")
    rng = np.random.default_rng(0)

    def skew(rec):
        ch = {k: rec[k] for k in rec.names}
        for i, w in enumerate(("fl", "fr", "rl", "rr")):
            ch[f"wheel_speed_{w}_mps"] = ch[f"wheel_speed_{w}_mps"] * (1 + 0.03 * i) \
                + 0.05 * rng.standard_normal(len(rec))
        return Recording(rec.t_s, ch, rec.meta.replace(vehicle=vehicle.name))

    rec = skew(make_drive())
    for name in ("hybrid-gru", "hybrid-mlp"):
        obs = _fit(name, vehicle, [skew(r) for r in train_recs()],
                   [skew(r) for r in validation_recs()])
        path = export_onnx(obs, tmp_path / f"{name}.onnx", dtype="float64")
        beta, valid, sigma = OnnxStepper(path).run_batch(rec, with_valid=True, with_sigma=True)
        est = observed(obs, rec)
        assert np.max(np.abs(beta - est.beta_rad)) < 1e-12
        np.testing.assert_array_equal(valid, est.valid)
        # σ has a speed term, and it reads the same wheels
        assert abs(obs.sigma_model.coef[3]) > 0.1
        assert_sigma_close(sigma, est.sigma_rad, "float64")
        if name == "hybrid-gru":
            assert np.ptp(est.diagnostics["beta_dot_kin_radps"]) > 0.1


@pytest.mark.parametrize("opset", [18, 20, 21])
def test_other_opsets_give_the_same_graph_function(fitted, drive, tmp_path, opset):
    """Opset 18 moved reduction axes to an input, 20 allows a bool ReduceMin (used for the
    validity reduction): the results do not change."""
    for name in ("hybrid-mlp", "hybrid-gru"):
        p = export_onnx(fitted[name], tmp_path / f"{name}.onnx", dtype="float64", opset=opset)
        assert onnx.load(str(p)).opset_import[0].version == opset
        beta, valid, sigma = OnnxStepper(p).run_batch(drive, with_valid=True, with_sigma=True)
        est = observed(fitted[name], drive)
        assert np.max(np.abs(beta - est.beta_rad)) < 1e-12
        np.testing.assert_array_equal(valid, est.valid)
        assert_sigma_close(sigma, est.sigma_rad, "float64")


def test_non_finite_input_holds_the_last_estimate(fitted, files):
    """A NaN sensor value: as Observer.step, the sample is not run, the last estimate is held
    and flagged invalid with σ NaN, and the GRU state does not advance (batch and streaming
    alike)."""
    rec = turning_recording(n=80, seed=5, v_mps=13.0)
    ax = rec["ax_mps2"].copy()
    ax[[40, 41, 60]] = [np.nan, np.inf, np.nan]
    bad = rec.with_channels(ax_mps2=ax)
    for name in ("hybrid-mlp", "hybrid-gru"):
        est = observed(fitted[name], bad)
        assert np.isnan(est.sigma_rad[[40, 41, 60]]).all()
        for dtype in ("float32", "float64"):
            st = OnnxStepper(files[name, dtype])
            beta, valid, sigma = st.run_batch(bad, with_valid=True, with_sigma=True)
            for b, v, s in ((beta, valid, sigma), stream_with_sigma(st, bad)):
                assert not v[[40, 41, 60]].any()
                assert b[40] == b[41] == b[39] and b[60] == b[59]
                assert np.max(np.abs(b - est.beta_rad)) < TOL_RAD, (name, dtype)
                np.testing.assert_array_equal(v, est.valid)
                assert_sigma_close(s, est.sigma_rad, dtype)


@pytest.mark.parametrize("name", ["hybrid-mlp", "hybrid-mlp-stage1", "hybrid-gru"])
def test_the_graph_itself_flags_non_finite_inputs(fitted, files, drive, name):
    """A consumer that feeds the file directly (no OnnxStepper): a NaN or ±inf in any input
    column makes ``valid`` False for that row, and only that row."""
    st = OnnxStepper(files[name, "float32"])
    x = np.ascontiguousarray(drive.matrix(st.channels)[:64], dtype=np.float32)
    feeds = {"measurements": x}
    if st.is_gru:
        feeds["hidden_in"] = np.zeros((1, len(x), st.hidden), np.float32)
    clean = st.session.run(["valid"], feeds)[0][:, 0]
    assert clean.any()
    row = int(np.flatnonzero(clean)[0])
    for col in range(x.shape[1]):
        for bad in (np.nan, np.inf, -np.inf):
            xb = x.copy()
            xb[row, col] = bad
            out = st.session.run(["valid"], {**feeds, "measurements": xb})[0][:, 0]
            assert not out[row], (st.channels[col], bad)
            np.testing.assert_array_equal(np.delete(out, row), np.delete(clean, row))


def test_with_the_input_monitor_valid_equals_the_observer(fitted, files, drive):
    """A frozen yaw-rate sensor while moving: the shared input monitor flags it (STUCK) and
    the observer's Estimate.valid is cleared; OnnxStepper(monitor=True) does the same."""
    r = drive["yaw_rate_radps"].copy()
    r[100:300] = r[100]
    rec = drive.with_channels(yaw_rate_radps=r)
    for name in ("hybrid-mlp", "hybrid-gru"):
        est = observed(fitted[name], rec)
        plain = OnnxStepper(files[name, "float32"]).run_batch(rec, with_valid=True)[1]
        st = OnnxStepper(files[name, "float32"], monitor=True)
        assert st.monitor_bits == fitted[name].monitor_bits != 0
        beta, valid = st.run_batch(rec, with_valid=True)
        assert np.max(np.abs(beta - est.beta_rad)) < TOL_RAD
        np.testing.assert_array_equal(valid, est.valid)
        np.testing.assert_array_equal(stream_file(st, rec)[1], est.valid)
        # the monitor is what makes the difference
        assert (plain & ~valid).sum() > 20


@pytest.mark.parametrize("name", ["hybrid-mlp", "hybrid-gru"])
def test_metadata_documents_the_interface(fitted, files, name):
    path = files[name, "float32"]
    model = onnx.load(str(path))
    onnx.checker.check_model(model)
    obs = fitted[name]
    ins = [i.name for i in model.graph.input]
    outs = [o.name for o in model.graph.output]
    gru = name == "hybrid-gru"
    assert ins == (["measurements", "hidden_in"] if gru else ["measurements"])
    assert outs == (["beta_rad", "hidden_out", "valid", "sigma_rad"] if gru
                    else ["beta_rad", "valid", "sigma_rad"])
    raw = {p.key: p.value for p in model.metadata_props}
    assert all(json.loads(v) is not None or k.endswith("training") for k, v in raw.items())
    meta = read_metadata(path)
    assert meta["observer"] == name and meta["package_version"] == __version__
    assert meta["vehicle"]["name"] == VEHICLE
    assert meta["vehicle"]["lf_m"] == obs.vehicle.lf_m
    assert meta["config"] == obs.get_config()
    cols = meta["inputs"][0]["columns"]
    assert [c["channel"] for c in cols] == list(obs.input_channels()) == meta["channels"]
    units = {c["channel"]: c["unit"] for c in cols}
    assert units["ay_mps2"] == "m/s^2" and units["yaw_rate_radps"] == "rad/s"
    assert units["steer_angle_rad"] == "rad" and units["wheel_speed_fl_mps"] == "m/s"
    by_name = {o["name"]: o for o in meta["outputs"]}
    assert by_name["beta_rad"]["unit"] == "rad" and by_name["beta_rad"]["shape"] == ["N", 1]
    assert by_name["sigma_rad"]["unit"] == "rad" and by_name["sigma_rad"]["shape"] == ["N", 1]
    assert "held-out residuals of the training split" in by_name["sigma_rad"]["description"]
    assert meta["format_version"] == 3
    sig = meta["sigma"]
    assert sig["coef"] == list(obs.sigma_model.coef) and sig["scale"] == obs.sigma_model.scale
    assert sig["calibrated_on"] == "validation recordings"
    assert sig["n_samples"] == obs.sigma_model.n_samples > 0
    assert sig["g_mps2"] == G_MPS2 and "ln(v / speed_ref_mps)" in sig["formula"]
    std = meta["standardisation"]
    assert std["origin"] == "training split"
    np.testing.assert_array_equal(std["inputs"]["mean"], obs.export_description().inputs.mean)
    assert std["input_columns"][-1] == ("beta_dot_kin_radps" if gru else "beta_kin_rad")
    assert meta["monitor_bits"] == obs.monitor_bits
    if gru:
        assert meta["inputs"][1]["shape"] == [1, "N", obs.get_config()["hidden"]]
        assert meta["validity"]["warmup_steps"] == obs.get_config()["warmup_steps"]


def test_export_without_validity_has_beta_only(fitted, tmp_path, drive):
    p = export_onnx(fitted["hybrid-mlp"], tmp_path / "m.onnx", validity=False, sigma=False)
    assert [o.name for o in onnx.load(str(p)).graph.output] == ["beta_rad"]
    st = OnnxStepper(p)
    est = observed(fitted["hybrid-mlp"], drive)
    assert np.max(np.abs(st.run_batch(drive) - est.beta_rad)) < TOL_RAD
    assert read_metadata(p)["validity"] is None
    # σ without validity
    p = export_onnx(fitted["hybrid-mlp"], tmp_path / "s.onnx", validity=False)
    assert [o.name for o in onnx.load(str(p)).graph.output] == ["beta_rad", "sigma_rad"]
    assert_sigma_close(OnnxStepper(p).run_batch(drive, with_sigma=True)[1], est.sigma_rad,
                       "float32")


@pytest.mark.parametrize("name", ["hybrid-mlp", "hybrid-gru"])
def test_a_file_without_sigma_runs_with_sigma_nan(fitted, drive, tmp_path, name):
    """sigma=False writes the interface of file format 2 (no sigma_rad); such a file, and
    one that says it is format 2, runs as before with σ NaN (Estimate: no σ)."""
    p = export_onnx(fitted[name], tmp_path / "nosigma.onnx", sigma=False)
    assert "sigma_rad" not in [o.name for o in onnx.load(str(p)).graph.output]
    assert read_metadata(p)["sigma"] is None
    m = onnx.load(str(p))
    for prop in m.metadata_props:
        if prop.key == "sideslip.format_version":
            prop.value = "2"
    old = tmp_path / "format2.onnx"
    onnx.save(m, str(old))
    est = observed(fitted[name], drive)
    for path in (p, old):
        for st in (OnnxStepper(path), OnnxStepper(path, monitor=True)):
            beta, valid, sigma = st.run_batch(drive, with_valid=True, with_sigma=True)
            assert np.max(np.abs(beta - est.beta_rad)) < TOL_RAD
            assert np.isnan(sigma).all()
            beta_s, _, sigma_s = stream_with_sigma(st, drive.slice(0, 60))
            np.testing.assert_allclose(beta_s, beta[:60], rtol=0, atol=1e-7)
            assert np.isnan(sigma_s).all()
        assert Monitored(OnnxStepper(path).graph).estimate(drive).sigma_rad is None
    assert read_metadata(old)["format_version"] == 2


def _with_sigma_model(obs, model: SigmaModel):
    """An object with the public export interface of ``obs`` whose description carries the
    σ model ``model`` instead of the fitted one."""

    class WithModel:
        name, is_fitted, monitor_bits = obs.name, True, obs.monitor_bits

        def export_description(self):
            return dataclasses.replace(obs.export_description(), sigma=model)

    return WithModel()


@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize("name", ["hybrid-mlp", "hybrid-gru"])
def test_the_graph_sigma_is_the_closed_form(fitted, tmp_path, name, dtype):
    """Raw rows into the graph: σ = max(s·exp(c₀ + c₁a + c₂a² + c₃ ln(max(v, 1)/10)), 1e-4)
    with a = |ay|/g, written out here in NumPy, over ay of both signs and 0, speeds below
    1 m/s and negative, and coefficients for which the floor binds."""
    obs = fitted[name]
    model = SigmaModel((-6.0, 1.3, -0.4, -2.0), scale=1.7, calibrated_on="test")
    path = export_onnx(_with_sigma_model(obs, model), tmp_path / "c.onnx", dtype=dtype)
    st = OnnxStepper(path)
    chans = list(st.channels)
    ay = np.array([0.0, 2.0, -2.0, 7.5, -9.0, 0.3, 4.0, 1.0, -5.0, 0.0])
    v = np.array([12.0, 12.0, 12.0, 25.0, 30.0, 0.4, -3.0, 1.0, 60.0, 90.0])
    x = np.zeros((len(ay), len(chans)))
    x[:, chans.index("ay_mps2")] = ay
    x[:, chans.index("steer_angle_rad")] = 0.01
    for w in ("fl", "fr", "rl", "rr"):
        x[:, chans.index(f"wheel_speed_{w}_mps")] = v
    feeds = {"measurements": x.astype(dtype)}
    if st.is_gru:
        feeds["hidden_in"] = np.zeros((1, len(x), st.hidden), dtype=dtype)
    sigma = st.session.run(["sigma_rad"], feeds)[0][:, 0].astype(np.float64)
    a = np.abs(ay) / 9.80665
    z = -6.0 + 1.3 * a - 0.4 * a**2 - 2.0 * np.log(np.maximum(v, 1.0) / 10.0)
    want = np.maximum(1.7 * np.exp(z), 1e-4)
    assert (want == 1e-4).sum() >= 1 and (want > 1e-4).sum() >= 5  # both sides of the floor
    assert np.max(np.abs(sigma / want - 1.0)) < SIGMA_RTOL[dtype]


def test_sigma_is_exported_where_the_observer_has_a_model(fitted, tmp_path):
    """sigma="auto" (default) exports σ where the observer has a σ model; sigma=True for an
    observer without one is refused, naming the fix."""
    obs = fitted["hybrid-mlp"]
    bare = _with_sigma_model(obs, None)
    outs = [o.name for o in onnx.load(str(export_onnx(bare, tmp_path / "a.onnx"))).graph.output]
    assert outs == ["beta_rad", "valid"]
    with pytest.raises(ConfigError, match="no calibrated σ model.*beta_ref_rad reference"):
        export_onnx(bare, tmp_path / "t.onnx", sigma=True)
    with pytest.raises(ConfigError, match="sigma must be"):
        export_onnx(obs, tmp_path / "x.onnx", sigma="yes")
    assert export_onnx(obs, tmp_path / "y.onnx", sigma=True).exists()


def test_export_refuses_what_it_cannot_export(fitted, tmp_path):
    with pytest.raises(NotFittedError, match="not fitted"):
        export_onnx(make_observer("hybrid-mlp", VEHICLE, preset="quick"), tmp_path / "u.onnx")
    with pytest.raises(ConfigError, match="cannot export observer 'kinematic'"):
        export_onnx(make_observer("kinematic", VEHICLE), tmp_path / "k.onnx")
    with pytest.raises(ConfigError, match="dtype"):
        export_onnx(fitted["hybrid-mlp"], tmp_path / "d.onnx", dtype="float16")
    with pytest.raises(ConfigError, match="opset"):
        export_onnx(fitted["hybrid-mlp"], tmp_path / "o.onnx", opset=11)
    assert not list(tmp_path.iterdir())


def test_a_file_of_another_format_version_is_refused(files, tmp_path):
    """Format 1 (outputs of shape (N,)) is not read."""
    m = onnx.load(str(files["hybrid-mlp", "float32"]))
    for prop in m.metadata_props:
        if prop.key == "sideslip.format_version":
            prop.value = "1"
    old = tmp_path / "old.onnx"
    onnx.save(m, str(old))
    with pytest.raises(ArtifactError, match="format 1"):
        OnnxStepper(old)


def test_stepper_errors_name_the_problem(files, tmp_path):
    st = OnnxStepper(files["hybrid-mlp", "float32"])
    sample = next(turning_recording(n=5).samples())
    del sample["yaw_rate_radps"]
    with pytest.raises(ChannelMissingError, match="yaw_rate_radps"):
        st.step(sample)
    # an ONNX file that was not written by export_onnx
    g = onnx.helper.make_graph(
        [onnx.helper.make_node("Identity", ["x"], ["y"])], "g",
        [onnx.helper.make_tensor_value_info("x", onnx.TensorProto.FLOAT, [1])],
        [onnx.helper.make_tensor_value_info("y", onnx.TensorProto.FLOAT, [1])])
    foreign = tmp_path / "foreign.onnx"
    onnx.save(onnx.helper.make_model(g, opset_imports=[onnx.helper.make_opsetid("", 17)]),
              str(foreign))
    with pytest.raises(ArtifactError, match="not an ONNX file exported by sideslip"):
        OnnxStepper(foreign)
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(SideslipError, match="cannot load"):
        OnnxStepper(tmp_path / "junk.onnx")


@pytest.mark.shared_data
def test_parity_on_the_race_log(tmp_path):
    """The real race-car log (speed_mps instead of wheel speeds, β up to ~0.2 rad): trained
    on the protocol's training split (σ calibrated on its validation part), exported, run
    over the whole log."""
    import sideslip.io as sio
    from sideslip import SplitConfig, split_recordings

    race = sio.load(shared_path("stanford-250lm"))
    split = split_recordings(race, SplitConfig())
    rec = race[0]
    for name in ("hybrid-mlp", "hybrid-gru"):
        obs = make_observer(name, "revs-250lm", preset="quick", epochs=1, progress=False)
        obs.fit(split.train[:8] if name == "hybrid-gru" else split.train, split.validation)
        est = observed(obs, rec)
        st = OnnxStepper(export_onnx(obs, tmp_path / f"{name}.onnx"), monitor=True)
        beta, valid, sigma = st.run_batch(rec, with_valid=True, with_sigma=True)
        assert "speed_mps" in st.channels
        assert np.max(np.abs(beta - est.beta_rad)) < TOL_RAD, name
        assert np.mean(valid != est.valid) < 1e-3, name
        assert_sigma_close(sigma, est.sigma_rad, "float32")
        assert np.all(np.isfinite(sigma[valid])) and np.all(sigma[valid] > 0.0)
        # streaming over the first 20 s equals the batch run
        head = rec.slice(0, 1000)
        np.testing.assert_allclose(stream_file(st, head)[0], beta[:1000], rtol=0, atol=1e-7)


def test_gru_sequence_graph_equals_the_cell(fitted, files, drive, tmp_path):
    """sequence=True: T rows = T steps of one stream in one call, state carried across calls
    (chunks); equals the observer like the cell does."""
    obs = fitted["hybrid-gru"]
    seq = OnnxStepper(export_onnx(obs, tmp_path / "seq.onnx", sequence=True))
    assert read_metadata(seq.path)["graph"] == "gru-sequence"
    est = observed(obs, drive)
    beta, valid, sigma = seq.run_batch(drive, with_valid=True, with_sigma=True, chunk_rows=128)
    assert np.max(np.abs(beta - est.beta_rad)) < TOL_RAD
    np.testing.assert_array_equal(valid, est.valid)
    assert_sigma_close(sigma, est.sigma_rad, "float32")
    # its single-row steps are cell steps
    beta_s, _, sigma_s = stream_with_sigma(seq, drive.slice(0, 50))
    np.testing.assert_allclose(beta_s, beta[:50], atol=1e-7)
    assert_sigma_close(sigma_s, est.sigma_rad[:50], "float32")
    # a non-finite sample: the sequence graph is stepped row by row, holding over it
    ax = drive["ax_mps2"].copy()
    ax[500] = np.nan
    bad = drive.with_channels(ax_mps2=ax)
    beta, valid = seq.run_batch(bad, with_valid=True)
    est = observed(obs, bad)
    assert beta[500] == beta[499] and not valid[500]
    assert np.max(np.abs(beta - est.beta_rad)) < TOL_RAD
    np.testing.assert_array_equal(valid, est.valid)
    with pytest.raises(ConfigError, match="sequence"):
        export_onnx(obs, tmp_path / "s64.onnx", sequence=True, dtype="float64")


def test_export_of_a_saved_artifact(fitted, tmp_path, drive):
    """What `sideslip export --model MODEL` does: load_observer(artifact) -> export_onnx."""
    from sideslip.observers import load_observer

    for name in ("hybrid-mlp", "hybrid-gru"):
        art = fitted[name].save(tmp_path / f"{name}.safetensors")
        path = export_onnx(load_observer(art), tmp_path / f"{name}.onnx", dtype="float64")
        beta, sigma = OnnxStepper(path).run_batch(drive, with_sigma=True)
        est = observed(fitted[name], drive)
        assert np.max(np.abs(beta - est.beta_rad)) < 1e-12
        # the σ model travels with the artifact
        assert_sigma_close(sigma, est.sigma_rad, "float64")


#: Run in a fresh interpreter: torch, numba and scipy cannot be imported there.
_BLOCKED_RUN = BLOCK_HEAVY_IMPORTS + """
from sideslip.export.runtime import OnnxStepper
from sideslip.export import OnnxStepper as Lazy
assert Lazy is OnnxStepper
s = OnnxStepper(sys.argv[1])
first = s.step({c: 1.0 for c in s.channels})
sigma = s.sigma_rad
print(first, s.step({c: float("nan") for c in s.channels}), s.valid, sigma, s.sigma_rad)
"""


def test_the_runtime_runs_without_torch_numba_and_scipy(files):
    """A consumer runs the file with numpy and onnxruntime alone: the runtime imports (and an
    MLP file steps) in an interpreter where torch, numba and scipy are unimportable."""
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-c", _BLOCKED_RUN,
                          str(files["hybrid-mlp", "float32"])],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    beta, held, valid, sigma, sigma_held = run.stdout.split()
    assert np.isfinite(float(beta)) and float(held) == float(beta) and valid == "False"
    assert 0.0 < float(sigma) < np.inf and np.isnan(float(sigma_held))


def test_the_exporter_reads_only_the_export_description(fitted, tmp_path):
    """An object with nothing but the public export interface (name, is_fitted, monitor_bits,
    export_description) exports to the same bytes as the observer itself."""

    class OnlyTheDescription:
        def __init__(self, obs):
            self.name, self.is_fitted, self.monitor_bits = obs.name, True, obs.monitor_bits
            self._desc = obs.export_description()

        def export_description(self):
            return self._desc

    for name in ("hybrid-mlp", "hybrid-gru"):
        for kw in ({}, {"dtype": "float64"}):
            real = export_onnx(fitted[name], tmp_path / f"{name}-real.onnx", **kw)
            bare = export_onnx(OnlyTheDescription(fitted[name]), tmp_path / f"{name}-bare.onnx",
                               **kw)
            assert real.read_bytes() == bare.read_bytes()
