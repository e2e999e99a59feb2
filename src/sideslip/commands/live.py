"""``sideslip live``: an observer run on a CAN bus as its frames arrive.

The frames are decoded and sampled by :mod:`sideslip.io.live` (the CAN log reader's decode,
sample-and-hold at the observer rate on the frames' own time stamps, ages); the model is run as
``sideslip estimate`` runs it: the same artifact or physics observer, the same steering zero
offset (:func:`~sideslip.signals.calibration.apply_steer_offset_sample`), inside the same
:class:`~sideslip.observers.Monitored` (streaming ``step`` gives the numbers of the batch
``estimate``). A step is valid where the monitored observer says so, no channel is stale and
no held value is at its DBC range limit.

:class:`LiveEstimator` is the pure part (messages in, :class:`LiveStep` out); :func:`live` the
command: the bus (``INTERFACE:CHANNEL``), the outputs (MCAP file, a CAN message of the DBC, a
callback per step for the terminal), the stop conditions and Ctrl-C.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..io.dbc import FrameDecoder
from ..io.live import MIN_AGE_S, BusSampler, EstimateMessage, Tick, open_bus, receive
from ..io.mapping import as_mapping
from ..observers import Monitored, load_observer, make_observer
from ..signals.calibration import apply_steer_offset_sample
from ..units import DEG_PER_RAD
from .common import Log, load_trained, quiet, vehicle_for
from .scoring import check_estimate_source

#: Bytes per MCAP chunk of a live run: about a second of estimates at 50 Hz, so that a run
#: that is killed loses at most that much.
LIVE_CHUNK_BYTES = 4096


@dataclass(frozen=True)
class LiveStep:
    """One estimate of the live bus."""

    tick: Tick
    beta_rad: float
    #: NaN where the observer states none.
    sigma_rad: float
    #: The monitored observer's verdict, no channel stale and none clipped.
    valid: bool
    #: The monitored observer's verdict alone (envelope, warm-up, input monitor).
    observer_valid: bool

    @property
    def t_s(self) -> float:
        return self.tick.t_s

    def reasons(self) -> list[str]:
        """Why the step is invalid, in words (empty where it is valid)."""
        out = [f"stale {s.describe()}" for s in self.tick.stale]
        out += [f"{c} at its DBC range limit" for c in self.tick.clipped]
        if not self.observer_valid:
            out.append("observer: outside its envelope, warming up or an input fault")
        return out


def format_step(step: LiveStep) -> str:
    """One terminal line: time, β̂ ± σ in degrees, validity (and why not)."""
    sigma = (f"± {step.sigma_rad * DEG_PER_RAD:6.3f}°" if math.isfinite(step.sigma_rad)
             else "± n/a   ")
    head = f"t = {step.t_s:9.3f} s  β̂ = {step.beta_rad * DEG_PER_RAD:+7.3f}° {sigma}"
    return f"{head}  valid" if step.valid else f"{head}  INVALID: {'; '.join(step.reasons())}"


class LiveEstimator:
    """Frames in, estimates out: a :class:`~sideslip.io.live.BusSampler` and a monitored
    observer (module docstring). Drive it with :meth:`run` (a finite iterable of python-can
    messages) or :meth:`push` per frame and :meth:`flush` at the end."""

    def __init__(self, observer: Monitored, sampler: BusSampler) -> None:
        self.observer, self.sampler = observer, sampler
        self._vehicle = observer.vehicle
        self.observer.reset()

    def step(self, tick: Tick) -> LiveStep:
        out = self.observer.step(apply_steer_offset_sample(tick.sample, self._vehicle))
        ok = bool(out.valid)
        return LiveStep(tick, out.beta_rad, out.sigma_rad,
                        ok and not tick.stale and not tick.clipped, ok)

    def push(self, msg: Any) -> list[LiveStep]:
        """The estimates of the ticks that frame ``msg`` closes."""
        return [self.step(t) for t in self.sampler.push(msg)]

    def flush(self) -> list[LiveStep]:
        """The end of the stream: the estimates of the ticks still open."""
        return [self.step(t) for t in self.sampler.flush()]

    def run(self, messages: Iterable[Any]) -> Iterator[LiveStep]:
        for msg in messages:
            yield from self.push(msg)
        yield from self.flush()


def live_estimator(mapping: str | Path, *, model: str | None = None,
                   observer_name: str | None = None, vehicle: str | None = None,
                   max_age_s: Mapping[str, float] | None = None,
                   every_age_s: float | None = None, min_age_s: float = MIN_AGE_S,
                   name: str = "live",
                   load: Callable[[str | Path], Any] = load_observer) -> LiveEstimator:
    """The estimator of a mapping (with its DBC) and a trained ``model`` or a physics
    ``observer_name``, checked as ``sideslip estimate`` checks a log: the model's channels
    among the live ones (the mapping's in-car channels), its vehicle the mapping's unless
    ``vehicle`` is named."""
    check_estimate_source(model, observer_name)
    decoder = FrameDecoder(as_mapping(mapping))
    sampler = BusSampler(decoder, max_age_s=max_age_s, every_age_s=every_age_s,
                         min_age_s=min_age_s)
    template = sampler.template(decoder.mapping.name or name)
    if model is not None:
        obs, _ = load_trained(model, [template], vehicle, load=load)
    else:
        assert observer_name is not None
        obs = make_observer(observer_name, vehicle_for([template], vehicle))
        if obs.needs_fit:
            raise ConfigError(f"{observer_name} must be trained first: sideslip train "
                              f"--observer {observer_name} DATA --out MODEL, then --model MODEL")
        template.require(*obs.input_channels())
    return LiveEstimator(Monitored(obs), sampler)


@dataclass
class LiveRun:
    """What ``sideslip live`` did."""

    n_frames: int = 0
    n_steps: int = 0
    n_invalid: int = 0
    #: Steps with a stale channel, per channel.
    n_stale: dict[str, int] = field(default_factory=dict)
    out_path: Path | None = None
    n_published: int = 0
    interrupted: bool = False
    #: The live channels that never had a frame (no step could be made).
    never_seen: list[str] = field(default_factory=list)


def parse_publish_signals(spec: str | None) -> dict[str, str]:
    """``beta=SIG,sigma=SIG,valid=SIG`` as ``{"beta": "SIG", ...}``."""
    out: dict[str, str] = {}
    for part in (spec or "").split(","):
        if not part.strip():
            continue
        key, eq, sig = part.partition("=")
        if not eq or not key.strip() or not sig.strip():
            raise ConfigError(f"--publish-signals: {part!r} is not FIELD=SIGNAL (e.g. "
                              "beta=SideSlip,sigma=SideSlipSigma,valid=SideSlipValid)")
        out[key.strip()] = sig.strip()
    return out


def live(can: str, *, mapping: str | Path, model: str | None = None,
         observer_name: str | None = None, vehicle: str | None = None,
         bitrate: int | None = None, out_path: str | Path | None = None,
         publish_message: str | None = None, publish_signals: str | None = None,
         duration_s: float | None = None, max_frames: int | None = None,
         max_age_s: Mapping[str, float] | None = None, every_age_s: float | None = None,
         min_age_s: float = MIN_AGE_S, on_step: Callable[[LiveStep], None] | None = None,
         on_idle: Callable[[float], None] | None = None,
         log: Log = quiet, bus: Any = None) -> LiveRun:
    """Run a model on the bus ``can`` (``INTERFACE:CHANNEL``; or an open python-can ``bus``,
    which is left open) until ``duration_s`` (bus or wall time), ``max_frames`` or Ctrl-C;
    each estimate goes to the DBC message ``publish_message`` on the same bus
    (``publish_signals``: ``beta=SIG[,sigma=SIG][,valid=SIG]``), to the MCAP file
    ``out_path`` (streamed, finished on any stop) and to ``on_step``, in that order. Age limits:
    ``max_age_s`` per channel, ``every_age_s`` for the others, else the default rule
    (:mod:`sideslip.io.live`)."""
    from ..io.estimates import McapEstimateWriter

    if duration_s is not None and not duration_s > 0:
        raise ConfigError(f"--duration {duration_s!r}: give seconds > 0")
    if max_frames is not None and max_frames < 1:
        raise ConfigError(f"--max-frames {max_frames!r}: give at least 1")
    if publish_signals and not publish_message:
        raise ConfigError("--publish-signals names the signals of --publish-message NAME: "
                          "give the message too")
    est = live_estimator(mapping, model=model, observer_name=observer_name, vehicle=vehicle,
                         max_age_s=max_age_s, every_age_s=every_age_s, min_age_s=min_age_s)
    sampler = est.sampler
    publisher = None
    if publish_message:
        if not publish_signals:
            sigs = [s.name for m in est.sampler.decoder.db.messages if m.name == publish_message
                    for s in m.signals]
            raise ConfigError(f"--publish-message {publish_message} needs --publish-signals "
                              "beta=SIGNAL[,sigma=SIGNAL][,valid=SIGNAL]"
                              + (f"; {publish_message} has {', '.join(sigs)}" if sigs else ""))
        publisher = EstimateMessage(sampler.decoder.db, sampler.decoder.mapping.dbc,
                                    publish_message, parse_publish_signals(publish_signals))
    own_bus = bus is None
    if own_bus:
        bus = open_bus(can, bitrate)
    run = LiveRun()
    writer = None
    rec_name = sampler.decoder.mapping.name or "live"
    try:
        if out_path is not None:
            writer = McapEstimateWriter(out_path, chunk_size=LIVE_CHUNK_BYTES)
            run.out_path = writer.path
        log(f"listening on {can}: {len(sampler.channels)} channels "
            f"({', '.join(sampler.channels)}) at {1.0 / sampler.period_s:g} Hz, "
            f"observer {est.observer.name}")
        stated = False

        def emit(steps: list[LiveStep]) -> None:
            nonlocal stated
            for s in steps:
                run.n_steps += 1
                run.n_invalid += not s.valid
                for st in s.tick.stale:
                    run.n_stale[st.channel] = run.n_stale.get(st.channel, 0) + 1
                if publisher is not None:  # first: the consumer on the bus waits for it
                    bus.send(publisher.message(s.beta_rad, s.sigma_rad, s.valid))
                    run.n_published += 1
                if writer is not None:
                    writer.write(s.tick.stamp_ns, s.beta_rad, s.sigma_rad, s.valid, rec_name,
                                 s.tick.k)
                if on_step is not None:
                    on_step(s)
            if not stated and sampler.rates_known():
                stated = True
                log(f"age limits: {sampler.describe_limits()}")

        try:
            for msg in receive(bus, duration_s=duration_s, max_frames=max_frames,
                               on_idle=on_idle):
                emit(est.push(msg))
        except KeyboardInterrupt:
            run.interrupted = True
        emit(est.flush())
    finally:
        run.n_frames = sampler.n_frames
        run.never_seen = sampler.waiting_for()
        if writer is not None:
            writer.close()
        if own_bus:
            bus.shutdown()
    return run


__all__ = ["LIVE_CHUNK_BYTES", "LiveEstimator", "LiveRun", "LiveStep", "format_step", "live",
           "live_estimator", "parse_publish_signals"]
