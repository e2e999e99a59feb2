"""Running an exported file with onnxruntime: :class:`OnnxStepper`, around the runner of the
file's graph kind (:mod:`.runners`: :func:`~.runners.open_graph`, one
:class:`~.runners.OnnxGraph` subclass per metadata ``graph``).

This module imports only numpy, onnxruntime and light package modules (errors, the metadata
format), so that a consumer runs an exported file without torch, numba or scipy. The shared
input monitor (``OnnxStepper(path, monitor=True)``) is the package's
:class:`~sideslip.observers.monitoring.Monitored` around the runner, imported only then.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ArtifactError
from ..streams import held_results
from .runners import (
    RUNNERS,
    GruCellGraph,
    GruSequenceGraph,
    MlpGraph,
    OnnxGraph,
    TcnStepGraph,
    open_graph,
)

if TYPE_CHECKING:
    from ..observers.monitoring import Monitored
    from ..signals.recording import Recording

__all__ = ["RUNNERS", "GruCellGraph", "GruSequenceGraph", "MlpGraph", "OnnxGraph", "OnnxStepper",
           "TcnStepGraph", "open_graph"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class OnnxStepper:
    """Runs an exported file: :meth:`step` (streaming), :meth:`run_batch`, :meth:`reset`.

    * :meth:`step` — one sample dict ``{channel: value}`` (SI; a TCN file also reads its
      ``t_s``) -> β̂ in rad; carries the GRU hidden state or the TCN's states between calls;
      :attr:`valid` holds the last step's validity (incl. the warm-up), :attr:`sigma_rad`
      its σ.
    * :meth:`run_batch` — a whole recording (see :meth:`OnnxGraph.run_rows`).
    * :meth:`reset` — start of a drive (zero states, warm-up counter 0).

    The file runs in the runner of its graph kind (:attr:`graph`, from :func:`open_graph`).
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
        self.graph = open_graph(path)
        g = self.graph
        self.path, self.session, self.metadata = g.path, g.session, g.metadata
        self.channels, self.dtype, self.hidden = g.channels, g.dtype, g.hidden
        #: The file's graph kind (metadata ``graph``), and the same as flags.
        self.kind = g.kind
        self.is_gru, self.is_sequence = g.kind.startswith("gru"), g.kind == "gru-sequence"
        self.is_tcn = g.kind == "tcn-step"
        self.warmup_steps, self.monitor_bits = g.warmup_steps, g.monitor_bits
        #: Validity of the last :meth:`step` (True where the file has no ``valid`` output,
        #: apart from the GRU warm-up).
        self.valid = False
        #: σ of the last :meth:`step`, rad (NaN where the file has no σ output or the sample
        #: was not run).
        self.sigma_rad = math.nan
        #: The estimate a skipped sample holds (0 after a reset).
        self.last_beta = 0.0
        self.monitored: Monitored | None = None
        if monitor:
            from ..observers.monitoring import Monitored

            self.monitored = Monitored(g)
        else:
            # the runner's closure stands in for the method (the latency-critical path)
            self.step = g.held_step(self)  # type: ignore[method-assign, assignment]
        self.reset()

    def reset(self) -> None:
        """Start of a drive: zero hidden state, warm-up counter 0, held estimate 0."""
        if self.monitored is not None:
            self.monitored.reset()
        else:
            self.graph.reset()
        self.last_beta = 0.0

    def step(self, sample: Mapping[str, float]) -> float:
        """β̂ (rad) for one sample ``{channel: value}`` (SI); sets :attr:`valid` and
        :attr:`sigma_rad` (without the monitor: the runner's :meth:`OnnxGraph.held_step`)."""
        assert self.monitored is not None
        out = self.monitored.step(sample)
        self.valid, self.sigma_rad = bool(out.valid), out.sigma_rad
        return out.beta_rad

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
