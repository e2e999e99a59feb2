"""σ's calibration policy as its own object (``observers.uncertainty.SigmaCalibration``): a
known σ given back, the out-of-fold copies of a short validation part (fitted through the
observer's public ``fit``), and the fleet trainer's held-out case equal to ``Observer.fit``'s."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import pytest

from conftest import turning_recording
from sideslip.observers import Estimate, Observer, StepResult
from sideslip.observers.uncertainty import (
    NOMINAL_1SIGMA,
    NOMINAL_2SIGMA,
    SIGMA_CALIBRATION,
    Residuals,
    SigmaCalibration,
    SigmaModel,
)
from sideslip.signals.recording import Recording
from sideslip.vehicle.presets import get_vehicle

VEH = get_vehicle("stadtpilot-a6")  # the vehicle of turning_recording


class MeanObserver(Observer):
    """β̂ = the mean β_ref of its training pieces (+ ``shift_rad``): it learns from data and,
    as a learned observer, calibrates σ on held-out residuals only."""

    name = "mean-test"
    needs_fit = True
    sigma_calibration_uses_train = False

    def __init__(self, vehicle, *, shift_rad: float = 0.0) -> None:
        super().__init__(vehicle)
        self.shift_rad = shift_rad
        self.beta_rad = math.nan
        self.trained_on: tuple[str, ...] = ()

    def get_config(self) -> dict[str, float]:
        return {"shift_rad": self.shift_rad}

    def _fit(self, train: Sequence[Recording], validation: Sequence[Recording] | None) -> None:
        self.trained_on = tuple(r.meta.name for r in train)
        self.beta_rad = float(np.mean(np.concatenate([r["beta_ref_rad"] for r in train])))
        self.beta_rad += self.shift_rad

    def _estimate(self, recording: Recording, faults: np.ndarray) -> Estimate:
        return Estimate(recording.t_s, np.full(len(recording), self.beta_rad))

    def _reset(self) -> None:
        pass

    def _step(self, sample: Mapping[str, float], faults: int) -> StepResult:
        return StepResult(self.beta_rad)


def _pieces(seeds: Sequence[int], n: int = 1000) -> list[Recording]:
    return [turning_recording(n=n, seed=s, name=f"piece{s}", v_mps=10.0 + s,
                              amplitude_rad=0.02 + 0.005 * s) for s in seeds]


def test_residuals_drawn_from_a_known_sigma_give_that_sigma_back() -> None:
    """Gaussian errors of a constant σ₀ over a spread of |ay| and speed: the fitted σ is σ₀
    within sampling error (20 000 samples: ln σ's intercept has a standard error of
    1/√(2n) ≈ 0.5 %, its prediction with four coefficients up to ~3 times that at the edges of
    the range; the coverage scale's grid steps by 0.5 %), and covers 68.3 % / 95.4 %."""
    rng = np.random.default_rng(11)
    n, sigma0 = 20_000, 4e-3
    ay, v = rng.uniform(-8.0, 8.0, n), rng.uniform(5.0, 30.0, n)
    e = rng.normal(0.0, sigma0, n)
    out = SigmaCalibration().from_residuals([Residuals(e, ay, v, None)], what="synthetic")
    assert out.model is not None and not out.model.uses_own_sigma
    assert out.note == f"calibrated on {n} samples of the synthetic"
    s = out.model.sigma(ay, v, None)
    assert np.median(np.abs(s / sigma0 - 1.0)) < 0.02
    assert np.max(np.abs(s / sigma0 - 1.0)) < 0.08
    assert abs(out.model.coverage_1sigma - NOMINAL_1SIGMA) < 0.01
    assert abs(out.model.coverage_2sigma - NOMINAL_2SIGMA) < 0.006
    # nothing to calibrate on: no model (the observer keeps its σ), and the note says why
    none = SigmaCalibration().from_residuals([], what="synthetic")
    assert none.model is None and none.note == "not calibrated: no synthetic with a reference"


def test_a_short_validation_part_adds_out_of_fold_copies_fitted_through_the_public_fit() -> None:
    train, val = _pieces(range(6)), _pieces([9])  # 1000 validation samples < 5000
    obs = MeanObserver(VEH, shift_rad=1e-3).fit(train, val)
    cal = SigmaCalibration()
    folds = cal.out_of_fold(obs, train, val)
    names = [r.meta.name for r in train]
    assert [[r.meta.name for r in fold] for _, fold in folds] == [names[k::3] for k in range(3)]
    beta_ref = {r.meta.name: r["beta_ref_rad"] for r in train}
    for copy, fold in folds:
        others = [nm for nm in names if nm not in {r.meta.name for r in fold}]
        assert copy is not obs and type(copy) is MeanObserver and copy.shift_rad == 1e-3
        assert sorted(copy.trained_on) == others  # fitted on the other folds only …
        assert copy.beta_rad == pytest.approx(
            float(np.mean(np.concatenate([beta_ref[nm] for nm in others]))) + 1e-3, abs=1e-15)
        # … with the observer's monitor limits (of all its drives), not refitted on fewer
        assert copy.monitor_thresholds is obs.monitor_thresholds
        assert copy.sigma_model == SigmaModel.uncalibrated()  # fit(calibrate=False)
    # their residuals join the validation ones, scaled by the RMS ratio on the validation
    # part (β̂ constant: the ratio of the constant's distances to β_ref there)
    b_val = val[0]["beta_ref_rad"]
    ratio = math.sqrt(np.mean((obs.beta_rad - b_val) ** 2) / np.mean(np.concatenate(
        [(c.beta_rad - b_val) ** 2 for c, _ in folds])))
    factor = min(max(ratio, 0.5), 1.5)
    assert cal.out_of_fold_factor(obs.held_out_residuals(val), [c for c, _ in folds],
                                  val) == pytest.approx(factor, rel=1e-12)
    note = obs.describe()["sigma"]["note"]
    n_all = sum(len(r) for r in [*train, *val])
    assert note == (f"calibrated on {n_all} samples of the validation recordings, out-of-fold "
                    f"residuals of the training recordings (3 folds, ×{factor:.3f}) for the "
                    "scale")
    # a validation part deemed long enough: its residuals alone, no copies
    alone = SigmaCalibration(min_held_out_samples=len(val[0])).calibrate(obs, train, val)
    assert alone.model is not None and alone.model.n_samples == len(val[0])
    assert alone.note == f"calibrated on {len(val[0])} samples of the validation recordings"
    # fewer training pieces than folds: none
    assert cal.out_of_fold(obs, train[:2], val) == []


def test_an_observer_that_learns_nothing_holds_out_its_training_residuals_and_makes_no_copy(
        ) -> None:
    class Fixed(MeanObserver):
        learns_from_data = False

        def _fit(self, train: Sequence[Recording],
                 validation: Sequence[Recording] | None) -> None:
            self.beta_rad = 0.0

    train, val = _pieces(range(4)), _pieces([9])
    obs = Fixed(VEH).fit(train, val)
    assert obs.sigma_model.n_samples == 5000
    assert obs.describe()["sigma"]["note"] == (
        "calibrated on 5000 samples of the validation and training recordings (nothing is "
        "fitted on them)")


def test_the_fleet_trainers_held_out_case_is_observer_fits_calibration() -> None:
    """A validation part of ≥ 5000 samples: Observer.fit calibrates on its residuals alone,
    which is what the fleet trainer does with the residuals it gathers drive by drive."""
    train, val = _pieces(range(6)), _pieces(range(10, 16))  # 6000 validation samples
    obs = MeanObserver(VEH).fit(train, val)
    fleet = SIGMA_CALIBRATION.from_residuals(
        [x for r in val for x in obs.held_out_residuals([r])], what="validation recordings")
    assert fleet.model is not None
    assert fleet.model.to_dict() == obs.sigma_model.to_dict()
    assert fleet.note == obs.describe()["sigma"]["note"] == (
        "calibrated on 6000 samples of the validation recordings")
    # and the observer takes a calibration's outcome as it comes
    other = MeanObserver(VEH).fit(train, val, calibrate=False).set_sigma(fleet)
    assert other.sigma_model is fleet.model and other.describe()["sigma"]["note"] == fleet.note
