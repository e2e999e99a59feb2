"""The runners of exported files, one per graph kind (metadata ``graph``): :func:`open_graph`
picks the :class:`OnnxGraph` subclass of a file, which runs it in an onnxruntime session.

Like :mod:`.runtime` (whose :class:`~.runtime.OnnxStepper` holds one), this module imports
only numpy, onnxruntime and light package modules, so that a consumer runs an exported file
without torch, numba or scipy.
"""

from __future__ import annotations

import functools
import math
import operator
import struct
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from ..errors import ArtifactError, ChannelMissingError
from .metadata import (
    BETA,
    FAULTS,
    GRAPHS,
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
    from ..signals.recording import Recording
    from ..signals.redundancy import MonitorThresholds
    from ..vehicle.presets import VehicleParams

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def _session(path: Path) -> tuple[Any, dict[str, Any]]:
    """An onnxruntime session of ``path`` (one thread, all graph optimisations) and the file's
    decoded metadata."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    try:
        session = ort.InferenceSession(str(path), sess_options=opts,
                                       providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises its own (non-sideslip) exception types
        raise ArtifactError(f"{path}: onnxruntime cannot load the model: {e}") from None
    return session, decode_metadata(session.get_modelmeta().custom_metadata_map, path)


def open_graph(path: str | Path) -> OnnxGraph:
    """The runner of the file's graph kind (metadata ``graph``: :data:`RUNNERS`)."""
    session, meta = _session(Path(path))
    return RUNNERS[meta["graph"]](Path(path), session, meta)


class OnnxGraph:
    """One exported file in an onnxruntime session: the graph's own numbers, without the
    input monitor or any handling of non-finite inputs. A base: :func:`open_graph` gives the
    runner of the file's graph kind (:class:`MlpGraph`, :class:`GruCellGraph`,
    :class:`GruSequenceGraph`, :class:`TcnStepGraph`), each with one ``step`` and one
    ``run_rows``.

    It has what :class:`~sideslip.observers.monitoring.Monitored` wraps (``name``,
    ``vehicle``, ``monitor_bits``, :meth:`input_channels`, :meth:`estimate`, :meth:`reset`,
    :attr:`step`). Streaming runs through IOBinding on preallocated buffers bound once; a
    stateful graph carries its states between steps (two bindings that swap each state's
    input and output: ``hidden_in``/``hidden_out``, or the TCN's filter state and input
    histories, metadata key ``states``) and counts its warm-up steps, which the graph cannot.
    Inputs must be finite (a non-finite value is the caller's to skip). σ is the graph's
    ``sigma_rad``; NaN where the file has none (format 2, or exported without σ).
    """

    #: The metadata ``graph`` this runner runs.
    kind: ClassVar[str] = ""

    def __init__(self, path: Path, session: Any, metadata: dict[str, Any]) -> None:
        import onnxruntime as ort

        self.path, self.session, self.metadata = path, session, metadata
        meta = metadata
        self.channels: tuple[str, ...] = tuple(meta["channels"])
        self.dtype = np.dtype(meta["dtype"])
        self.has_valid = meta.get("validity") is not None
        #: Whether the file has the ``sigma_rad`` output.
        self.has_sigma = SIGMA in {o.name for o in self.session.get_outputs()}
        self.warmup_steps = int(meta["validity"]["warmup_steps"]) if self.has_valid else int(
            meta["config"].get("warmup_steps", 0))
        self.hidden = int(meta["config"].get("hidden", 0)) if self.kind.startswith("gru") else 0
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
        #: (input, output, shape of one stream) of every state the graph carries.
        self.states = self._states()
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
    def _states(self) -> list[tuple[str, str, tuple[int, ...]]]:
        """The states the graph carries between steps (none: a stateless graph)."""
        return []

    def _extra_inputs(self) -> list[tuple[str, NDArray[Any]]]:
        """Per-step inputs beyond the measurements (bound by pointer)."""
        return []

    def _bind(self, i: int) -> Any:
        b = self.session.io_binding()
        # by pointer: each run reads the buffer as it is then (no copy at bind time)
        bufs = [(MEASUREMENTS, self._x, True), (BETA, self._beta, False)]
        if self.has_valid:
            bufs.append((VALID, self._valid, False))
        if self.has_sigma:
            bufs.append((SIGMA, self._sigma, False))
        bufs += [(name, arr, True) for name, arr in self._extra_inputs()]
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

    def run_values(self, vals: tuple[float, ...] | list[float], t_s: float = math.nan,
                   faults: int = 0) -> tuple[float, float, bool]:
        """(β̂ rad, σ rad, valid) of one finite sample given as its values in :attr:`channels`
        order (``t_s`` and ``faults``: read by a graph that takes them); a stateful graph
        advances its states and warm-up count."""
        self._pack(self._x.data, 0, *vals)
        self.session.run_with_iobinding(self._bindings[self._cur], self._run_options)
        valid = bool(self._valid_mv[0])
        if self.states:
            self._cur ^= 1  # each state's output of this step is its input at the next
            valid = valid and self._k >= self.warmup_steps
            self._k += 1
        return self._beta_mv[0], self._sigma_mv[0], valid

    def sample_time(self, sample: Mapping[str, float]) -> float:
        """The sample's ``t_s`` where the graph reads it (NaN where it does not)."""
        return math.nan

    @functools.cached_property
    def step(self) -> Callable[..., StepResult]:
        """``step(sample, faults=0) -> StepResult``: one finite sample ``{channel: value}``
        (SI); ``faults`` (the input monitor's bits) is read by a graph that takes them.

        Made on first use (it imports the package's ``StepResult``): :meth:`run_values` on
        the sample's values (an MLP: a closure over its single-sample binding)."""
        from ..observers.base import StepResult

        values, run_values, time_of = self.values, self.run_values, self.sample_time

        def step(sample: Mapping[str, float], faults: int = 0) -> StepResult:
            return StepResult(*run_values(values(sample), time_of(sample), faults))

        return step

    def held_step(self, out: Any) -> Callable[[Mapping[str, float]], float]:
        """``step(sample) -> β̂`` of a stream without the input monitor, setting ``out.valid``
        and ``out.sigma_rad``: a sample with a non-finite input is not run, the last estimate
        ``out.last_beta`` held, σ NaN, invalid (the streaming form of
        :func:`~sideslip.streams.held_results`)."""
        values, run_values, time_of = self.values, self.run_values, self.sample_time
        isfinite, nan = math.isfinite, math.nan

        def step(sample: Mapping[str, float]) -> float:
            vals = values(sample)
            if not isfinite(sum(vals)):  # NaN/inf anywhere: hold the last estimate
                out.valid, out.sigma_rad = False, nan
                return out.last_beta  # type: ignore[no-any-return]
            out.last_beta, out.sigma_rad, out.valid = run_values(vals, time_of(sample))
            return out.last_beta  # type: ignore[no-any-return]

        return step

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
        consecutive samples of one drive from its start (a stateful graph is reset first);
        ``t_s`` (n,) and ``faults`` (n,; None: zeros) are read by a graph that takes them.
        Here one run per sample; an MLP and a GRU sequence graph run chunks."""
        n = x.shape[0]
        beta = np.empty(n, dtype=self.dtype)
        sigma = np.full(n, np.nan, dtype=self.dtype)
        valid = np.ones(n, dtype=bool)
        self.reset()
        times = (np.full(n, math.nan) if t_s is None else t_s).tolist()
        bits = (np.zeros(n, dtype=np.int64) if faults is None else faults).tolist()
        for i, (row, t, f) in enumerate(zip(x.tolist(), times, bits, strict=True)):
            beta[i], sigma[i], valid[i] = self.run_values(row, t, f)
        return beta.astype(np.float64), sigma.astype(np.float64), valid

    def _run_chunks(self, x: NDArray[Any], carry: bool) -> tuple[FloatArray, FloatArray,
                                                                 BoolArray]:
        """:meth:`run_rows` over chunks of :attr:`chunk_rows` samples (activations stay in
        cache); ``carry``: the hidden state carried from one chunk to the next."""
        n = x.shape[0]
        beta = np.empty(n, dtype=self.dtype)
        sigma = np.full(n, np.nan, dtype=self.dtype)
        valid = np.ones(n, dtype=bool)
        # the graph outputs read, and the arrays they fill (hidden_out is carried instead)
        names = [BETA, HIDDEN_OUT] if carry else [BETA]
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
            if carry:
                feeds[HIDDEN_IN] = h
            res = self.session.run(names, feeds)
            if carry:
                h = res.pop(1)
            for out, r in zip(outs, res, strict=True):
                out[i:i + chunk_rows] = r[:, 0]
        return beta.astype(np.float64), sigma.astype(np.float64), valid

    def estimate(self, recording: Recording,
                 faults: NDArray[np.int32] | None = None) -> Estimate:
        """:meth:`run_rows` over a recording with finite inputs, as an ``Estimate``
        (``sigma_rad`` None where the file has no σ output, as an observer without σ)."""
        from ..observers.base import Estimate

        beta, sigma, valid = self.run_rows(self.matrix(recording), recording.t_s, faults)
        return Estimate(recording.t_s, beta, sigma if self.has_sigma else None, valid,
                        observer=self.name)


class MlpGraph(OnnxGraph):
    """An MLP file (``graph = "mlp"``): stateless; batch in chunks; the step a closure over
    the single-sample binding (the latency-critical path)."""

    kind = "mlp"

    @functools.cached_property
    def step(self) -> Callable[..., StepResult]:
        from ..observers.base import StepResult

        get, missing = self.get_values, self.missing
        pack, xbuf, beta_mv, sigma_mv, valid_mv = (self._pack, self._x.data, self._beta_mv,
                                                   self._sigma_mv, self._valid_mv)
        run = functools.partial(self.session.run_with_iobinding, self._bindings[0],
                                self._run_options)

        def mlp_step(sample: Mapping[str, float], faults: int = 0) -> StepResult:
            try:
                vals = get(sample)
            except KeyError:
                raise missing(sample) from None
            pack(xbuf, 0, *vals)
            run()
            return StepResult(beta_mv[0], sigma_mv[0], valid_mv[0])

        return mlp_step

    def held_step(self, out: Any) -> Callable[[Mapping[str, float]], float]:
        """As :meth:`OnnxGraph.held_step`, a closure over the graph's buffers (no attribute
        look-ups, no extra frames). With the ``valid`` output a non-finite input makes β̂
        NaN (its validity columns are dot products over the whole row,
        :func:`~.mlp_graph.mlp_graph`), so the check follows the run; without it, it
        precedes the run."""
        get, missing = self.get_values, self.missing
        pack, xbuf, beta_mv, sigma_mv, valid_mv = (self._pack, self._x.data, self._beta_mv,
                                                   self._sigma_mv, self._valid_mv)
        run = functools.partial(self.session.run_with_iobinding, self._bindings[0],
                                self._run_options)
        isfinite, check_after, nan = math.isfinite, self.has_valid, math.nan

        def step(sample: Mapping[str, float]) -> float:
            """β̂ (rad) for one sample ``{channel: value}`` (SI); sets :attr:`valid` and
            :attr:`sigma_rad`."""
            try:
                vals = get(sample)
            except KeyError:
                raise missing(sample) from None
            if not (check_after or isfinite(sum(vals))):
                out.valid, out.sigma_rad = False, nan
                return out.last_beta  # type: ignore[no-any-return]
            pack(xbuf, 0, *vals)
            run()
            beta = beta_mv[0]
            if beta != beta:  # a non-finite input: hold the last estimate
                out.valid, out.sigma_rad = False, nan
                return out.last_beta  # type: ignore[no-any-return]
            out.valid = valid_mv[0]
            out.sigma_rad = sigma_mv[0]
            out.last_beta = beta
            return beta  # type: ignore[no-any-return]

        return step

    def run_rows(self, x: NDArray[Any], t_s: FloatArray | None = None,
                 faults: NDArray[np.int32] | None = None
                 ) -> tuple[FloatArray, FloatArray, BoolArray]:
        return self._run_chunks(x, carry=False)


class GruCellGraph(OnnxGraph):
    """A GRU cell file (``graph = "gru-cell"``): the hidden state carried between steps, one
    run per sample in batch too."""

    kind = "gru-cell"

    def _states(self) -> list[tuple[str, str, tuple[int, ...]]]:
        return [(HIDDEN_IN, HIDDEN_OUT, (1, 1, self.hidden))]


class GruSequenceGraph(GruCellGraph):
    """A GRU sequence file (``graph = "gru-sequence"``): streams as a cell; batch in chunks
    with the hidden state carried from one to the next."""

    kind = "gru-sequence"

    def run_rows(self, x: NDArray[Any], t_s: FloatArray | None = None,
                 faults: NDArray[np.int32] | None = None
                 ) -> tuple[FloatArray, FloatArray, BoolArray]:
        beta, sigma, valid = self._run_chunks(x, carry=True)
        valid[:self.warmup_steps] = False
        return beta, sigma, valid


class TcnStepGraph(OnnxGraph):
    """A TCN step file (``graph = "tcn-step"``): the filter state and input histories carried
    (metadata ``states``); each step also reads the sample's ``t_s`` and the input monitor's
    bits (``faults``, 0 without a monitor)."""

    kind = "tcn-step"

    def __init__(self, path: Path, session: Any, metadata: dict[str, Any]) -> None:
        # the sample's time and fault bits, bound by _extra_inputs
        self._t = np.zeros((1, 1), dtype=np.dtype(metadata["dtype"]))
        self._faults = np.zeros((1, 1), dtype=np.int32)
        super().__init__(path, session, metadata)

    def _states(self) -> list[tuple[str, str, tuple[int, ...]]]:
        return [(st["input"], st["output"], (1, *st["shape"]))
                for st in self.metadata.get("states", ())]

    def _extra_inputs(self) -> list[tuple[str, NDArray[Any]]]:
        return [(T_S, self._t), (FAULTS, self._faults)]

    def run_values(self, vals: tuple[float, ...] | list[float], t_s: float = math.nan,
                   faults: int = 0) -> tuple[float, float, bool]:
        self._t[0, 0] = t_s
        self._faults[0, 0] = faults
        return super().run_values(vals, t_s, faults)

    def sample_time(self, sample: Mapping[str, float]) -> float:
        """The sample's ``t_s`` (ChannelMissingError without it)."""
        try:
            return float(sample["t_s"])
        except KeyError:
            raise ChannelMissingError(f"sample lacks t_s, which {self.path.name} (a TCN step "
                                      "with its filter) needs") from None

    def run_rows(self, x: NDArray[Any], t_s: FloatArray | None = None,
                 faults: NDArray[np.int32] | None = None
                 ) -> tuple[FloatArray, FloatArray, BoolArray]:
        if t_s is None:
            raise ChannelMissingError(f"{self.path.name} (a TCN step with its filter) "
                                      "needs the samples' times t_s")
        return super().run_rows(x, t_s, faults)


#: The runner of each graph kind (metadata ``graph``, :data:`~.metadata.GRAPHS`).
RUNNERS: dict[str, type[OnnxGraph]] = {
    c.kind: c for c in (MlpGraph, GruCellGraph, GruSequenceGraph, TcnStepGraph)}
assert tuple(sorted(RUNNERS)) == tuple(sorted(GRAPHS)), "a runner per graph kind"
