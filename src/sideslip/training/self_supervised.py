"""Self-supervised fine-tuning of a correction network on drives without a reference sensor.

A hybrid observer's estimate is β̂ = β̂_core + c·μ: the physics core's β̂ plus the network's
standardised correction μ (c = the target scale times the correction gain). Where the car has
no reference sensor, three relations still hold that need none (``../shared/notes`` of the
project, issue 24):

* **the rigid-body identity** of planar motion at the centre of gravity,

      β̇ = (a_y·cos β − a_x·sin β) / v − r,

  kinematics, not a tire model: over a window of h steps the change of β̂ must equal the
  integral of its right-hand side, evaluated with the measured a_x, a_y, r, v and β̂ itself,

      e_k = β̂_{k+h} − β̂_k − Σ_{j=k}^{k+h−1} Δt_j·((a_y,j cos β̂_j − a_x,j sin β̂_j)/v_j − r_j);

  the identity fixes β̇, not β, and a sensor bias integrates to a ramp, so it is used over
  short windows only (``horizon_s``, default 0.5 s) and never as an integrator;
* **the low-excitation limit**: where |a_y| is small (below ``anchor_ay_mps2``) the tires
  carry almost no lateral force and β → β_kin, the kinematic bicycle side-slip;
* **mirror symmetry** β(S·x) = −β(x): built into the symmetric networks, free.

The loss over the masked-in steps of a window is

    L = w_rb·L_rb / L_rb⁰ + w_kin·L_kin / L_kin⁰ + w_prior·mean((μ − μ⁰)²)

with L_rb = mean(e²), L_kin = the mean of (β̂ − β_kin)² over the low-excitation steps, μ⁰ the
correction of the network before fine-tuning (the pre-trained teacher, e.g. trained on the
simulated twin) and L⁰ each term's value for the teacher on the training drives: the two
physics terms count as shares of what the teacher leaves, and the prior ties the network to
what it knew, in units of the correction's training scale. Validation (for early stopping) is
the same loss on held-out drives — no reference sample is read anywhere.

The physics columns of every step travel with the network's inputs as extra feature columns
(:func:`ssl_columns`): the windowed loop of :func:`~.sequences.train_sequence` cuts, shuffles
and batches them with the inputs, and the forward pass hands only the first ``n_inputs``
columns to the network. Knows no observer: the observer assembles the columns.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from ..errors import ConfigError
from .config import TrainConfig
from .loop import TrainHistory
from .sequences import SequenceData, train_sequence

FloatArray = NDArray[np.float64]

#: The physics columns appended to the network's inputs, in order.
SSL_COLUMNS = ("core_beta_rad", "ay_mps2", "ax_mps2", "yaw_rate_radps", "inv_speed_spm",
               "dt_s", "beta_kin_rad", "anchor", "teacher_mu", "identity_ok")
_I = {name: i for i, name in enumerate(SSL_COLUMNS)}


@dataclass(frozen=True)
class SelfSupervision:
    """Weights and windows of the self-supervised loss (module docstring)."""

    #: Window of the rigid-body identity, s.
    horizon_s: float = 0.5
    #: |a_y| below which β → β_kin is asked, m/s².
    anchor_ay_mps2: float = 0.5
    #: Speed below which the identity is not used (its 1/v), m/s.
    min_speed_mps: float = 3.0
    w_identity: float = 1.0
    w_kinematic: float = 1.0
    w_prior: float = 1.0

    def __post_init__(self) -> None:
        if not self.horizon_s > 0 or not self.anchor_ay_mps2 >= 0 or not self.min_speed_mps > 0:
            raise ConfigError(f"self-supervision: horizon_s > 0, anchor_ay_mps2 ≥ 0 and "
                              f"min_speed_mps > 0 (got {self.horizon_s}, {self.anchor_ay_mps2}, "
                              f"{self.min_speed_mps})")
        if min(self.w_identity, self.w_kinematic, self.w_prior) < 0:
            raise ConfigError("self-supervision: the loss weights must be ≥ 0")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def ssl_columns(core_beta_rad: FloatArray, ay_mps2: FloatArray, ax_mps2: FloatArray | None,
                yaw_rate_radps: FloatArray, speed_mps: FloatArray, dt_s: float,
                beta_kin_rad: FloatArray, teacher_mu: FloatArray,
                settings: SelfSupervision) -> NDArray[np.float32]:
    """The physics columns (:data:`SSL_COLUMNS`) of one drive, (n, 10): non-finite values 0
    and their steps out of the identity (``identity_ok`` 0) and of the anchor."""
    n = len(core_beta_rad)
    ax = np.zeros(n) if ax_mps2 is None else np.asarray(ax_mps2, dtype=np.float64)
    cols = [np.asarray(c, dtype=np.float64) for c in
            (core_beta_rad, ay_mps2, ax, yaw_rate_radps, speed_mps, beta_kin_rad, teacher_mu)]
    finite = np.all(np.isfinite(np.column_stack(cols)), axis=1)
    core, ay, ax, r, v, bkin, mu0 = (np.where(finite, c, 0.0) for c in cols)
    fast = finite & (v >= settings.min_speed_mps)
    inv_v = np.where(fast, 1.0 / np.maximum(v, settings.min_speed_mps), 0.0)
    anchor = (fast & (np.abs(ay) < settings.anchor_ay_mps2)).astype(np.float64)
    out = np.column_stack([core, ay, ax, r, inv_v, np.full(n, float(dt_s)), bkin, anchor, mu0,
                           fast.astype(np.float64)])
    return out.astype(np.float32)


def _parts(pred: torch.Tensor, mask: torch.Tensor, scale: float, horizon: int
           ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor,
                      torch.Tensor]:
    """Sums and weights of the three terms over a batch: (Σe², n_e, Σkin², n_kin, Σprior²,
    n)."""
    mu = pred[..., 0]
    p = pred[..., 2:]
    beta = p[..., _I["core_beta_rad"]] + scale * mu
    rate = ((p[..., _I["ay_mps2"]] * torch.cos(beta) - p[..., _I["ax_mps2"]] * torch.sin(beta))
            * p[..., _I["inv_speed_spm"]] - p[..., _I["yaw_rate_radps"]])
    dt = p[..., _I["dt_s"]]
    integral = torch.cumsum(rate * dt, dim=1)
    zero = torch.zeros_like(integral[:, :1])
    cum = torch.cat([zero, integral], dim=1)  # cum[k] = Σ_{j<k}
    ok = p[..., _I["identity_ok"]] * mask
    bad = torch.cumsum(torch.cat([zero, 1.0 - ok], dim=1), dim=1)  # bad[k] = Σ_{j<k} (1 − ok)
    h = horizon
    e = (beta[:, h:] - beta[:, :-h]) - (cum[:, h:-1] - cum[:, :-h - 1])
    clean = ((bad[:, h + 1:] - bad[:, :-h - 1]) == 0).to(e.dtype)  # steps k…k+h all ok
    e = e / scale
    anchor = p[..., _I["anchor"]] * mask
    kin = (beta - p[..., _I["beta_kin_rad"]]) / scale
    prior = mu - p[..., _I["teacher_mu"]]
    return (torch.sum(clean * e * e), torch.sum(clean), torch.sum(anchor * kin * kin),
            torch.sum(anchor), torch.sum(mask * prior * prior), torch.sum(mask))


class _Objective:
    """The loss, forward and validation :func:`~.sequences.train_sequence` is given."""

    def __init__(self, n_inputs: int, scale: float, horizon: int, settings: SelfSupervision
                 ) -> None:
        self.n_inputs, self.scale, self.horizon, self.s = n_inputs, scale, horizon, settings
        self.norm_rb, self.norm_kin = 1.0, 1.0

    def forward(self, model: torch.nn.Module, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = model(x[..., :self.n_inputs])
        return torch.cat([out, x[..., self.n_inputs:]], dim=-1)

    def combine(self, sums: Sequence[torch.Tensor]) -> torch.Tensor:
        e2, ne, k2, nk, p2, n = sums
        one = torch.ones((), dtype=e2.dtype)
        s = self.s
        return (s.w_identity * e2 / torch.maximum(ne, one) / self.norm_rb
                + s.w_kinematic * k2 / torch.maximum(nk, one) / self.norm_kin
                + s.w_prior * p2 / torch.maximum(n, one))

    def loss(self, pred: torch.Tensor, y: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self.combine(_parts(pred, mask, self.scale, self.horizon))

    def totals(self, model: torch.nn.Module, seqs: Sequence[SequenceData]
               ) -> list[torch.Tensor]:
        """The terms' sums over whole sequences, each from a zero history."""
        model.eval()
        acc = [torch.zeros((), dtype=torch.float64) for _ in range(6)]
        with torch.no_grad():
            for s in seqs:
                if len(s) <= self.horizon + 1 or not s.mask.any():
                    continue
                pred = self.forward(model, torch.from_numpy(s.x)[None])
                m = torch.from_numpy(s.mask.astype(np.float32))[None]
                for i, v in enumerate(_parts(pred, m, self.scale, self.horizon)):
                    acc[i] = acc[i] + v.double()
        model.train()
        return acc

    def validate(self, model: torch.nn.Module, seqs: Sequence[SequenceData]) -> float:
        return float(self.combine(self.totals(model, seqs)))


@dataclass
class SelfSupervisedHistory:
    """What fine-tuning did: the training loop's history and the loss terms before/after."""

    history: TrainHistory
    settings: SelfSupervision
    horizon_steps: int
    before: dict[str, float]
    after: dict[str, float]

    def to_dict(self) -> dict[str, object]:
        return {"settings": self.settings.to_dict(), "horizon_steps": self.horizon_steps,
                "terms_before": self.before, "terms_after": self.after,
                "history": self.history.to_dict()}


def _terms(sums: Sequence[torch.Tensor], scale: float) -> dict[str, float]:
    """The terms as RMS values: the identity's and β̂ − β_kin's in rad, the prior's in units of
    the standardised correction."""
    e2, ne, k2, nk, p2, n = (float(v) for v in sums)
    return {"identity_rms_rad": scale * float(np.sqrt(e2 / max(ne, 1.0))),
            "identity_steps": int(ne),
            "kinematic_rms_rad": scale * float(np.sqrt(k2 / max(nk, 1.0))),
            "kinematic_steps": int(nk), "prior_rms": float(np.sqrt(p2 / max(n, 1.0)))}


def train_self_supervised(model: torch.nn.Module, train: Sequence[SequenceData],
                          validation: Sequence[SequenceData] | None, config: TrainConfig, *,
                          n_inputs: int, scale: float, rate_hz: float,
                          settings: SelfSupervision, window_len: int, burn_in: int,
                          rng: np.random.Generator | None = None,
                          desc: str = "self-supervised") -> SelfSupervisedHistory:
    """Fine-tune ``model`` (a causal (μ, log σ) sequence network on the first ``n_inputs``
    columns of each sequence's ``x``; the rest are :func:`ssl_columns`) by the loss of the
    module docstring; β̂ = core + ``scale``·μ. The sequences' targets are not read."""
    horizon = max(1, int(round(settings.horizon_s * rate_hz)))
    if window_len <= burn_in + horizon + 1:
        raise ConfigError(f"self-supervision: window_len ({window_len}) must exceed the "
                          f"burn-in ({burn_in}) plus the identity's window ({horizon} steps)")
    if not scale > 0:
        raise ConfigError(f"self-supervision: the correction scale must be > 0, got {scale}")
    obj = _Objective(n_inputs, float(scale), horizon, settings)
    start = obj.totals(model, train)
    before = _terms(start, scale)
    if before["identity_steps"] == 0:
        raise ConfigError("self-supervision: no window of the training drives has the speed "
                          f"(≥ {settings.min_speed_mps} m/s) and finite inputs the rigid-body "
                          "identity needs")
    obj.norm_rb = max((before["identity_rms_rad"] / scale) ** 2, 1e-12)
    obj.norm_kin = max((before["kinematic_rms_rad"] / scale) ** 2, 1e-12)
    hist = train_sequence(model, train, validation, config, chunk_len=window_len,
                          burn_in=burn_in, rng=rng, desc=desc, forward=obj.forward,
                          loss=obj.loss, validate=obj.validate)
    return SelfSupervisedHistory(hist, settings, horizon, before, _terms(obj.totals(model, train), scale))
