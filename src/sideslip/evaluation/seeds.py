"""Results over training seeds: a learned observer is trained and scored once per seed.

The seeds are 0, 1, …, N−1, fixed before training (the ``seed`` field of the training
configuration: weight initialisation, batch order, dropout); every seed is trained on the same
training split and scored on the same test samples, and nothing is selected per seed on the
test split. Per score the result is the median over seeds with its range (min, max), and each
seed's scores are kept. Physics observers (kinematic, EKF) are deterministic: they run once
whatever N, and their results carry no per-seed list.

Which seed's estimates the report draws is a reporting choice, not a model selection: the seed
whose overall test MAE is the (lower) median over seeds (:attr:`SeededEvaluation.median_index`).
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..observers import observer_config, observer_traits
from .metrics import json_safe
from .noise import within_noise_floor
from .protocol import EvaluationResult, SegmentResult

#: Training seeds of ``sideslip benchmark`` unless told otherwise.
BENCHMARK_SEEDS = 3
#: The scores of a scenario, a bin, a segment or a surface in ``results.json``.
SCORE_KEYS = ("mae_mrad", "rmse_mrad", "p95_mrad", "max_mrad", "bias_mrad", "n",
              "coverage_1sigma", "coverage_2sigma", "nll", "n_sigma", "coverage_1sigma_se",
              "coverage_2sigma_se", "n_blocks")


def default_seeds(preset: str, data_path: str | None = None) -> int:
    """Training seeds of ``sideslip benchmark`` unless told: :data:`BENCHMARK_SEEDS` for the
    paper preset and for logs, 1 for the quick preset (a first look, ≤ 2 min on 2 cores:
    its ranges over seeds would not be read)."""
    return 1 if preset == "quick" and data_path is None else BENCHMARK_SEEDS


def observer_seeds(name: str, n_seeds: int) -> tuple[int, ...] | None:
    """The training seeds of observer ``name``: 0…``n_seeds``−1 for a learned observer, None
    for a deterministic (physics) one, which runs once."""
    if n_seeds < 1:
        raise ConfigError(f"--n-seeds must be at least 1, got {n_seeds}")
    return tuple(range(n_seeds)) if observer_traits(name).learned else None


def seeded_config(name: str, preset: str, inputs: Sequence[str] | None,
                  seed: int | None) -> dict[str, Any]:
    """Constructor keywords of observer ``name`` (:func:`~sideslip.observers.observer_config`)
    with the training seed ``seed`` (None: the observer's own configuration)."""
    cfg = observer_config(name, preset, inputs)
    return cfg if seed is None else {**cfg, "seed": seed}


def over_seeds(objects: Sequence[dict[str, Any]], seeds: Sequence[int] | None
               ) -> dict[str, Any]:
    """Scores of several seeds (same keys, numbers or None) as one object: each key's median
    over the seeds that have it (None where none has), ``range`` {key: [min, max]} and
    ``seeds`` [{``seed``, scores…}] in seed order. One object (one seed, or a deterministic
    observer): that object unchanged."""
    if len(objects) == 1:
        return dict(objects[0])
    if seeds is None or len(seeds) != len(objects):
        raise ValueError(f"{len(objects)} score objects for seeds {seeds}")
    out: dict[str, Any] = {}
    rng: dict[str, list[float | int] | None] = {}
    for k in objects[0]:
        vals = [o[k] for o in objects if o.get(k) is not None]
        if not vals:
            out[k], rng[k] = None, None
            continue
        ints = all(isinstance(v, int) for v in vals)
        out[k] = statistics.median_low(vals) if ints else float(np.median(vals))
        rng[k] = [min(vals), max(vals)]
    out["range"] = rng
    out["seeds"] = [{"seed": s, **o} for s, o in zip(seeds, objects, strict=True)]
    return out


def _scores(d: dict[str, Any], keys: Sequence[str] | None) -> dict[str, Any]:
    return dict(d) if keys is None else {k: d.get(k) for k in keys}


@dataclass(frozen=True)
class SeededEvaluation:
    """One observer's results over its training seeds (one run for a deterministic one)."""

    observer: str
    #: The training seeds, in the order of ``runs``; None: a deterministic observer.
    seeds: tuple[int, ...] | None
    runs: tuple[EvaluationResult, ...]

    def __post_init__(self) -> None:
        n = 1 if self.seeds is None else len(self.seeds)
        if len(self.runs) != n or n == 0:
            raise ValueError(f"{self.observer}: {len(self.runs)} runs for seeds {self.seeds}")

    @property
    def median_index(self) -> int:
        """Index of the run whose overall MAE is the lower median over the runs."""
        mae = [r.scenarios["overall"].mae_mrad for r in self.runs]
        order = sorted(range(len(mae)), key=lambda i: (np.nan_to_num(mae[i], nan=np.inf), i))
        return order[(len(order) - 1) // 2]

    @property
    def median_run(self) -> EvaluationResult:
        return self.runs[self.median_index]

    def seed_info(self) -> dict[str, Any]:
        """``n_seeds``, ``seed_values`` (None: deterministic), ``deterministic`` and
        ``median_seed`` (the seed of :attr:`median_index`; None: deterministic)."""
        return {"n_seeds": len(self.runs), "seed_values": None if self.seeds is None
                else list(self.seeds), "deterministic": self.seeds is None,
                "median_seed": None if self.seeds is None else self.seeds[self.median_index]}

    def scenario(self, name: str, keys: Sequence[str] | None = None) -> dict[str, Any]:
        """Scores of scenario ``name`` (only ``keys``; None: all) over the seeds."""
        return over_seeds([_scores(r.scenarios[name].to_dict(), keys) for r in self.runs],
                          self.seeds)

    def bins(self, keys: Sequence[str] | None = None) -> list[dict[str, Any]]:
        """Scores per |ay| bin over the seeds (every run scores the same samples, so the bins
        are the same)."""
        return [{"ay_lo_g": per[0]["ay_lo_g"], "ay_hi_g": per[0]["ay_hi_g"],
                 **over_seeds([_scores(b["stats"].to_dict(), keys) for b in per], self.seeds)}
                for per in zip(*(r.bins for r in self.runs), strict=True)]

    def segments(self, keys: Sequence[str] | None = None) -> list[dict[str, Any]]:
        """Scores per scored segment over the seeds, with the segment's place."""
        return [{**_segment_place(per[0]),
                 **over_seeds([_scores(s.stats.to_dict(), keys) for s in per], self.seeds)}
                for per in zip(*(r.segments for r in self.runs), strict=True)]

    def segment(self, seg: SegmentResult | None, keys: Sequence[str] | None = None
                ) -> dict[str, Any]:
        """Scores of the segment at ``seg``'s recording and block over the seeds (n = 0 where
        there is none)."""
        empty: dict[str, Any] = {**dict.fromkeys(keys or SCORE_KEYS), "n": 0}
        if seg is None:
            return empty
        found = [[s for s in r.segments if (s.recording, s.block) == (seg.recording, seg.block)]
                 for r in self.runs]
        if not all(found):
            return empty
        return over_seeds([_scores(f[0].stats.to_dict(), keys) for f in found], self.seeds)

    def reliability(self) -> dict[str, Any] | None:
        """The reliability curve (:func:`~.metrics.reliability`) over the seeds: per nominal
        level the median observed share, its ``range`` and each seed's curve."""
        curves = [r.reliability for r in self.runs]
        have = [(s, c) for s, c in zip(self.seeds or [None], curves, strict=True)
                if c is not None]
        if not have:
            return None
        if len(self.runs) == 1:
            return dict(have[0][1])
        obs = np.array([c["observed"] for _, c in have])
        return {"nominal": have[0][1]["nominal"],
                "observed": [float(x) for x in np.median(obs, axis=0)],
                "range": [[float(lo), float(hi)] for lo, hi in zip(obs.min(0), obs.max(0),
                                                                  strict=True)],
                "n_sigma": have[0][1]["n_sigma"],
                "seeds": [{"seed": s, "observed": c["observed"]} for s, c in have]}

    def timings(self) -> dict[str, Any]:
        """Fit and estimate time summed over the seeds, samples/s the median, and each seed's
        times (more than one run)."""
        ts = [r.timings for r in self.runs]
        if len(ts) == 1:
            return dict(ts[0])
        return {"fit_s": sum(t.get("fit_s", 0.0) for t in ts),
                "estimate_s": sum(t.get("estimate_s", 0.0) for t in ts),
                "estimate_samples_per_s": float(np.median([t["estimate_samples_per_s"]
                                                           for t in ts])),
                "per_seed": [{"seed": s, **t} for s, t in zip(self.seeds or (), ts,
                                                              strict=True)]}

    def to_dict(self) -> dict[str, Any]:
        """The ``evaluate --json`` document: the layout of
        :meth:`~.protocol.EvaluationResult.to_dict` with every score over the seeds, plus
        :meth:`seed_info`; counts, observer settings and what it was trained on are those of
        the median seed's run."""
        med = self.median_run
        overall = self.scenario("overall")
        return {
            "observer": self.observer, "data": med.data, "part": med.part,
            **self.seed_info(),
            "scenarios": {k: self.scenario(k) for k in med.scenarios},
            "bins": self.bins(),
            "segments": self.segments(),
            "counts": med.counts,
            "timings": self.timings(),
            "observer_info": med.observer_info,
            "trained_on": med.trained_on,
            "reliability": self.reliability(),
            "noise_floor": med.noise_floor,
            "within_noise_floor": within_noise_floor(overall["mae_mrad"], med.noise_floor),
            "scenario_basis": med.scenario_basis,
        }


def _segment_place(s: SegmentResult) -> dict[str, Any]:
    return json_safe({"recording": s.recording, "block": s.block, "t0_s": s.t0_s,
                      "t1_s": s.t1_s, "max_ay_g": s.max_ay_g, "scenario": s.scenario})
