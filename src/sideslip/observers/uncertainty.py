"""σ, the per-sample standard deviation of β̂: one model, calibrated the same way for every
observer.

    σ = c · exp(w₀ + w₁·a + w₂·a² + w₃·ln(v / 10 m/s) [+ w₄·ln σ_own])

with a = |ay| / g (the measured lateral acceleration) and v the observer's speed, both held
inside the range the model was calibrated on (|ay| ≤ ``ay_max_mps2``, ``speed_min_mps`` ≤ v ≤
``speed_max_mps``: outside it the fitted polynomial would extrapolate; the speed is at least
:data:`MIN_SIGMA_SPEED_MPS`), and σ_own the observer's own physics σ where it has one (the EKF's
filter σ widened by its model discrepancy; the kinematic model's neglected tire slip): errors
grow with |ay| and shrink with speed, and the physics σ says where the model itself is unsure.

* **Uncalibrated** (an observer used with its preset parameters, nothing fitted): σ = σ_own
  (w = (0, 0, 0, 0, 1), c = 1); an observer without an own σ (the learned ones, before fitting)
  has none.
* **Calibrated** (:func:`calibrate_sigma`, on held-out residuals e = β̂ − β_ref — of the
  validation part, and where that is short, out-of-fold residuals of the training part, as
  :class:`SigmaCalibration` chooses them for :meth:`Observer.fit
  <sideslip.observers.Observer.fit>` and the fleet trainer alike): w minimises the
  mean Gaussian negative log-likelihood ½ ln(2πσ²) + e²/(2σ²) (a proper scoring rule; convex
  in w, solved by Newton's method) with a small ridge on w₁… (the intercept is free); then, on
  the held-out residuals only (those of the validation part), the one factor c for which the
  shares of |e| ≤ cσ and |e| ≤ 2cσ come closest to the Gaussian 68.27 % and 95.45 % (the
  larger of the two misses is minimised): errors of real observers are heavier-tailed than a
  Gaussian, and the NLL fit alone covers more than 68 % at ±1σ.

The one implementation is the compiled :func:`sigma_row` (batch and streaming call the same
machine code, so they agree to the bit); the ONNX graph writes the same formula in ONNX
operators (:mod:`sideslip.export.graph`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from statistics import NormalDist
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from ..errors import ArtifactError
from ..signals.derived import usable_reference
from ..signals.recording import Recording
from ..units import G_MPS2

if TYPE_CHECKING:
    from .base import Observer

FloatArray = NDArray[np.float64]

#: Speeds below this enter the speed feature as this (β̂ is not scored below 3 m/s).
MIN_SIGMA_SPEED_MPS = 1.0
#: The speed the feature ln(v / v₀) is centred on.
SIGMA_SPEED_REF_MPS = 10.0
#: No σ is smaller than this (rad): a reference sensor is not better than ~0.1 mrad.
SIGMA_FLOOR_RAD = 1e-4
#: Share of a Gaussian within ±1σ and ±2σ.
NOMINAL_1SIGMA = 2.0 * NormalDist().cdf(1.0) - 1.0
NOMINAL_2SIGMA = 2.0 * NormalDist().cdf(2.0) - 1.0
#: Number of state features (1, a, a², ln v) before the optional ln σ_own.
N_STATE_FEATURES = 4
#: Ridge weight on the feature coefficients of the NLL fit.
RIDGE = 1e-3
#: Fewest residuals a calibration uses; with fewer the observer keeps its uncalibrated σ.
MIN_CALIBRATION_SAMPLES = 200
#: Fewest held-out reference samples (100 s at 50 Hz) a learned observer's calibration rests
#: on before it adds out-of-fold residuals of its training part, in this many folds.
MIN_HELD_OUT_SAMPLES = 5000
SIGMA_FOLDS = 3


@njit(cache=True)
def sigma_row(coef: np.ndarray, scale: float, bounds: np.ndarray, ay_mps2: float,
              speed_mps: float, own_sigma_rad: float) -> float:
    """σ of one sample (module docstring): ``coef`` has 4 entries (no own σ) or 5;
    ``bounds`` = (ay_max, speed_min, speed_max)."""
    a = min(abs(ay_mps2), bounds[0]) / G_MPS2
    v = (min(max(speed_mps, bounds[1]), bounds[2]) if speed_mps == speed_mps
         else SIGMA_SPEED_REF_MPS)
    z = coef[0] + coef[1] * a + coef[2] * a * a + coef[3] * math.log(v / SIGMA_SPEED_REF_MPS)
    if coef.shape[0] > N_STATE_FEATURES:
        z += coef[4] * math.log(max(own_sigma_rad, SIGMA_FLOOR_RAD))
    return max(scale * math.exp(z), SIGMA_FLOOR_RAD)


@njit(cache=True)
def _sigma_rows(coef: np.ndarray, scale: float, bounds: np.ndarray, ay: np.ndarray,
                v: np.ndarray, own: np.ndarray, out: np.ndarray) -> None:
    for i in range(ay.shape[0]):
        out[i] = sigma_row(coef, scale, bounds, ay[i], v[i], own[i])


def _features(ay_mps2: FloatArray, speed_mps: FloatArray,
              own_sigma_rad: FloatArray | None) -> FloatArray:
    """The feature matrix [1, a, a², ln(v/v₀) (, ln σ_own)] of :func:`sigma_row` (inside
    the data's own range: no bounds)."""
    a = np.abs(ay_mps2) / G_MPS2
    v = np.where(np.isfinite(speed_mps), np.maximum(speed_mps, MIN_SIGMA_SPEED_MPS),
                 SIGMA_SPEED_REF_MPS)
    cols = [np.ones_like(a), a, a * a, np.log(v / SIGMA_SPEED_REF_MPS)]
    if own_sigma_rad is not None:
        cols.append(np.log(np.maximum(own_sigma_rad, SIGMA_FLOOR_RAD)))
    return np.column_stack(cols)


@dataclass(frozen=True)
class SigmaModel:
    """The coefficients of σ (module docstring) and how they were obtained."""

    coef: tuple[float, ...]
    scale: float = 1.0
    #: "uncalibrated" (σ = σ_own) or the data it was calibrated on, in words.
    calibrated_on: str = "uncalibrated"
    n_samples: int = 0
    #: Shares of the held-out calibration residuals within ±1σ and ±2σ, and their mean NLL.
    coverage_1sigma: float = math.nan
    coverage_2sigma: float = math.nan
    nll: float = math.nan
    #: The range of the calibration data the state features are held in: |ay| (m/s²) and
    #: the speed (m/s).
    ay_max_mps2: float = math.inf
    speed_min_mps: float = MIN_SIGMA_SPEED_MPS
    speed_max_mps: float = math.inf

    @classmethod
    def uncalibrated(cls) -> SigmaModel:
        """σ = σ_own."""
        return cls((0.0, 0.0, 0.0, 0.0, 1.0))

    @property
    def uses_own_sigma(self) -> bool:
        return len(self.coef) > N_STATE_FEATURES

    @property
    def is_calibrated(self) -> bool:
        return self.calibrated_on != "uncalibrated"

    def sigma(self, ay_mps2: FloatArray, speed_mps: FloatArray,
              own_sigma_rad: FloatArray | None) -> FloatArray:
        """σ per sample, rad (NaN where σ_own is needed and not finite)."""
        n = ay_mps2.shape[0]
        own = (np.full(n, np.nan) if own_sigma_rad is None
               else np.ascontiguousarray(own_sigma_rad, dtype=np.float64))
        out = np.empty(n)
        _sigma_rows(self._coef_array, self.scale, self._bounds,
                    np.ascontiguousarray(ay_mps2, np.float64),
                    np.ascontiguousarray(speed_mps, np.float64), own, out)
        if self.uses_own_sigma:
            out[~np.isfinite(own)] = np.nan
        return out

    def sigma_one(self, ay_mps2: float, speed_mps: float, own_sigma_rad: float) -> float:
        """σ of one streaming sample (the same compiled arithmetic as :meth:`sigma`)."""
        if self.uses_own_sigma and not math.isfinite(own_sigma_rad):
            return math.nan
        return float(sigma_row(self._coef_array, self.scale, self._bounds, ay_mps2, speed_mps,
                               own_sigma_rad))

    @property
    def _coef_array(self) -> FloatArray:
        arr = self.__dict__.get("_arr")
        if arr is None:
            arr = np.asarray(self.coef, dtype=np.float64)
            object.__setattr__(self, "_arr", arr)
        return arr

    @property
    def _bounds(self) -> FloatArray:
        arr = self.__dict__.get("_bnd")
        if arr is None:
            arr = np.array([self.ay_max_mps2, self.speed_min_mps, self.speed_max_mps])
            object.__setattr__(self, "_bnd", arr)
        return arr

    # ------------------------------------------------------------ persistence
    def to_dict(self) -> dict[str, Any]:
        """JSON-able (NaN as None)."""
        def num(x: float) -> float | None:
            return None if not math.isfinite(x) else float(x)
        return {"coef": [float(c) for c in self.coef], "scale": float(self.scale),
                "features": ["1", "|ay|/g", "(|ay|/g)^2", "ln(v/10 m/s)",
                             *(["ln sigma_own"] if self.uses_own_sigma else [])],
                "calibrated_on": self.calibrated_on, "n_samples": self.n_samples,
                "coverage_1sigma": num(self.coverage_1sigma),
                "coverage_2sigma": num(self.coverage_2sigma), "nll": num(self.nll),
                "ay_max_mps2": num(self.ay_max_mps2), "speed_min_mps": float(self.speed_min_mps),
                "speed_max_mps": num(self.speed_max_mps)}

    @classmethod
    def from_dict(cls, d: dict[str, Any], origin: str = "artifact") -> SigmaModel:
        try:
            coef = tuple(float(c) for c in d["coef"])
            if len(coef) not in (N_STATE_FEATURES, N_STATE_FEATURES + 1):
                raise ValueError(f"{len(coef)} coefficients")
            def num(x: Any) -> float:
                return math.nan if x is None else float(x)
            def bound(x: Any) -> float:
                return math.inf if x is None else float(x)
            return cls(coef, float(d["scale"]), str(d["calibrated_on"]), int(d["n_samples"]),
                       num(d.get("coverage_1sigma")), num(d.get("coverage_2sigma")),
                       num(d.get("nll")), bound(d.get("ay_max_mps2")),
                       float(d.get("speed_min_mps", MIN_SIGMA_SPEED_MPS)),
                       bound(d.get("speed_max_mps")))
        except (KeyError, TypeError, ValueError) as e:
            raise ArtifactError(f"{origin}: unreadable σ model ({e})") from None


def coverage(error_rad: FloatArray, sigma_rad: FloatArray, k: float) -> float:
    """Share of |e| ≤ k·σ."""
    return float(np.mean(np.abs(error_rad) <= k * sigma_rad)) if error_rad.size else math.nan


def gaussian_nll(error_rad: ArrayLike, sigma_rad: ArrayLike) -> FloatArray:
    """Negative log-likelihood of each error under N(0, σ²): ½·ln(2πσ²) + e²/(2σ²), nats."""
    e = np.asarray(error_rad, dtype=np.float64)
    s = np.asarray(sigma_rad, dtype=np.float64)
    out: FloatArray = 0.5 * np.log(2.0 * np.pi * s * s) + 0.5 * (e / s) ** 2
    return out


def _fit_log_sigma(phi: FloatArray, e: FloatArray) -> FloatArray:
    """w minimising mean(φw + e²/(2 exp(2φw))) + (RIDGE/2)·|w₁…|² by Newton's method (the
    Gaussian NLL up to a constant; strictly convex)."""
    n, k = phi.shape
    e2 = e * e
    w = np.zeros(k)
    w[0] = 0.5 * math.log(max(float(np.mean(e2)), SIGMA_FLOOR_RAD**2))
    pen = np.full(k, RIDGE)
    pen[0] = 0.0
    for _ in range(100):
        r = e2 * np.exp(-2.0 * (phi @ w))
        grad = phi.T @ (1.0 - r) / n + pen * w
        hess = (phi.T * (2.0 * r)) @ phi / n + np.diag(pen) + 1e-12 * np.eye(k)
        step = np.linalg.solve(hess, grad)
        # damped: never change log σ by more than 1 per iteration
        step *= min(1.0, 1.0 / max(float(np.abs(phi @ step).max()), 1e-300))
        w -= step
        if float(np.abs(step).max()) < 1e-9:
            break
    return w


def _coverage_scale(e: FloatArray, s: FloatArray) -> float:
    """The factor c for which max(|cov(±cσ) − 68.27 %|, |cov(±2cσ) − 95.45 %|) is least."""
    ratio = np.sort(np.abs(e) / s)
    n = ratio.size
    grid = np.exp(np.linspace(-2.0, 2.0, 801))
    c1 = np.searchsorted(ratio, grid, side="right") / n
    c2 = np.searchsorted(ratio, 2.0 * grid, side="right") / n
    miss = np.maximum(np.abs(c1 - NOMINAL_1SIGMA), np.abs(c2 - NOMINAL_2SIGMA))
    return float(grid[int(np.argmin(miss))])


def calibrate_sigma(error_rad: FloatArray, ay_mps2: FloatArray, speed_mps: FloatArray,
                    own_sigma_rad: FloatArray | None, calibrated_on: str,
                    held_out: NDArray[np.bool_] | None = None) -> SigmaModel | None:
    """The σ model fitted to residuals ``error_rad`` (module docstring): the coefficients w on
    all of them, the factor c on the ``held_out`` ones (residuals of data the observer was not
    fitted on; all when None or when fewer than :data:`MIN_CALIBRATION_SAMPLES` are held out),
    so that in-sample optimism of the fitted part does not shrink σ. None with fewer than
    :data:`MIN_CALIBRATION_SAMPLES` finite residuals."""
    phi = _features(ay_mps2, speed_mps, own_sigma_rad)
    ok = np.isfinite(error_rad) & np.all(np.isfinite(phi), axis=1)
    if int(ok.sum()) < MIN_CALIBRATION_SAMPLES:
        return None
    w = _fit_log_sigma(phi[ok], error_rad[ok])
    v_ok = speed_mps[ok & np.isfinite(speed_mps)]
    bounds = {"ay_max_mps2": float(np.max(np.abs(ay_mps2[ok]))),
              "speed_min_mps": max(float(v_ok.min()), MIN_SIGMA_SPEED_MPS) if v_ok.size
              else MIN_SIGMA_SPEED_MPS,
              "speed_max_mps": float(v_ok.max()) if v_ok.size else math.inf}
    shape = SigmaModel(tuple(float(x) for x in w), 1.0, calibrated_on, int(ok.sum()),
                       **bounds)
    s = shape.sigma(ay_mps2, speed_mps, own_sigma_rad)
    held = ok if held_out is None else ok & held_out
    if int(held.sum()) < MIN_CALIBRATION_SAMPLES:
        held = ok
    c = _coverage_scale(error_rad[held], s[held])
    e, s = error_rad[held], c * s[held]
    return SigmaModel(shape.coef, c, calibrated_on, int(ok.sum()), coverage(e, s, 1.0),
                      coverage(e, s, 2.0), float(np.mean(gaussian_nll(e, s))), **bounds)


# ------------------------------------------------------------------ which residuals calibrate σ
class Residuals(NamedTuple):
    """Residuals β̂ − β_ref (rad) and the σ model's state (ay, speed, own σ) at them."""

    e: FloatArray
    ay: FloatArray
    v: FloatArray
    own: FloatArray | None


@dataclass(frozen=True)
class CalibratedSigma:
    """What a σ calibration gives an observer (:meth:`Observer.set_sigma
    <sideslip.observers.Observer.set_sigma>`): its σ model, or None where none could be fitted
    (the observer keeps the σ it has), and the note that says on what, in words."""

    model: SigmaModel | None
    note: str


def n_reference(recordings: Sequence[Recording]) -> int:
    """Samples of ``recordings`` with a usable reference."""
    return sum(int(usable_reference(r).sum()) for r in recordings
               if "beta_ref_rad" in r and len(r) >= 2)


@dataclass(frozen=True)
class SigmaCalibration:
    """The policy that chooses the residuals σ is calibrated on, and the calibration
    (:func:`calibrate_sigma`): the shape on every residual at hand, the scale on held-out ones
    only. Like scikit-learn's ``CalibratedClassifierCV`` it reaches the observer only through
    its public interface: :meth:`Observer.held_out_residuals
    <sideslip.observers.Observer.held_out_residuals>`, and, for out-of-fold copies, the
    constructor with :meth:`~sideslip.observers.Observer.get_config` and
    :meth:`~sideslip.observers.Observer.fit` (``calibrate=False``, with the observer's own
    input-monitor limits). It reads two facts the observer declares:
    ``learns_from_data`` (False: its training residuals are as held out as the validation
    ones) and ``sigma_calibration_uses_train`` (True: it fits a handful of parameters, its
    in-sample training residuals may shape σ).

    Held out are the residuals of the validation recordings and, for an observer that learns
    nothing, those of the training ones too. Where the validation part holds fewer than
    ``min_held_out_samples`` reference samples (one or two blocks: its errors say more about
    those blocks than about the next drive), the training pieces add out-of-fold residuals:
    the copies the observer's own fit cross-fitted
    (:meth:`~sideslip.observers.Observer.out_of_fold_copies`), else ``folds`` interleaved
    folds, each scored by a copy fitted on the others."""

    #: Fewest held-out reference samples before out-of-fold residuals are added.
    min_held_out_samples: int = MIN_HELD_OUT_SAMPLES
    #: Folds of the out-of-fold copies σ makes itself.
    folds: int = SIGMA_FOLDS

    def calibrate(self, observer: Observer, train: Sequence[Recording],
                  validation: Sequence[Recording] | None) -> CalibratedSigma:
        """σ of the fitted ``observer``, which learned from ``train`` (``validation`` held
        out), by the policy of the class docstring."""
        val = observer.held_out_residuals(validation or ())
        held: list[Residuals] = list(val)
        fitted: list[Residuals] = []
        what = "validation recordings"
        if not observer.learns_from_data:
            held += observer.held_out_residuals(train)
            what = "validation and training recordings (nothing is fitted on them)"
        else:
            if observer.sigma_calibration_uses_train:
                fitted = observer.held_out_residuals(train)
                what = "validation and training recordings"
            if n_reference(validation or ()) < self.min_held_out_samples:
                folds = self.out_of_fold(observer, train, validation)
                if folds:
                    factor = (1.0 if observer.sigma_calibration_uses_train
                              else self.out_of_fold_factor(val, [c for c, _ in folds],
                                                           validation or ()))
                    held += [x._replace(e=factor * x.e) for copy, fold in folds
                             for x in copy.held_out_residuals(fold)]
                    what += (f", out-of-fold residuals of the training recordings "
                             f"({self.folds} folds, ×{factor:.3f}) for the scale")
        return self.from_residuals(held, fitted, what)

    def from_residuals(self, held_out: Sequence[Residuals], fitted: Sequence[Residuals] = (),
                       what: str = "validation recordings") -> CalibratedSigma:
        """σ fitted to the residuals ``held_out`` (of recordings the observer did not learn
        from) and ``fitted`` (in-sample; the shape only), :func:`calibrate_sigma`; ``what``
        says which recordings, in words. The fleet trainer calls it with the validation
        residuals it gathered drive by drive."""
        parts = [*held_out, *fitted]
        if not parts:
            return CalibratedSigma(None, f"not calibrated: no {what} with a reference")
        held = [np.full(x.e.size, i < len(held_out)) for i, x in enumerate(parts)]
        own_parts = [x.own for x in parts if x.own is not None]
        own = np.concatenate(own_parts) if len(own_parts) == len(parts) else None
        model = calibrate_sigma(np.concatenate([x.e for x in parts]),
                                np.concatenate([x.ay for x in parts]),
                                np.concatenate([x.v for x in parts]), own, what,
                                np.concatenate(held))
        if model is None:
            return CalibratedSigma(None, f"not calibrated: too few usable samples in the {what}")
        return CalibratedSigma(model, f"calibrated on {model.n_samples} samples of the {what}")

    def out_of_fold(self, observer: Observer, train: Sequence[Recording],
                    validation: Sequence[Recording] | None
                    ) -> list[tuple[Observer, Sequence[Recording]]]:
        """(copy fitted without them, pieces) of the out-of-fold residuals: the observer's own
        :meth:`~sideslip.observers.Observer.out_of_fold_copies` where its fit made any, else
        one per :attr:`folds` interleaved fold of the training pieces with a reference, each
        copy (its constructor from ``get_config()``) fitted on the other folds with the
        observer's input-monitor limits (those of all its training drives, as the observer
        sees them); none with fewer pieces than folds."""
        own = list(observer.out_of_fold_copies())
        if own:
            return own
        pieces = [r for r in train if "beta_ref_rad" in r and len(r) >= 2]
        if len(pieces) < self.folds:
            return []
        folds = [pieces[k::self.folds] for k in range(self.folds)]
        out: list[tuple[Observer, Sequence[Recording]]] = []
        for k, fold in enumerate(folds):
            copy = type(observer)(observer.vehicle, **observer.get_config())
            copy.fit([p for j, f in enumerate(folds) if j != k for p in f], validation,
                     calibrate=False, monitor_thresholds=observer.monitor_thresholds)
            out.append((copy, fold))
        return out

    def out_of_fold_factor(self, mine: Sequence[Residuals], copies: Sequence[Observer],
                           validation: Sequence[Recording]) -> float:
        """What a learned observer's out-of-fold residuals are multiplied by: each copy
        learned from (F − 1)/F of the training pieces, so it errs more than the observer; the
        factor is their RMS ratio on the validation recordings, which none of them learned
        from, √(Σ e²_observer / Σ e²_copies) (``mine``: the observer's residuals there; the
        block's own difficulty cancels in the ratio), held in [0.5, 1.5]; 1 without
        validation residuals. (An observer that fits a handful of parameters loses little with
        fewer pieces; there one copy's divergence on the validation block would only add
        noise, so its factor is 1: :meth:`calibrate`.)"""
        theirs = [x.e for c in copies for x in c.held_out_residuals(validation)]
        if not mine or not theirs:
            return 1.0
        e_m, e_c = np.concatenate([x.e for x in mine]), np.concatenate(theirs)
        if e_m.size < 2 or not np.any(e_c):
            return 1.0
        ratio = math.sqrt(float(np.mean(e_m**2)) / float(np.mean(e_c**2)))
        return min(max(ratio, 0.5), 1.5)


#: The σ calibration of :meth:`Observer.fit <sideslip.observers.Observer.fit>` and of the
#: fleet trainer (:mod:`sideslip.commands.fleet_train`).
SIGMA_CALIBRATION = SigmaCalibration()
