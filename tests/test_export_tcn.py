"""ONNX export of the hybrid TCN: the streaming graph (its EKF-DBM, the network's input
histories as state tensors) against the observer stepped sample by sample, the mirror
symmetry, the graph interface and its metadata, independent streams, the export of a saved
artifact, and the runtime without torch, numba and scipy."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from click.testing import CliRunner
from tests.conftest import BLOCK_HEAVY_IMPORTS, turning_recording

from sideslip.cli import main as cli_main
from sideslip.errors import ConfigError
from sideslip.evaluation.split import split_recordings
from sideslip.export import OnnxStepper, export_onnx, read_metadata
from sideslip.observers import Monitored, load_observer, make_observer, stream
from sideslip.observers.learned.spec import TCNShape
from sideslip.signals import Recording
from sideslip.signals.mirror import mirror_recording
from sideslip.signals.monitor import STUCK
from sideslip.vehicle.presets import get_vehicle

onnx = pytest.importorskip("onnx", reason="ONNX export needs the 'export' extra")
ort = pytest.importorskip("onnxruntime", reason="ONNX export needs the 'export' extra")

VEH = get_vehicle("stadtpilot-a6")  # the vehicle of turning_recording
SMALL = {"preset": "quick", "progress": False, "channels": 8, "dilations": (1, 2, 4),
         "head": (8,), "window_len": 64, "epochs": 3, "ekf": {"fit_max_evals": 20},
         "correction_gain": 0.7,  # the gain in the graph, below 1
         "even_offset": True}  # and the symmetric network's even constant
TOL_RAD = 1e-6
#: Relative tolerance of σ against the observer's, per graph dtype (float32: the calibrated
#: σ's exponent sums terms of several units, each rounded to float32).
SIGMA_RTOL = {"float64": 1e-9, "float32": 1e-4}


def _concat(parts: list[Recording]) -> Recording:
    t = np.arange(sum(len(p) for p in parts)) / parts[0].meta.rate_hz
    return Recording(t, {k: np.concatenate([p[k] for p in parts]) for k in parts[0].names},
                     parts[0].meta)


@pytest.fixture(scope="module")
def tcn():
    torch.set_num_threads(1)
    recs = [turning_recording(n=1500, seed=s, v_mps=10.0 + 2.0 * s, amplitude_rad=0.05)
            for s in range(5)]
    sp = split_recordings(recs)
    return make_observer("hybrid-tcn", VEH, **SMALL).fit(sp.train, sp.validation)


@pytest.fixture(scope="module")
def files(tcn, tmp_path_factory):
    d = tmp_path_factory.mktemp("onnx-tcn")
    return {dt: export_onnx(tcn, d / f"tcn-{dt}.onnx", dtype=dt)
            for dt in ("float64", "float32")}


@pytest.fixture(scope="module")
def drive() -> Recording:
    """Inside the training envelope (13 m/s), outside it (19 m/s, larger steering), below the
    filter's kinematic threshold (1.5 m/s: its kinematic mode), back at speed, with the yaw
    rate frozen for 3 s (the input monitor's STUCK: the filter's measurements gated)."""
    rec = _concat([turning_recording(n=500, seed=7, v_mps=13.0, amplitude_rad=0.05),
                   turning_recording(n=300, seed=8, v_mps=19.0, amplitude_rad=0.08),
                   turning_recording(n=200, seed=9, v_mps=1.5, amplitude_rad=0.2),
                   turning_recording(n=600, seed=10, v_mps=12.0, amplitude_rad=0.05)])
    r = rec["yaw_rate_radps"].copy()
    r[1150:1300] = r[1150]
    return rec.with_channels(yaw_rate_radps=r)


def _stream_file(stepper: OnnxStepper, rec: Recording) -> tuple[np.ndarray, ...]:
    stepper.reset()
    out = [(stepper.step(s), stepper.valid, stepper.sigma_rad) for s in rec.samples()]
    beta, valid, sigma = zip(*out, strict=True)
    return np.array(beta), np.array(valid), np.array(sigma)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_the_graph_steps_as_the_observer(tcn, files, drive, dtype):
    """The observer's own step (inside the input monitor) against the file stepped by the
    runtime with the same monitor, sample by sample: β̂, valid, σ."""
    want = stream(Monitored(tcn), drive)
    flags = Monitored(tcn).estimate(drive).diagnostics["input_faults"].astype(int)
    # the drive exercises the validity both ways, the filter's kinematic mode and its gate
    assert 0.2 < want.valid.mean() < 0.9 and (flags & STUCK).sum() > 50
    beta, valid, sigma = _stream_file(OnnxStepper(files[dtype], monitor=True), drive)
    tol = TOL_RAD if dtype == "float32" else 1e-12
    assert np.max(np.abs(beta - want.beta_rad)) < tol
    np.testing.assert_array_equal(valid, want.valid)
    assert want.sigma_rad is not None
    assert np.max(np.abs(sigma / want.sigma_rad - 1.0)) < SIGMA_RTOL[dtype]
    assert np.all(np.isfinite(sigma[valid])) and np.all(sigma[valid] > 0.0)
    # batch through the file (the monitor's bits fed to its filter) is the same run
    b_batch, v_batch, s_batch = OnnxStepper(files[dtype], monitor=True).run_batch(
        drive, with_valid=True, with_sigma=True)
    assert np.max(np.abs(b_batch - beta)) < 1e-15
    np.testing.assert_array_equal(v_batch, valid)


def test_without_the_monitor_the_gate_is_the_callers(tcn, files, drive):
    """A plain stepper feeds no fault bits: equal to the observer stepped without a monitor;
    the frozen yaw rate then reaches the filter, which it does not under the monitor."""
    obs_plain = stream(tcn, drive)
    beta, _, _ = _stream_file(OnnxStepper(files["float64"]), drive)
    assert np.max(np.abs(beta - obs_plain.beta_rad)) < 1e-12
    monitored = stream(Monitored(tcn), drive)
    assert np.max(np.abs(beta - monitored.beta_rad)[1150:1300]) > 1e-6


def test_a_time_gap_restarts_the_filter_as_the_observers(tcn, files):
    """A 2 s gap in the log (longer than the filter's dt_max): both restart the filter from
    the kinematic state, keeping the stiffnesses."""
    rec = turning_recording(n=600, seed=16, v_mps=14.0, amplitude_rad=0.05)
    t = rec.t_s.copy()
    t[300:] += 2.0
    gap = Recording(t, dict(rec.channels), rec.meta)
    want = stream(tcn, gap)
    beta, valid, _ = _stream_file(OnnxStepper(files["float64"]), gap)
    assert np.max(np.abs(beta - want.beta_rad)) < 1e-12
    np.testing.assert_array_equal(valid, want.valid)
    assert not valid[300]  # the restart's sample is not in the dynamic mode


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_the_mirrored_drive_gives_the_negated_estimate(tcn, files, dtype):
    """β̂(S·x) = −β̂(x) + 2c, c the even constant (σ_Δ·g·even_offset: the fixture has one);
    σ is even."""
    rec = turning_recording(n=800, seed=11, v_mps=14.0, amplitude_rad=0.05)
    st = OnnxStepper(files[dtype])
    beta, sigma = st.run_batch(rec, with_sigma=True)
    beta_m, sigma_m = st.run_batch(mirror_recording(rec), with_sigma=True)
    assert np.ptp(beta) > 1e-3
    desc = tcn.export_description()
    even = float(desc.target.std[0]) * desc.correction_gain * desc.network.even_offset
    assert even != 0.0
    np.testing.assert_allclose(beta_m + beta, 2.0 * even, rtol=0,
                               atol=1e-15 if dtype == "float64" else 1e-7)
    np.testing.assert_allclose(sigma_m, sigma, rtol=1e-12)


def test_warm_up_is_the_receptive_field(tcn, files):
    st = OnnxStepper(files["float64"])
    rec = turning_recording(n=200, seed=12, v_mps=13.0, amplitude_rad=0.04)
    _, valid = st.run_batch(rec, with_valid=True)
    r = tcn.receptive_field
    assert st.warmup_steps == r - 1 == 1 + 2 * (1 + 2 + 4) - 1
    assert not valid[:r - 1].any() and valid[r - 1:].all()


def test_metadata_documents_the_interface(tcn, files):
    path = files["float64"]
    model = onnx.load(str(path))
    ins = [i.name for i in model.graph.input]
    outs = [o.name for o in model.graph.output]
    hist = [f"history{i}" for i in range(3)]
    assert ins == ["measurements", "t_s", "faults", "filter_state_in",
                   *(h + "_in" for h in hist)]
    assert outs == ["beta_rad", "valid", "sigma_rad", "filter_state_out",
                    *(h + "_out" for h in hist)]
    meta = read_metadata(path)
    assert meta["graph"] == "tcn-step" and meta["dtype"] == "float64"
    assert meta["observer"] == "hybrid-tcn" and meta["config"] == tcn.get_config()
    n_f = len(tcn.feature_names)  # 8 channels, β_kin, β̇_kin, 7 of the filter's outputs
    assert n_f == 17
    # the filter's state; per layer (k − 1)·d past inputs of z and S·z
    assert [s["shape"] for s in meta["states"]] == [[25], [2, 2, n_f], [2, 4, 8], [2, 8, 8]]
    assert meta["standardisation"]["input_columns"] == list(tcn.feature_names)
    assert meta["filter"]["gated_bits"] == tcn.export_description().filter_gated_bits != 0
    assert meta["filter"]["model"]["mass_kg"] == VEH.mass_kg
    assert meta["sigma"]["coef"] == list(tcn.sigma_model.coef) and \
        len(meta["sigma"]["coef"]) == 5
    assert meta["mirror"]["source"][meta["channels"].index("wheel_speed_fl_mps")] == \
        meta["channels"].index("wheel_speed_fr_mps")
    by_name = {o["name"]: o for o in meta["inputs"]}
    assert by_name["faults"]["dtype"] == "int32" and by_name["t_s"]["unit"] == "s"
    # the default dtype of this observer is float64 (its filter recurses)
    assert read_metadata(export_onnx(tcn, path.with_name("default.onnx")))["dtype"] == \
        "float64"


def test_a_lean_file_has_beta_and_the_states_only(tcn, drive, tmp_path):
    path = export_onnx(tcn, tmp_path / "lean.onnx", validity=False, sigma=False)
    outs = [o.name for o in onnx.load(str(path)).graph.output]
    assert outs[:2] == ["beta_rad", "filter_state_out"] and "valid" not in outs
    beta, sigma = OnnxStepper(path, monitor=True).run_batch(drive, with_sigma=True)
    assert np.max(np.abs(beta - Monitored(tcn).estimate(drive).beta_rad)) < 1e-12
    assert np.isnan(sigma).all()


def test_rows_are_independent_streams(files):
    """Raw onnxruntime: two streams in one call equal each stream on its own."""
    path = files["float64"]
    meta = read_metadata(path)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    recs = [turning_recording(n=60, seed=s, v_mps=v) for s, v in ((13, 12.0), (14, 16.0))]
    xs = [r.matrix(meta["channels"]) for r in recs]
    states = meta["states"]
    state2 = {s["input"]: np.zeros((2, *s["shape"])) for s in states}
    state1 = [{s["input"]: np.zeros((1, *s["shape"])) for s in states} for _ in recs]
    outs = ["beta_rad", *(s["output"] for s in states)]
    for k in range(60):
        feeds = {"measurements": np.stack([x[k] for x in xs]),
                 "t_s": np.full((2, 1), recs[0].t_s[k]), "faults": np.zeros((2, 1), np.int32)}
        beta2, *new2 = sess.run(outs, {**feeds, **state2})
        state2 = {s["input"]: v for s, v in zip(states, new2, strict=True)}
        for j in range(2):
            beta1, *new1 = sess.run(outs, {"measurements": xs[j][k:k + 1],
                                           "t_s": feeds["t_s"][j:j + 1],
                                           "faults": feeds["faults"][j:j + 1], **state1[j]})
            state1[j] = {s["input"]: v for s, v in zip(states, new1, strict=True)}
            np.testing.assert_allclose(beta2[j], beta1[0], rtol=0, atol=1e-15)
    assert abs(beta2[0, 0] - beta2[1, 0]) > 1e-5


def test_sideslip_export_writes_a_trained_artifact(tcn, drive, tmp_path):
    """`sideslip export --model ARTIFACT` (load_observer, export_onnx) equals the observer."""
    art = tcn.save(tmp_path / "tcn.safetensors")
    out = tmp_path / "tcn.onnx"
    res = CliRunner().invoke(cli_main, ["export", "--model", str(art), "--out", str(out),
                                        "--dtype", "float64"])
    assert res.exit_code == 0, res.output
    est = Monitored(load_observer(art)).estimate(drive)
    beta, valid = OnnxStepper(out, monitor=True).run_batch(drive, with_valid=True)
    assert np.max(np.abs(beta - est.beta_rad)) < 1e-12
    np.testing.assert_array_equal(valid, est.valid)


def test_the_pacejka_filter_is_refused(tcn, tmp_path):
    desc = tcn.export_description()
    assert desc.filter is not None
    pacejka = desc.filter._replace(model=desc.filter.model._replace(tire=1))

    class WithPacejka:
        name, is_fitted, monitor_bits = tcn.name, True, tcn.monitor_bits

        def export_description(self):
            return dataclasses.replace(desc, filter=pacejka)

    with pytest.raises(ConfigError, match="linear tire"):
        export_onnx(WithPacejka(), tmp_path / "p.onnx")


_BLOCKED_RUN = BLOCK_HEAVY_IMPORTS + """
import json
from sideslip.export.runtime import OnnxStepper
s = OnnxStepper(sys.argv[1])
print(json.dumps([s.step(x) for x in json.load(open(sys.argv[2]))]))
"""


def test_the_runtime_runs_without_torch_numba_and_scipy(files, tmp_path):
    rec = turning_recording(n=40, seed=15, v_mps=13.0)
    samples = tmp_path / "samples.json"
    samples.write_text(json.dumps(list(rec.samples())))
    run = subprocess.run([sys.executable, "-c", _BLOCKED_RUN, str(files["float64"]),
                          str(samples)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    want = OnnxStepper(files["float64"]).run_batch(rec)
    np.testing.assert_array_equal(json.loads(run.stdout), want)


@pytest.mark.parametrize("shape", [
    # kernel 2, dilations (1, 3), two head layers, symmetric with the even constant
    TCNShape(4, channels=5, kernel=2, dilations=(1, 3), head=(6, 3), symmetric=True,
             even_offset=True),
    # kernel 3, one dilation 2, no head layer, no symmetry
    TCNShape(4, channels=3, kernel=3, dilations=(2,), head=()),
    # kernel 1: no history at all
    TCNShape(4, channels=4, kernel=1, dilations=(1, 1), head=(4,), symmetric=True),
], ids=["k2-d13-sym", "k3-d2-plain", "k1-sym"])
def test_torch_compiled_and_graph_read_the_one_shape(shape):
    """The torch module, the compiled batch and streaming inference and the ONNX network are
    each built from one TCNShape and agree in float64 to 1e-9; the receptive field is the
    shape's in all of them."""
    from onnx import TensorProto, helper

    from sideslip.export.graph import GraphBuilder
    from sideslip.export.tcn_graph import history_states, network
    from sideslip.observers.learned.kernels import PackedTCN, tcn_step
    from sideslip.observers.learned.networks import HybridTCN, tcn_spec
    from sideslip.observers.learned.spec import mirror_combine
    from sideslip.observers.learned.tcn_features import ODD_FEATURES
    from sideslip.signals.mirror import mirror_columns, mirror_rows

    names = ("ay_mps2", "wheel_speed_fl_mps", "wheel_speed_fr_mps", "yaw_rate_radps")
    mirror = mirror_columns(names, ODD_FEATURES) if shape.symmetric else None
    torch.manual_seed(3)
    module = HybridTCN(shape, mirror).double()
    with torch.no_grad():  # non-zero biases (zero at initialisation), the even one included
        for p in module.parameters():
            if p.ndim == 1:
                p.copy_(0.3 * torch.randn_like(p))
    net = tcn_spec(module)
    assert net.shape == module.shape == shape and len(net.layers) == len(shape.dilations)
    x = np.random.default_rng(4).normal(size=(50, shape.n_inputs))
    with torch.no_grad():
        ref = module(torch.from_numpy(x)[None])[0].numpy()

    def combined(out, out_m):
        if mirror is None:
            return out
        return np.column_stack(mirror_combine(out, out_m, net.even_offset))

    pk = PackedTCN.of(net)
    xm = mirror_rows(x, *mirror) if mirror is not None else x
    np.testing.assert_allclose(combined(pk.run(x), pk.run(xm)), ref, rtol=0, atol=1e-9)
    states = [pk.new_state(), pk.new_state()]
    steps = np.array([combined(*(tcn_step(row, st, pk.convs.theta, pk.convs.layout, pk.lags,
                                          pk.lag_off, pk.residual, pk.hist_off, pk.head.theta,
                                          pk.head.layout)[None]
                                 for row, st in zip(rows, states, strict=True)))[0]
                      for rows in zip(x, xm, strict=True)])
    np.testing.assert_allclose(steps, ref, rtol=0, atol=1e-9)

    g = GraphBuilder("float64", 17)
    out = network(g, net, "z", mirror)
    hist = history_states(net)
    dbl = TensorProto.DOUBLE
    graph = helper.make_graph(
        g.nodes, "tcn", [helper.make_tensor_value_info("z", dbl, ["N", shape.n_inputs])]
        + [helper.make_tensor_value_info(s.input, dbl, ["N", *s.shape]) for s in hist],
        [helper.make_tensor_value_info(out, dbl, ["N", 2])]
        + [helper.make_tensor_value_info(s.output, dbl, ["N", *s.shape]) for s in hist], g.inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    carried = {s.input: np.zeros((1, *s.shape)) for s in hist}
    rows = []
    for row in x:
        res = sess.run(None, {"z": row[None], **carried})
        rows.append(res[0][0])
        carried = {s.input: r for s, r in zip(hist, res[1:], strict=True)}
    np.testing.assert_allclose(np.array(rows), ref, rtol=0, atol=1e-9)

    # causal with the shape's receptive field: an input at t reaches t … t + R − 1 only
    r = shape.receptive_field
    assert r == 1 + sum((shape.kernel - 1) * d for d in shape.dilations)
    y = x.copy()
    y[10] += 1.0
    with torch.no_grad():
        moved = module(torch.from_numpy(y)[None])[0].numpy()
    changed = np.flatnonzero(np.any(moved != ref, axis=1))
    assert changed.min() == 10 and changed.max() == 10 + r - 1
