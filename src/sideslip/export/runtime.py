"""Running an exported file with onnxruntime: :class:`OnnxStepper` and its core :class:`OnnxGraph`.

This module imports only numpy, onnxruntime and light package modules (errors, the metadata
format), so that a consumer runs an exported file without torch, numba or scipy. The shared
input monitor (``OnnxStepper(path, monitor=True)``) is the package's
:class:`~sideslip.observers.monitoring.Monitored` around the core, imported only then.
"""

from __future__ import annotations

import functools
import math
import operator
import struct
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ArtifactError, ChannelMissingError
from ..streams import held_results
from .metadata import (
    BETA,
    FAULTS,
    HIDDEN_IN,
    HIDDEN_OUT,
    MEASUREMENTS,
    SIGMA,
    T_S,
    VALID,
    decode_metadata,
)

if TYPE_CHECKING:
    from ..observers.base import Estimate, StepResult
    from ..observers.monitoring import Monitored
    from ..signals.recording import Recording
    from ..signals.redundancy import MonitorThresholds
    from ..vehicle.presets import VehicleParams

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class OnnxGraph:
    """One exported file in an onnxruntime session (one thread, all graph optimisations):
    the graph's own numbers, without the input monitor or any handling of non-finite inputs.

    It has what :class:`~sideslip.observers.monitoring.Monitored` wraps (``name``,
    ``vehicle``, ``monitor_bits``, :meth:`input_channels`, :meth:`estimate`, :meth:`reset`,
    :meth:`step`). Streaming runs through IOBinding on preallocated buffers bound once; a GRU
    or TCN step carries its states between steps (two bindings that swap each state's input
    and output: ``hidden_in``/``hidden_out``, or the TCN's filter state and input histories,
    metadata key ``states``) and counts its warm-up steps, which the graph cannot. A TCN step
    also reads the sample's ``t_s`` and the input monitor's bits (``faults``, 0 without a
    monitor). Inputs must be finite (a non-finite value is the caller's to skip). σ is the
    graph's ``sigma_rad``; NaN where the file has none (format 2, or exported without σ).
    """

    def __init__(self, path: str | Path) -> None:
        import onnxruntime as ort

        self.path = Path(path)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        try:
            self.session = ort.InferenceSession(str(self.path), sess_options=opts,
                                                providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own (non-sideslip) exception types
            raise ArtifactError(f"{self.path}: onnxruntime cannot load the model: {e}") from None
        self.metadata = decode_metadata(self.session.get_modelmeta().custom_metadata_map,
                                        self.path)
        meta = self.metadata
        self.channels: tuple[str, ...] = tuple(meta["channels"])
        self.is_mlp = meta["graph"] == "mlp"
        self.is_gru = meta["graph"].startswith("gru")
        self.is_tcn = meta["graph"] == "tcn-step"
        self.is_sequence = meta["graph"] == "gru-sequence"
        self.dtype = np.dtype(meta["dtype"])
        self.has_valid = meta.get("validity") is not None
        #: Whether the file has the ``sigma_rad`` output.
        self.has_sigma = SIGMA in {o.name for o in self.session.get_outputs()}
        self.warmup_steps = int(meta["validity"]["warmup_steps"]) if self.has_valid else int(
            meta["config"].get("warmup_steps", 0))
        self.hidden = int(meta["config"]["hidden"]) if self.is_gru else 0
        #: Input-monitor bits that invalidate the output (used by ``Monitored``).
        self.monitor_bits = int(meta.get("monitor_bits", 0))
        #: Whether the runtime wrapper substitutes flagged inputs (metadata ``degradation``;
        #: the graph cannot: :class:`~sideslip.observers.monitoring.Monitored` does it beside
        #: it, as for the observer the file was exported from; False for older files).
        self.substitutes_inputs = bool((meta.get("degradation") or {}).get("substitution"))
        #: The input monitor's fitted limits as stored (None: a file written before them).
        self._monitor_limits: dict[str, Any] | None = meta.get("monitor")
        self.get_values = operator.itemgetter(*self.channels)
        n_c = len(self.channels)
        self._x = np.zeros((1, n_c), dtype=self.dtype)
        # struct.pack_into writes the sample straight into the bound input buffer
        self._pack = struct.Struct(f"={n_c}{'f' if self.dtype == np.float32 else 'd'}").pack_into
        self._beta = np.zeros((1, 1), dtype=self.dtype)
        self._valid = np.ones((1, 1), dtype=bool)
        # NaN stays there where the file has no sigma_rad to bind
        self._sigma = np.full((1, 1), np.nan, dtype=self.dtype)
        # memoryviews index to Python float / bool without creating NumPy scalars
        self._beta_mv: Any = self._beta.reshape(-1).data
        self._valid_mv: Any = self._valid.reshape(-1).data
        self._sigma_mv: Any = self._sigma.reshape(-1).data
        # the sample's time and fault bits (TCN)
        self._t = np.zeros((1, 1), dtype=self.dtype)
        self._faults = np.zeros((1, 1), dtype=np.int32)
        #: (input, output, shape of one stream) of every state the graph carries.
        self.states: list[tuple[str, str, tuple[int, ...]]] = (
            [(HIDDEN_IN, HIDDEN_OUT, (1, 1, self.hidden))] if self.is_gru else
            [(st["input"], st["output"], (1, *st["shape"])) for st in meta.get("states", ())])
        # two buffers per state: one is the input of a step, the other its output
        self._state_bufs = [[np.zeros(shape, dtype=self.dtype) for _ in range(2)]
                            for _, _, shape in self.states]
        self._bindings = [self._bind(i) for i in range(2 if self.states else 1)]
        # one RunOptions for every run (passing None makes onnxruntime build one per call),
        # with graph capture explicitly off: without the entry, onnxruntime's Python wrapper
        # looks the key up through an exception on every run
        self._run_options = ort.RunOptions()
        self._run_options.add_run_config_entry("gpu_graph_id", "-1")
        self._cur = 0
        self._k = 0
        #: Rows per onnxruntime call in batch runs of an MLP or GRU sequence graph.
        self.chunk_rows = 4096

    # ------------------------------------------------------------ what it is
    @property
    def name(self) -> str:
        return str(self.metadata["observer"])

    @functools.cached_property
    def vehicle(self) -> VehicleParams:
        """The observer's vehicle (from the metadata)."""
        from ..vehicle.presets import VehicleParams

        return VehicleParams.from_dict(self.metadata["vehicle"], origin=str(self.path))

    @functools.cached_property
    def monitor_thresholds(self) -> MonitorThresholds:
        """The input monitor's limits fitted with the observer (from the metadata; the
        unfitted monitor for a file written before them). Read by ``Monitored`` only, so the
        module imported here (numba) is not needed by a run without the monitor."""
        from ..signals.redundancy import UNFITTED, MonitorThresholds

        if self._monitor_limits is None:
            return UNFITTED
        return MonitorThresholds.from_dict(self._monitor_limits, f"{self.path}: monitor")

    def input_channels(self) -> tuple[str, ...]:
        return self.channels

    # ------------------------------------------------------------ streaming
    def _bind(self, i: int) -> Any:
        b = self.session.io_binding()
        # by pointer: each run reads the buffer as it is then (no copy at bind time)
        bufs = [(MEASUREMENTS, self._x, True), (BETA, self._beta, False)]
        if self.has_valid:
            bufs.append((VALID, self._valid, False))
        if self.has_sigma:
            bufs.append((SIGMA, self._sigma, False))
        if self.is_tcn:
            bufs += [(T_S, self._t, True), (FAULTS, self._faults, True)]
        for (name_in, name_out, _), pair in zip(self.states, self._state_bufs, strict=True):
            bufs += [(name_in, pair[i], True), (name_out, pair[1 - i], False)]
        for name, arr, is_input in bufs:
            bind = b.bind_input if is_input else b.bind_output
            bind(name, "cpu", 0, arr.dtype, list(arr.shape), arr.ctypes.data)
        return b

    def reset(self) -> None:
        """Start of a drive: zero states, warm-up counter 0."""
        for pair in self._state_bufs:
            for buf in pair:
                buf[...] = 0.0
        self._cur = 0
        self._k = 0

    def missing(self, sample: Mapping[str, float]) -> ChannelMissingError:
        """The error for a ``sample`` that lacks some of :attr:`channels`."""
        missing = [c for c in self.channels if c not in sample]
        return ChannelMissingError(
            f"sample at t={sample.get('t_s', float('nan'))} s lacks channel(s) "
            f"{', '.join(missing)} needed by {self.path.name} (channels "
            f"{', '.join(self.channels)}, SI units)")

    def values(self, sample: Mapping[str, float]) -> tuple[float, ...]:
        """The sample's values in :attr:`channels` order."""
        try:
            return self.get_values(sample)  # type: ignore[no-any-return]
        except KeyError:
            raise self.missing(sample) from None

    def single_sample_io(self) -> tuple[Callable[..., None], Any, Callable[[], None], Any, Any,
                                        Any]:
        """``(pack, buffer, run, beta, sigma, valid)`` of an MLP file's single-sample binding:
        ``pack(buffer, 0, *values)`` fills the input row, ``run()`` runs the graph,
        ``beta[0]``, ``sigma[0]`` (NaN without a σ output) and ``valid[0]`` are the last run's
        outputs (memoryviews)."""
        run = functools.partial(self.session.run_with_iobinding, self._bindings[0],
                                self._run_options)
        return self._pack, self._x.data, run, self._beta_mv, self._sigma_mv, self._valid_mv

    def run_values(self, vals: tuple[float, ...] | list[float], t_s: float = math.nan,
                   faults: int = 0) -> tuple[float, float, bool]:
        """(β̂ rad, σ rad, valid) of one finite sample given as its values in :attr:`channels`
        order (a TCN step also reads its time ``t_s`` and the monitor's bits ``faults``); a
        GRU or TCN advances its states and warm-up count."""
        self._pack(self._x.data, 0, *vals)
        if self.is_tcn:
            self._t[0, 0] = t_s
            self._faults[0, 0] = faults
        self.session.run_with_iobinding(self._bindings[self._cur], self._run_options)
        valid = bool(self._valid_mv[0])
        if self.states:
            self._cur ^= 1  # each state's output of this step is its input at the next
            valid = valid and self._k >= self.warmup_steps
            self._k += 1
        return self._beta_mv[0], self._sigma_mv[0], valid

    def sample_time(self, sample: Mapping[str, float]) -> float:
        """The sample's ``t_s`` (a TCN step needs it: ChannelMissingError without it)."""
        try:
            return float(sample["t_s"])
        except KeyError:
            raise ChannelMissingError(f"sample lacks t_s, which {self.path.name} (a TCN step "
                                      "with its filter) needs") from None

    @functools.cached_property
    def step(self) -> Callable[..., StepResult]:
        """``step(sample, faults=0) -> StepResult``: one finite sample ``{channel: value}``
        (SI); ``faults`` (the input monitor's bits) is read by a TCN step's filter only.

        Made on first use (it imports the package's ``StepResult``); for an MLP file a
        closure over the single-sample binding (the latency-critical path under
        ``Monitored``), else :meth:`run_values` on the sample's values."""
        from ..observers.base import StepResult

        get, missing = self.get_values, self.missing
        if self.is_tcn:
            run_tcn, time_of = self.run_values, self.sample_time

            def tcn_step(sample: Mapping[str, float], faults: int = 0) -> StepResult:
                try:
                    vals = get(sample)
                except KeyError:
                    raise missing(sample) from None
                return StepResult(*run_tcn(vals, time_of(sample), faults))

            return tcn_step
        if self.is_gru:
            run_values = self.run_values

            def step(sample: Mapping[str, float], faults: int = 0) -> StepResult:
                try:
                    vals = get(sample)
                except KeyError:
                    raise missing(sample) from None
                return StepResult(*run_values(vals))

            return step
        pack, xbuf, run, beta_mv, sigma_mv, valid_mv = self.single_sample_io()

        def mlp_step(sample: Mapping[str, float], faults: int = 0) -> StepResult:
            try:
                vals = get(sample)
            except KeyError:
                raise missing(sample) from None
            pack(xbuf, 0, *vals)
            run()
            return StepResult(beta_mv[0], sigma_mv[0], valid_mv[0])

        return mlp_step

    # ------------------------------------------------------------ batch
    def matrix(self, recording: Recording) -> NDArray[Any]:
        """The recording's :attr:`channels` as a (n, C) matrix in the graph's dtype."""
        missing = [c for c in self.channels if c not in recording]
        if missing:
            raise ChannelMissingError(f"{recording.meta.name}: {self.path.name} needs channels "
                                      f"{', '.join(missing)}; present: "
                                      f"{', '.join(recording.names)}")
        return np.ascontiguousarray(recording.matrix(self.channels), dtype=self.dtype)

    def run_rows(self, x: NDArray[Any], t_s: FloatArray | None = None,
                 faults: NDArray[np.int32] | None = None
                 ) -> tuple[FloatArray, FloatArray, BoolArray]:
        """(β̂ rad, σ rad (NaN without a σ output), valid) of the finite rows ``x`` (n, C),
        consecutive samples of one drive from its start (a GRU or TCN is reset first); a TCN
        step also reads the times ``t_s`` (n,) and the monitor's bits ``faults`` (n,; None:
        zeros).

        MLP: runs over chunks of :attr:`chunk_rows` samples (activations stay in cache). GRU
        sequence graph: the same chunks, the hidden state carried from one to the next. GRU
        cell, TCN step: one run per sample."""
        n = x.shape[0]
        beta = np.empty(n, dtype=self.dtype)
        sigma = np.full(n, np.nan, dtype=self.dtype)
        valid = np.ones(n, dtype=bool)
        if self.is_tcn:
            if t_s is None:
                raise ChannelMissingError(f"{self.path.name} (a TCN step with its filter) "
                                          "needs the samples' times t_s")
            self.reset()
            bits = np.zeros(n, dtype=np.int64) if faults is None else faults
            for i, (row, t, f) in enumerate(zip(x.tolist(), t_s.tolist(), bits.tolist(),
                                                strict=True)):
                beta[i], sigma[i], valid[i] = self.run_values(row, t, f)
            return beta.astype(np.float64), sigma.astype(np.float64), valid
        if self.is_gru and not self.is_sequence:
            self.reset()
            for i, row in enumerate(x.tolist()):
                beta[i], sigma[i], valid[i] = self.run_values(row)
            return beta.astype(np.float64), sigma.astype(np.float64), valid
        # the graph outputs read, and the arrays they fill (hidden_out is carried instead)
        names = [BETA, HIDDEN_OUT] if self.is_sequence else [BETA]
        outs: list[NDArray[Any]] = [beta]
        if self.has_valid:
            names.append(VALID)
            outs.append(valid)
        if self.has_sigma:
            names.append(SIGMA)
            outs.append(sigma)
        h = np.zeros((1, 1, self.hidden), dtype=self.dtype)
        chunk_rows = self.chunk_rows
        for i in range(0, n, chunk_rows):
            feeds = {MEASUREMENTS: x[i:i + chunk_rows]}
            if self.is_sequence:
                feeds[HIDDEN_IN] = h
            res = self.session.run(names, feeds)
            if self.is_sequence:
                h = res.pop(1)
            for out, r in zip(outs, res, strict=True):
                out[i:i + chunk_rows] = r[:, 0]
        if self.is_gru:
            valid[:self.warmup_steps] = False
        return beta.astype(np.float64), sigma.astype(np.float64), valid

    def estimate(self, recording: Recording,
                 faults: NDArray[np.int32] | None = None) -> Estimate:
        """:meth:`run_rows` over a recording with finite inputs, as an ``Estimate``
        (``sigma_rad`` None where the file has no σ output, as an observer without σ)."""
        from ..observers.base import Estimate

        beta, sigma, valid = self.run_rows(self.matrix(recording), recording.t_s, faults)
        return Estimate(recording.t_s, beta, sigma if self.has_sigma else None, valid,
                        observer=self.name)


class OnnxStepper:
    """Runs an exported file: :meth:`step` (streaming), :meth:`run_batch`, :meth:`reset`.

    * :meth:`step` — one sample dict ``{channel: value}`` (SI; a TCN file also reads its
      ``t_s``) -> β̂ in rad; carries the GRU hidden state or the TCN's states between calls;
      :attr:`valid` holds the last step's validity (incl. the warm-up), :attr:`sigma_rad`
      its σ.
    * :meth:`run_batch` — a whole recording (see :meth:`OnnxGraph.run_rows`).
    * :meth:`reset` — start of a drive (zero states, warm-up counter 0).

    σ is the file's ``sigma_rad`` output, NaN where it has none. A sample with a non-finite
    input is not run: the last estimate (0 after a reset) is held and flagged invalid, its σ
    NaN (and the GRU state and warm-up count do not advance).
    ``monitor=True`` runs the file as the observers run: inside
    :class:`~sideslip.observers.monitoring.Monitored`, with the shared causal input monitor
    beside the graph (``valid`` cleared where it raises one of the file's ``monitor_bits``);
    then ``valid`` equals the observer's ``Estimate.valid`` exactly, and a TCN file's filter
    receives the monitor's bits as the observer's does. Without it ``valid`` is the graph's
    (envelope, speed, finite output; warm-up), a TCN file's filter gets no fault bits (0),
    and nothing beyond numpy and onnxruntime is imported.
    """

    def __init__(self, path: str | Path, *, monitor: bool = False) -> None:
        self.graph = OnnxGraph(path)
        g = self.graph
        self.path, self.session, self.metadata = g.path, g.session, g.metadata
        self.channels, self.dtype, self.hidden = g.channels, g.dtype, g.hidden
        self.is_gru, self.is_sequence, self.is_tcn = g.is_gru, g.is_sequence, g.is_tcn
        self.warmup_steps, self.monitor_bits = g.warmup_steps, g.monitor_bits
        #: Validity of the last :meth:`step` (True where the file has no ``valid`` output,
        #: apart from the GRU warm-up).
        self.valid = False
        #: σ of the last :meth:`step`, rad (NaN where the file has no σ output or the sample
        #: was not run).
        self.sigma_rad = math.nan
        self._last = 0.0
        self.monitored: Monitored | None = None
        if monitor:
            from ..observers.monitoring import Monitored

            self.monitored = Monitored(g)
        elif g.is_mlp:
            # the closure stands in for the method on the latency-critical path
            self.step = self._mlp_step()  # type: ignore[method-assign, assignment]
        self.reset()

    def reset(self) -> None:
        """Start of a drive: zero hidden state, warm-up counter 0, held estimate 0."""
        if self.monitored is not None:
            self.monitored.reset()
        else:
            self.graph.reset()
        self._last = 0.0

    def step(self, sample: Mapping[str, float]) -> float:
        """β̂ (rad) for one sample ``{channel: value}`` (SI); sets :attr:`valid` and
        :attr:`sigma_rad`."""
        if self.monitored is not None:
            out = self.monitored.step(sample)
            self.valid, self.sigma_rad = bool(out.valid), out.sigma_rad
            return out.beta_rad
        vals = self.graph.values(sample)
        if not math.isfinite(sum(vals)):  # NaN/inf anywhere: hold the last estimate
            self.valid, self.sigma_rad = False, math.nan
            return self._last
        t_s = self.graph.sample_time(sample) if self.graph.is_tcn else math.nan
        self._last, self.sigma_rad, self.valid = self.graph.run_values(vals, t_s)
        return self._last

    def _mlp_step(self) -> Callable[[Mapping[str, float]], float]:
        """:meth:`step` of an MLP file without the monitor, as a closure over the graph's
        buffers (no attribute look-ups, no extra frames: the latency-critical path). With
        the ``valid`` output a non-finite input makes β̂ NaN (its validity columns are dot
        products over the whole row, :func:`~.mlp_graph.mlp_graph`), so the check follows
        the run; without it, it precedes the run."""
        g, stepper = self.graph, self
        get = g.get_values
        pack, xbuf, run, beta_mv, sigma_mv, valid_mv = g.single_sample_io()
        isfinite, check_after, nan = math.isfinite, g.has_valid, math.nan

        def step(sample: Mapping[str, float]) -> float:
            """β̂ (rad) for one sample ``{channel: value}`` (SI); sets :attr:`valid` and
            :attr:`sigma_rad`."""
            try:
                vals = get(sample)
            except KeyError:
                raise g.missing(sample) from None
            if not (check_after or isfinite(sum(vals))):
                stepper.valid, stepper.sigma_rad = False, nan
                return stepper._last
            pack(xbuf, 0, *vals)
            run()
            beta = beta_mv[0]
            if beta != beta:  # a non-finite input: hold the last estimate
                stepper.valid, stepper.sigma_rad = False, nan
                return stepper._last
            stepper.valid = valid_mv[0]
            stepper.sigma_rad = sigma_mv[0]
            stepper._last = beta
            return beta  # type: ignore[no-any-return]

        return step

    def run_batch(self, recording: Recording, *, with_valid: bool = False,
                  with_sigma: bool = False,
                  chunk_rows: int = 4096) -> FloatArray | tuple[NDArray[Any], ...]:
        """β̂ over a whole recording, rad, as :meth:`step` over every sample after a
        :meth:`reset` would give it; with ``with_valid`` and/or ``with_sigma`` a tuple
        ``(β̂, valid)``, ``(β̂, σ)`` or ``(β̂, valid, σ)`` with the validity flags and σ (rad,
        NaN where the file has no σ output or a sample was not run). ``chunk_rows`` sets
        :attr:`OnnxGraph.chunk_rows`."""
        self.graph.chunk_rows = chunk_rows
        if self.monitored is not None:
            est = self.monitored.estimate(recording)
            beta, valid = est.beta_rad, est.valid
            sigma = (np.full(len(recording), np.nan) if est.sigma_rad is None
                     else est.sigma_rad)
            assert valid is not None
        else:
            self._check_calibrated(recording)
            x = self.graph.matrix(recording)
            keep: BoolArray = np.asarray(np.isfinite(x).all(axis=1))
            if keep.all():
                beta, sigma, valid = self.graph.run_rows(x, recording.t_s)
            else:
                beta, sigma, valid = held_results(keep, *self.graph.run_rows(
                    x[keep], recording.t_s[keep]))
        out: list[NDArray[Any]] = [beta]
        if with_valid:
            out.append(valid)
        if with_sigma:
            out.append(sigma)
        return beta if len(out) == 1 else tuple(out)

    def _check_calibrated(self, recording: Recording) -> None:
        """The recording's steering must carry the file's vehicle calibration (metadata key
        ``calibration``; :func:`~sideslip.signals.calibration.check_steer_offset`)."""
        from ..signals.calibration import check_steer_offset  # the caller holds a Recording

        if "steer_angle_rad" in self.channels:
            check_steer_offset(recording, float(self.metadata.get("calibration", {}).get(
                "steer_offset_rad", self.metadata["vehicle"].get("steer_offset_rad", 0.0))),
                f"the vehicle of {self.path.name}", ArtifactError)
