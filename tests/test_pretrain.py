"""Pre-training on the simulated twin of the car (``sideslip train … --pretrain sim``).

A tiny twin (four 60 s runs of the quick simulated set, driven by the car's vehicle) is put
in the twin cache of a temporary home, so every pre-training here takes seconds. The "car"
is another simulated drive (another seed) that logs one vehicle speed instead of wheel
speeds and no ax, with and without its reference.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from sideslip import sim
from sideslip.artifacts import load_artifact
from sideslip.cli import main
from sideslip.commands.pretrain import SIGMA_FROM_TWIN, simulated_twin, twin_spec
from sideslip.evaluation.split import training_split
from sideslip.io import read, write_canonical
from sideslip.observers import load_observer, make_observer
from sideslip.signals.derived import vehicle_speed
from sideslip.signals.schema import WHEEL_SPEEDS
from sideslip.vehicle import get_vehicle

CAR = get_vehicle("stadtpilot-a6")
CAR_CHANNELS = ("ay_mps2", "yaw_rate_radps", "speed_mps", "steer_angle_rad")
REFERENCES = ("beta_ref_rad", "vx_ref_mps", "vy_ref_mps")


def _short(recs: list, n: int, seconds: float) -> list:
    return [r.slice(0, int(seconds * r.meta.rate_hz)) for r in recs[:n]]


@pytest.fixture(scope="module")
def home(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A home whose twin cache holds the tiny twin of :data:`CAR`, and the car's logs."""
    root = tmp_path_factory.mktemp("home")
    car = []
    for r in _short(sim.build_dataset("quick", seed=7), 3, 120.0):
        car.append(r.with_channels(speed_mps=vehicle_speed(r, CAR)).without("ax_mps2",
                                                                           *WHEEL_SPEEDS))
    for name, recs in (("car", car), ("car-noref", [r.without(*REFERENCES) for r in car])):
        (root / name).mkdir()
        for i, r in enumerate(recs):
            write_canonical(r, root / name / f"{i}.parquet")
    spec = twin_spec(car, CAR, None, preset="quick")
    assert spec.channels == CAR_CHANNELS  # the channels the car's log has
    raw = _short(sim.build_dataset("quick", seed=0), 4, 60.0)
    sim.write_dataset(raw, root / ".cache/sideslip/twin" / spec.key())
    return root


def _train(home: Path, monkeypatch: pytest.MonkeyPatch, *args: str) -> str:
    monkeypatch.setenv("HOME", str(home))
    out = CliRunner().invoke(main, ["train", "--observer", "hybrid-tcn", "--train-preset", "quick",
                                    "--twin-preset", "quick", *args])
    assert out.exit_code == 0, out.output
    return out.output


@pytest.fixture(scope="module")
def pretrained(home: Path) -> tuple[Path, Path]:
    """Twin-only models trained from the car's log with and without its reference."""
    mp = pytest.MonkeyPatch()
    try:
        with_ref, no_ref = home / "with-ref.sideslip", home / "no-ref.sideslip"
        _train(home, mp, str(home / "car"), "--pretrain", "sim", "--no-finetune",
               "--out", str(with_ref))
        text = _train(home, mp, str(home / "car-noref"), "--pretrain", "sim",
                      "--out", str(no_ref))
        assert "no beta_ref_rad" in text  # no labels: the twin-trained model, said so
    finally:
        mp.undo()
    return with_ref, no_ref


def test_no_finetune_uses_no_reference_of_the_car(pretrained: tuple[Path, Path],
                                                   home: Path) -> None:
    with_ref, no_ref = pretrained
    a, b = load_artifact(with_ref), load_artifact(no_ref)
    # the car's reference changes nothing: the same weights, statistics and σ model
    assert set(a.arrays) == set(b.arrays)
    for k in a.arrays:
        np.testing.assert_array_equal(a.arrays[k], b.arrays[k], err_msg=k)
    assert a.info["sigma"] == b.info["sigma"]
    obs = load_observer(no_ref)
    assert obs.input_channels() == CAR_CHANNELS
    d = obs.describe()
    assert d["pretraining"]["sigma"] == SIGMA_FROM_TWIN
    assert d["sigma"]["n_samples"] > 0  # calibrated, on the twin
    assert obs.training_info["fine_tuned"] is False
    assert obs.training_info["data"].startswith("simulated twin of stadtpilot-a6")
    out = CliRunner().invoke(main, ["estimate", "--model", str(no_ref), str(home / "car-noref"),
                                    "--out", str(home / "beta.csv")])
    assert out.exit_code == 0, out.output


def test_finetune_starts_from_the_pretrained_weights(pretrained: tuple[Path, Path],
                                                     home: Path) -> None:
    """Fine-tuned on the twin's own training split (so the refitted filter is the pre-trained
    one) with a step size of 1e-12 rad-scale (Adam moves each weight by at most that per
    step), the estimate stays the pre-trained one; the same fit without ``init`` does not."""
    init = pretrained[1]
    car = read(home / "car")
    twin = simulated_twin(twin_spec(car, CAR, None, preset="quick"),
                          cache_dir=home / ".cache/sideslip/twin")
    sp = training_split(twin)  # the split the pre-training used
    drive = car[0]
    want = load_observer(init).estimate(drive).beta_rad
    # the correction's gain as the pre-trained model's (auto would choose it again here)
    gain = load_observer(init).describe()["correction_gain"]
    config = {"preset": "quick", "inputs": list(CAR_CHANNELS), "epochs": 1, "lr": 1e-12,
              "correction_gain": gain}
    warm = make_observer("hybrid-tcn", CAR, **config, init=str(init),
                         finetune={"epochs": 1, "lr": 1e-12})
    warm.fit(sp.train, sp.validation, calibrate=False)
    np.testing.assert_allclose(warm.estimate(drive).beta_rad, want, rtol=0, atol=1e-9)
    cold = make_observer("hybrid-tcn", CAR, **config)
    cold.fit(sp.train, sp.validation, calibrate=False)
    gap = np.max(np.abs(cold.estimate(drive).beta_rad - want))
    assert gap > 1e-3


def test_cli_finetune_and_refusals(pretrained: tuple[Path, Path], home: Path,
                                   monkeypatch: pytest.MonkeyPatch) -> None:
    out_path = home / "tuned.sideslip"
    _train(home, monkeypatch, str(home / "car"), "--pretrain", str(pretrained[0]),
           "--out", str(out_path), "--labelled-every", "2")
    tuned = load_observer(out_path)
    assert tuned.training_info["fine_tuned"] is True
    assert tuned.training_info["counts"]["labelled_runs"] == 1  # the 2nd of 3 recordings
    assert Path(tuned.get_config()["init"]) == pretrained[0].resolve()
    assert tuned.describe()["init"]["statistics"] == "refit"
    runner = CliRunner()
    refused = runner.invoke(main, ["train", "--observer", "hybrid-mlp", str(home / "car"),
                                   "--pretrain", "sim", "--out", str(home / "m.sideslip")])
    assert refused.exit_code == 1 and "hybrid-tcn" in refused.output
    alone = runner.invoke(main, ["train", "--observer", "hybrid-tcn", str(home / "car"),
                                 "--no-finetune", "--out", str(home / "m.sideslip")])
    assert alone.exit_code == 1 and "--pretrain sim" in alone.output


def test_randomised_cars_vary_the_plant_reproducibly() -> None:
    """Car 0 is the nominal plant; the others differ in what the vehicle file cannot say
    (tyres, mass, …) within the stated ranges, the same for the same (seed, index)."""
    from dataclasses import fields

    from sideslip.sim.variation import DEFAULT_VARIATION, randomised_plant
    from sideslip.vehicle.dynamics import PlantParams

    assert randomised_plant(CAR, 0) == PlantParams(vehicle=CAR)
    a, b, c = randomised_plant(CAR, 3), randomised_plant(CAR, 3), randomised_plant(CAR, 4)
    assert a == b and a != c
    nominal = PlantParams(vehicle=CAR)
    lo, hi = DEFAULT_VARIATION.tyre_slip_stiffness
    for p in (a, c):
        assert lo <= p.tire_front.p_ky1 / nominal.tire_front.p_ky1 <= hi
        assert p.tire_front.p_ky1 != p.tire_rear.p_ky1  # the axles drawn independently
        assert p.vehicle.wheelbase_m == pytest.approx(CAR.wheelbase_m, rel=1e-12)
        lo_m, hi_m = DEFAULT_VARIATION.mass
        assert lo_m <= p.vehicle.mass_kg / CAR.mass_kg <= hi_m
        # what is not varied stays the nominal plant's
        assert p.drag_area_m2 == nominal.drag_area_m2
        assert p.vehicle.steering_ratio == CAR.steering_ratio
    assert len({round(randomised_plant(CAR, i).linear_understeer_gradient_rad_per_mps2(), 6)
                for i in range(6)}) == 6
    assert "tyre slip stiffness ×0.7–1.3" in DEFAULT_VARIATION.describe()
    assert {f.name for f in fields(DEFAULT_VARIATION)} >= {"mass", "tyre_slip_stiffness"}


def test_zero_label_ekf_is_fitted_on_a_randomised_twin(home: Path,
                                                       monkeypatch: pytest.MonkeyPatch,
                                                       tmp_path: Path) -> None:
    """``train --observer ekf-dbm --pretrain sim --no-finetune --twin-cars 3``: the EKF tuned
    on the twin of three cars (built into the cache, named car<i>:…), using no reference
    sample of the car (the same artifact from the log with and without it); with
    fine-tuning it is refused, naming the way that works."""
    monkeypatch.setenv("HOME", str(tmp_path))
    car = read(home / "car")
    spec = twin_spec(car, CAR, None, preset="quick", cars=3)
    assert "3 cars: the nominal one and 2 randomised" in spec.describe()
    assert spec.key() != twin_spec(car, CAR, None, preset="quick").key()
    # a tiny twin of three cars, built into the cache: the first 30 s of a run of each car
    from sideslip.commands import pretrain as pt
    from sideslip.sim.variation import randomised_plant

    built = {}

    def small(spec_: object, index: int, log: object) -> list:
        built[index] = True
        plant = randomised_plant(CAR, index, 0)
        return _short(sim.build_dataset("quick", seed=index, plant=plant), 1, 30.0)

    monkeypatch.setattr(pt, "_build_car", small)
    runner = CliRunner()
    outs = []
    for name in ("car", "car-noref"):
        out_path = tmp_path / f"ekf-{name}.sideslip"
        res = runner.invoke(main, ["train", "--observer", "ekf-dbm", str(home / name),
                                   "--pretrain", "sim", "--no-finetune", "--twin-preset",
                                   "quick", "--twin-cars", "3", "--out", str(out_path)])
        assert res.exit_code == 0, res.output
        outs.append(out_path)
    assert sorted(built) == [0, 1, 2]  # built once, then read from the cache
    twin = simulated_twin(spec)
    assert {r.meta.name.split(":")[0] for r in twin} == {"car0", "car1", "car2"}
    ekf, other = load_observer(outs[0]), load_observer(outs[1])
    assert ekf.params == other.params  # the car's reference changed nothing
    assert ekf.sigma_model.to_dict() == other.sigma_model.to_dict()
    assert ekf.params != make_observer("ekf-dbm", CAR).params  # tuned on the twin
    assert ekf.training_info["data"].startswith("simulated twin of stadtpilot-a6")
    refused = runner.invoke(main, ["train", "--observer", "ekf-dbm", str(home / "car"),
                                   "--pretrain", "sim", "--out", str(tmp_path / "x.sideslip")])
    assert refused.exit_code == 1 and "--no-finetune" in refused.output


def test_self_supervised_finetune_reads_no_reference(home: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """``--set finetune_objective=self-supervised``: the twin model is fine-tuned on the car's
    drives by the reference-free loss (:mod:`sideslip.training.self_supervised`). The drives
    without their references and with them scrambled give the same weights; the weights
    moved from the pre-trained ones; σ is the pre-trained model's."""
    import json

    out = {}
    scrambled = home / "car-scrambled"
    if not scrambled.exists():
        scrambled.mkdir()
        for i, r in enumerate(read(home / "car")):
            write_canonical(r.with_channels(beta_ref_rad=-3.0 * r["beta_ref_rad"] + 0.1),
                            scrambled / f"{i}.parquet")
    start = "sim"  # then the model pre-trained so, for the same start
    for name in ("car-noref", "car-scrambled"):
        path = home / f"ssl-{name}.sideslip"
        text = _train(home, monkeypatch, str(home / name), "--pretrain", start,
                      "--set", "finetune_objective=self-supervised",
                      "--set", 'finetune={"epochs": 2}', "--out", str(path))
        assert "self-supervised (no reference read)" in text
        out[name] = load_artifact(path)
        start = str(home / "ssl-car-noref.pretrained.sideslip")
    a = out["car-noref"]
    for other in (out["car-scrambled"],):
        assert set(a.arrays) == set(other.arrays)
        for k in a.arrays:
            np.testing.assert_array_equal(a.arrays[k], other.arrays[k], err_msg=k)
        assert json.dumps(a.info["sigma"], sort_keys=True) == json.dumps(other.info["sigma"],
                                                                        sort_keys=True)
    pre = load_artifact(start)
    moved = [k for k in a.arrays if k.startswith("net.")
             and not np.array_equal(a.arrays[k], pre.arrays[k])]
    assert moved, "the fine-tune changed no weight"
    assert a.info["sigma"]["scale"] == pre.info["sigma"]["scale"]
    assert "kept by the self-supervised fine-tune" in a.info["sigma"]["note"]
    ssl = a.info["self_supervision"]
    assert ssl["terms_before"]["identity_steps"] > 1000
    assert a.info["training"]["self_supervised"] is True
    # the fine-tuned model runs as every TCN: batch == streaming == its ONNX file
    from sideslip.export import OnnxStepper, export_onnx
    from sideslip.observers import Monitored, stream

    obs = Monitored(load_observer(home / "ssl-car-noref.sideslip"))
    rec = read(home / "car-noref")[0].slice(0, 1500)
    est = obs.estimate(rec)
    assert est.valid.sum() > 500
    assert np.all(np.isfinite(est.sigma_rad[est.valid])) and np.all(est.sigma_rad[est.valid] > 0)
    np.testing.assert_allclose(stream(obs, rec).beta_rad, est.beta_rad, rtol=0, atol=1e-12)
    beta = OnnxStepper(export_onnx(obs.observer, home / "ssl.onnx"), monitor=True).run_batch(rec)
    assert np.max(np.abs(np.asarray(beta) - est.beta_rad)) < 1e-12
