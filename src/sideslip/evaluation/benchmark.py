"""The paper's experiment as one computation: data -> split -> fit every observer -> score.

``run_benchmark`` returns a :class:`BenchmarkResult` with every number the report shows and the
time series its figures need; :mod:`sideslip.report` only renders it (no computation there).

Tables II-IV of the paper are MAE on the whole test set, on one *normal* maneuver (max |ay|
= 0.35 g, city) and on one *dynamic* maneuver (max |ay| = 0.85 g, test track). Here the
maneuvers are the scored test segments (30 s blocks) whose max |ay| is closest to 0.35 g among
the normal ones and closest to 0.85 g among the dynamic ones; the aggregate over all normal and
all dynamic test blocks is reported beside them.

Learned observers are trained with the seeds 0…N−1 (:mod:`.seeds`): every number is the median
over the seeds with its range, each seed's scores kept; the figures draw the estimates of the
seed whose overall test MAE is the median. Physics observers run once.
"""

from __future__ import annotations

import math
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np

from ..observers import (
    Estimate,
    Monitored,
    make_observer,
    observer_label,
    observer_names,
    observer_traits,
)
from ..observers.filters import tuning
from ..signals.derived import smoothed_abs_ay, usable_reference
from ..signals.memo import memoising, memoising_forever
from ..signals.recording import Recording
from ..units import G_MPS2
from ..vehicle.presets import VehicleParams
from .metrics import error_stats
from .noise import reference_noise_floor, within_noise_floor
from .protocol import EvaluationResult, ProtocolConfig, SegmentResult, closest_segment, score
from .runtime import DataSize, Pace, fit_order, fit_s, waits_for
from .seeds import (
    BENCHMARK_SEEDS,
    SCORE_KEYS,
    SeededEvaluation,
    observer_seeds,
    over_seeds,
    seeded_config,
)
from .split import TEST, DatasetSplit, scoring_split, split_recordings, training_split


def mu_label(mu: float) -> str:
    """Road surface class of a friction coefficient (the paper's 'varying weather')."""
    if not math.isfinite(mu):
        return "unknown"
    return "dry" if mu >= 0.85 else ("wet" if mu >= 0.5 else "snow")


@dataclass(frozen=True)
class BenchmarkConfig:
    preset: str = "paper"
    #: Observers of the paper's comparison, in the order of its tables, plus our additions.
    observers: tuple[str, ...] = field(default_factory=observer_names)
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)
    #: Input channels of the learned observers (None: their default).
    inputs: tuple[str, ...] | None = None
    normal_target_g: float = 0.35
    dynamic_target_g: float = 0.85
    #: Training seeds of each learned observer (0…N−1; physics observers run once).
    n_seeds: int = BENCHMARK_SEEDS


@dataclass(frozen=True)
class ManeuverTrace:
    """Time series of one picked maneuver for the figures."""

    name: str
    recording: str
    t0_s: float
    t1_s: float
    max_ay_g: float
    t_s: np.ndarray
    beta_ref_rad: np.ndarray
    ay_mps2: np.ndarray
    #: β̂ of each observer (a learned one: its median seed's, :mod:`.seeds`).
    beta_hat_rad: dict[str, np.ndarray]
    scored: np.ndarray
    #: Index span of the largest β rise within 6 s (paper Fig. 6).
    rise: tuple[int, int] = (0, 0)
    #: Index of the highest |ay| (paper Fig. 8).
    peak_index: int = 0


@dataclass
class BenchmarkResult:
    config: BenchmarkConfig
    data: dict[str, Any]
    results: dict[str, SeededEvaluation]
    maneuvers: dict[str, SegmentResult | None]
    traces: dict[str, ManeuverTrace]
    per_mu: dict[str, dict[str, dict[str, Any]]]
    noise_floor: dict[str, Any]
    timings: dict[str, dict[str, Any]]
    observer_info: dict[str, dict[str, Any]]
    recordings: Sequence[Recording] = field(repr=False, default=())

    def to_json(self) -> dict[str, Any]:
        """The ``results.json`` document (every number the report shows)."""
        obs: dict[str, Any] = {}
        for name, res in self.results.items():
            d: dict[str, Any] = {"overall": res.scenario("overall", SCORE_KEYS)}
            for scen in ("normal", "dynamic"):
                d[scen] = res.segment(self.maneuvers.get(scen), SCORE_KEYS)
                d[f"{scen}_all"] = res.scenario(scen, SCORE_KEYS)
            d.update(res.seed_info())
            d["within_noise_floor"] = within_noise_floor(d["overall"]["mae_mrad"],
                                                         self.noise_floor)
            obs[name] = d
        first = next(iter(self.results.values()), None)
        return {
            "observers": obs,
            "labels": {k: observer_label(k) for k in self.results},
            "seeds": {"n_seeds": self.config.n_seeds,
                      "values": list(range(self.config.n_seeds)),
                      "rule": "learned observers are trained once per seed 0..N-1 (fixed "
                              "before training) and scored on the same test samples; each "
                              "score is the median over the seeds, with its range and each "
                              "seed's value; physics observers are deterministic and run once"},
            "maneuvers": {k: (None if s is None else {
                "recording": s.recording, "block": s.block, "t0_s": s.t0_s, "t1_s": s.t1_s,
                "max_ay_g": s.max_ay_g}) for k, s in self.maneuvers.items()},
            "bins": {k: r.bins(SCORE_KEYS) for k, r in self.results.items()},
            "reliability": {k: r.reliability() for k, r in self.results.items()},
            "per_mu": self.per_mu,
            "noise_floor": self.noise_floor,
            "timings": self.timings,
            "counts": first.median_run.counts if first else {},
            "observer_info": self.observer_info,
            "data": self.data,
        }


def _per_mu(split: DatasetSplit, estimates: Sequence[Estimate],
            cfg: ProtocolConfig) -> dict[str, dict[str, Any]]:
    """Scores of the test samples per road surface (:func:`mu_label`)."""
    groups: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for rs, est in zip(split.recordings, estimates, strict=True):
        rec = rs.recording
        m = (rs.part == TEST) & usable_reference(rec, cfg.min_speed_mps)
        sig = np.full(len(rec), np.nan) if est.sigma_rad is None else est.sigma_rad
        groups.setdefault(mu_label(rec.meta.mu), []).append(
            (est.beta_rad[m] - rec["beta_ref_rad"][m], sig[m]))
    out = {}
    for k, v in sorted(groups.items()):
        st = error_stats(np.concatenate([e for e, _ in v]), np.concatenate([x for _, x in v]))
        out[k] = {key: st.to_dict()[key] for key in SCORE_KEYS}
    return out


def _per_mu_over_seeds(per_seed: Sequence[dict[str, dict[str, Any]]],
                       seeds: tuple[int, ...] | None) -> dict[str, dict[str, Any]]:
    """:func:`_per_mu` of each seed as one table over the seeds (:func:`.seeds.over_seeds`)."""
    return {k: over_seeds([p[k] for p in per_seed], seeds) for k in per_seed[0]}


def _largest_rise(t: np.ndarray, beta: np.ndarray, window_s: float = 6.0) -> tuple[int, int]:
    """Index span of the largest |Δβ| within ``window_s`` (paper Fig. 6)."""
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.02
    w = max(1, int(window_s / dt))
    if beta.size <= w:
        return 0, beta.size
    rise = np.abs(beta[w:] - beta[:-w])
    i = int(np.argmax(rise))
    pad = w // 3
    return max(0, i - pad), min(beta.size, i + w + pad)


def _trace(name: str, seg: SegmentResult | None, split: DatasetSplit,
           estimates: dict[str, list[Estimate]], cfg: ProtocolConfig) -> ManeuverTrace | None:
    if seg is None:
        return None
    for ri, rs in enumerate(split.recordings):
        if rs.recording.meta.name != seg.recording:
            continue
        rec = rs.recording
        sel = rs.block == seg.block
        idx = np.flatnonzero(sel)
        sl = slice(int(idx[0]), int(idx[-1]) + 1)
        scored = ((rs.part == TEST) & usable_reference(rec, cfg.min_speed_mps))[sl]
        t, beta = rec.t_s[sl], rec["beta_ref_rad"][sl]
        return ManeuverTrace(
            name, seg.recording, seg.t0_s, seg.t1_s, seg.max_ay_g, t, beta, rec["ay_mps2"][sl],
            {k: v[ri].beta_rad[sl] for k, v in estimates.items()}, scored,
            rise=_largest_rise(t, beta), peak_index=int(np.argmax(smoothed_abs_ay(rec)[sl])))
    return None


@dataclass(frozen=True)
class _Fit:
    """One independent fit of the benchmark: observer ``name`` with training seed ``seed``
    (None: a deterministic observer, run once)."""

    name: str
    seed: int | None


#: What a worker process reads: (vehicle, config, fit split, scored split, score info), set
#: once per process by :func:`_init_worker` so that the data cross the process boundary once.
_WORKER: tuple[Any, ...] = ()


def _init_worker(*state: Any) -> None:
    global _WORKER
    _WORKER = state
    memoising_forever()  # the worker's fits share the monitor's work; it ends with the pool


def _fit_in_worker(job: _Fit, memo: dict[str, Any]
                   ) -> tuple[EvaluationResult, list[Estimate], list[str], dict[str, Any]]:
    tuning.add_memo_entries(memo)
    res, ests, lines = _fit_one(job, *_WORKER)
    return res, ests, lines, tuning.memo_entries()


def _fit_one(job: _Fit, vehicle: VehicleParams, cfg: BenchmarkConfig, fit_split: DatasetSplit,
             split: DatasetSplit, score_info: dict[str, str]
             ) -> tuple[EvaluationResult, list[Estimate], list[str]]:
    """Fit ``job``'s observer on ``fit_split``, estimate every recording of ``split`` and
    score its test part: the result, the estimates (β̂, σ, validity: what the figures and
    the per-surface table read) and the lines to log."""
    name, seed = job.name, job.seed
    tag = f"[{name}]" + ("" if seed is None else f" seed {seed}:")
    lines: list[str] = []
    obs = Monitored(make_observer(name, vehicle,
                                  **seeded_config(name, cfg.preset, cfg.inputs, seed)))
    t0 = time.perf_counter()
    obs.fit(fit_split.train, fit_split.validation)
    fit_s = time.perf_counter() - t0
    if observer_traits(name).learned and seed in (None, 0):
        lines.append(f"[{name}] inputs: {', '.join(obs.input_channels())}")
    t0 = time.perf_counter()
    ests = [obs.estimate(rs.recording) for rs in split.recordings]
    est_s = time.perf_counter() - t0
    n_all = sum(len(rs.recording) for rs in split.recordings)
    t = {"fit_s": fit_s, "estimate_s": est_s,
         "estimate_samples_per_s": n_all / est_s if est_s > 0 else float("inf")}
    res = score(name, split, ests, config=cfg.protocol, part="test",
                data=score_info["data"], timings=t, observer_info=obs.describe(),
                trained_on=score_info["trained_on"])
    lines.append(f"{tag} fitted on the training "
                 + ("data" if score_info["trained_on"] else "split")
                 + f" in {fit_s:.1f} s, estimated in {est_s:.1f} s; test MAE "
                 f"{res.scenarios['overall'].mae_mrad:.2f} mrad")
    kept = [Estimate(e.t_s, e.beta_rad, e.sigma_rad, e.valid, observer=e.observer)
            for e in ests]
    return res, kept, lines


def _run_fits(jobs: Sequence[_Fit], n_jobs: int, state: tuple[Any, ...],
              say: Callable[[str], None]
              ) -> dict[_Fit, tuple[EvaluationResult, list[Estimate]]]:
    """:func:`_fits` inside a :func:`~sideslip.signals.memo.memoising` scope: every fit of a
    process asks for the input monitor's limits on the same training drives and its bits on
    the same recordings, computed once per process (the memos are forgotten after the
    fits)."""
    with memoising():
        return _fits(jobs, n_jobs, state, say)


def _fits(jobs: Sequence[_Fit], n_jobs: int, state: tuple[Any, ...],
          say: Callable[[str], None]
          ) -> dict[_Fit, tuple[EvaluationResult, list[Estimate]]]:
    """Every fit of ``jobs``: in this process (``n_jobs`` = 1) or in a pool of ``n_jobs``
    processes, the costliest ready one first whenever a process is free (its cost: its own
    time and that of the fits waiting for it). A fit that repeats
    another's (:attr:`~sideslip.observers.registry.ObserverTraits.fit_repeats`: the hybrid
    TCN tunes the EKF-DBM) is ready once that one is done, and is handed its memoised
    searches. Each fit is seeded and single-threaded (``num_threads`` = 1 in every training
    preset) and a memoised search returns what it would compute, so a fit gives the same
    numbers in whichever process and order it runs; the results are keyed by job, so their
    order does not depend on which finished first."""
    cfg, fit_split, split = state[1], state[2], state[3]
    counts = fit_split.counts()
    size = DataSize(counts["train"], counts["validation"],
                    sum(len(rs.recording) for rs in split.recordings))
    after = waits_for([j.name for j in jobs])
    modelled = [fit_s(j.name, cfg.preset, size) for j in jobs]
    pending = fit_order(modelled, after)
    out: dict[_Fit, tuple[EvaluationResult, list[Estimate]]] = {}
    pace = Pace(modelled, after, n_jobs)
    index = {job: i for i, job in enumerate(jobs)}
    t_start = time.perf_counter()

    def ready() -> _Fit | None:
        """The first pending fit of the order whose awaited fits are done."""
        for i in pending:
            if all(jobs[k] in out for k in after[i]):
                pending.remove(i)
                return jobs[i]
        return None

    if n_jobs <= 1 or len(jobs) <= 1:
        while (job := ready()) is not None:
            t0 = time.perf_counter()
            res, ests, lines = _fit_one(job, *state)
            pace.done(index[job], time.perf_counter() - t0)
            for line in (*lines, pace.line(time.perf_counter() - t_start)):
                say(line)
            out[job] = (res, ests)
        return out
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

    # fork: the workers share the parent's recordings copy-on-write (spawn elsewhere).
    method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    memo: dict[str, Any] = {}
    futures: dict[Future[Any], _Fit] = {}
    started: dict[_Fit, float] = {}
    with ProcessPoolExecutor(max_workers=min(n_jobs, len(jobs)),
                             mp_context=mp.get_context(method), initializer=_init_worker,
                             initargs=state) as pool:
        while pending or futures:
            while len(futures) < n_jobs and (job := ready()) is not None:
                started[job] = time.perf_counter()
                futures[pool.submit(_fit_in_worker, job, dict(memo))] = job
            if not futures:  # only if fit_repeats made a cycle
                raise RuntimeError(f"fits waiting on each other: {pending}")
            for fut in wait(list(futures), return_when=FIRST_COMPLETED).done:
                job = futures.pop(fut)
                res, ests, lines, entries = fut.result()
                pace.done(index[job], time.perf_counter() - started[job])
                memo.update(entries)
                for line in (*lines, pace.line(time.perf_counter() - t_start)):
                    say(line)
                out[job] = (res, ests)
    return out


def _seeded(name: str, seeds: tuple[int, ...] | None,
            fits: dict[_Fit, tuple[EvaluationResult, list[Estimate]]],
            say: Callable[[str], None]) -> tuple[SeededEvaluation, list[list[Estimate]]]:
    """Observer ``name``'s fits as one result over its seeds, and each seed's estimates."""
    done = [fits[_Fit(name, s)] for s in seeds or (None,)]
    seeded = SeededEvaluation(name, seeds, tuple(r for r, _ in done))
    if seeds is not None and len(seeds) > 1:
        ov = seeded.scenario("overall")
        lo, hi = ov["range"]["mae_mrad"]
        say(f"[{name}] test MAE over seeds {seeds[0]}..{seeds[-1]}: median "
            f"{ov['mae_mrad']:.2f} mrad, range {lo:.2f}–{hi:.2f} (figures: seed "
            f"{seeded.seed_info()['median_seed']}, the median)")
    return seeded, [e for _, e in done]


def run_benchmark(recordings: Sequence[Recording], vehicle: VehicleParams,
                  config: BenchmarkConfig | None = None, *,
                  log: Callable[[str], None] | None = None,
                  data_info: dict[str, Any] | None = None,
                  train: Sequence[Recording] | None = None,
                  jobs: int = 1) -> BenchmarkResult:
    """Run every observer through the protocol on ``recordings`` and collect the results.

    With ``train``: every observer is fitted on all of ``train`` (its validation part carved
    from it) and scored on every sample of ``recordings``
    (:func:`~.split.training_split`, :func:`~.split.scoring_split`); nothing is fitted or
    tuned on ``recordings``.

    ``jobs``: the independent fits (observers × training seeds) run in that many processes
    (1: in this one); the result is the same whatever ``jobs``."""
    cfg = config or BenchmarkConfig()
    say = log or (lambda s: None)
    pc = cfg.protocol
    if train is None:
        split = fit_split = split_recordings(recordings, pc.split)
        trained_on = ""
        counts = split.counts()
        say(f"split: {counts['train']} train, {counts['validation']} validation, "
            f"{counts['test']} test samples ({counts['guard']} in guard bands)")
    else:
        fit_split, split = training_split(train, pc.split), scoring_split(recordings, pc.split)
        c = fit_split.counts()
        counts = {**c, "test": split.counts()["test"]}
        trained_on = (f"all of {(data_info or {}).get('train_source', 'the training data')}: "
                      f"{len(train)} recordings, {c['train']} train and {c['validation']} "
                      f"validation samples ({c['guard']} in guard bands)")
        say(f"trained on {c['train']} train and {c['validation']} validation samples of the "
            f"training data ({c['guard']} in guard bands); scoring all {counts['test']} "
            "samples of the scored data")
    results: dict[str, SeededEvaluation] = {}
    estimates: dict[str, list[Estimate]] = {}
    per_mu: dict[str, dict[str, dict[str, Any]]] = {}
    n_all = sum(len(r) for r in recordings)
    seeds = {name: observer_seeds(name, cfg.n_seeds) for name in cfg.observers}
    for name, ss in seeds.items():
        say(f"[{name}] fitting on the training " + ("data" if trained_on else "split")
            + ("" if ss is None else f" with seeds {', '.join(map(str, ss))}"))
    fits = _run_fits([_Fit(n, s) for n in cfg.observers for s in seeds[n] or (None,)], jobs,
                     (vehicle, cfg, fit_split, split,
                      {"data": str(data_info or ""), "trained_on": trained_on}), say)
    for name in cfg.observers:
        seeded, run_estimates = _seeded(name, seeds[name], fits, say)
        results[name] = seeded
        estimates[name] = run_estimates[seeded.median_index]
        per_mu[name] = _per_mu_over_seeds([_per_mu(split, e, pc) for e in run_estimates],
                                          seeded.seeds)
    timings = {k: r.timings() for k, r in results.items()}
    infos = {k: r.median_run.observer_info for k, r in results.items()}
    ref = results[cfg.observers[0]].median_run
    maneuvers = {
        "normal": closest_segment(ref, cfg.normal_target_g, "normal"),
        "dynamic": closest_segment(ref, cfg.dynamic_target_g, "dynamic"),
    }
    traces = {k: tr for k, s in maneuvers.items()
              if (tr := _trace(k, s, split, estimates, pc)) is not None}
    ay_all = np.concatenate([smoothed_abs_ay(r) for r in recordings])
    data = {
        **(data_info or {}),
        "n_recordings": len(recordings),
        "n_samples": n_all,
        "duration_h": sum(r.duration_s for r in recordings) / 3600.0,
        "rate_hz": sorted({r.meta.rate_hz for r in recordings}),
        "vehicle": vehicle.name,
        "vehicle_source": vehicle.source,
        "split": {**split.config.to_dict(), "counts": counts, "blocks": split.block_counts()},
        "min_speed_mps": pc.min_speed_mps,
        **({"trained_on": trained_on} if trained_on else {}),
        "share_ay_below_0.3g": float(np.mean(ay_all < 0.3 * G_MPS2)),
        "max_ay_g": float(ay_all.max() / G_MPS2),
        "machine": f"{platform.node()} ({platform.machine()}, {platform.processor() or 'cpu'}, "
                   f"Python {platform.python_version()})",
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
    }
    return BenchmarkResult(cfg, data, results, maneuvers, traces, per_mu,
                           reference_noise_floor(recordings, pc.min_speed_mps), timings, infos,
                           recordings)
