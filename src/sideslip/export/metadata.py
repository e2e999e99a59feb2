"""The metadata of an exported ONNX file: what it holds, how it is written, read and checked.

Everything a consumer needs to know is in the model's ``metadata_props``, keys ``sideslip.*``
with JSON values: the graph kind, input/output names, shapes, units and channel order, the
vehicle, the observer and its configuration, the standardisation statistics and their origin
(the training split), the validity rule, the input-monitor bits and the package version.

File format 3 (``format_version``): format 2 (``beta_rad`` and ``valid`` of shape (N, 1);
format 1 had (N,)) plus the output ``sigma_rad`` (N, 1), the calibrated σ of β̂, where the
observer has one, described by the metadata key ``sigma``. The hybrid TCN's step (graph
``tcn-step``) adds the inputs ``t_s`` and ``faults`` and the state tensors of the key
``states``; its inner filter is described by the key ``filter``, its mirror map by
``mirror``. Files of format 2 (no σ) are
read as well. This module imports nothing heavier than the standard library at import time
(the runtime reads metadata with it).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import ArtifactError

if TYPE_CHECKING:
    from ..observers.learned.spec import LearnedExport

#: Version of the graph interface (input/output names and metadata keys) written here.
FORMAT_VERSION = 3
#: The versions :func:`decode_metadata` reads (a format-2 file has no ``sigma_rad``).
READABLE_FORMATS = (2, 3)
#: Prefix of every metadata key.
META_PREFIX = "sideslip."
#: Graph kinds (metadata key ``graph``).
GRAPHS = ("mlp", "gru-cell", "gru-sequence", "tcn-step")
#: Input and output names of the graphs.
MEASUREMENTS, HIDDEN_IN = "measurements", "hidden_in"
BETA, HIDDEN_OUT, VALID, SIGMA = "beta_rad", "hidden_out", "valid", "sigma_rad"
#: The TCN step's further inputs (time, the input monitor's bits) and its filter's state;
#: its other states are named in the metadata key ``states``.
T_S, FAULTS = "t_s", "faults"
FILTER_STATE_IN, FILTER_STATE_OUT = "filter_state_in", "filter_state_out"


def _channel_doc(name: str) -> dict[str, str]:
    from ..signals.schema import CHANNELS

    c = CHANNELS[name]
    return {"channel": name, "unit": c.unit, "description": c.description}


#: Where the vehicle's steering zero offset is applied (metadata key ``calibration``).
CALIBRATION_HOME = (
    "before the graph, by the reader: sideslip.io.read/load given the vehicle file (or a "
    "mapping that names it), sideslip live and the sideslip commands subtract steer_offset_rad "
    "from the logged steer_angle_rad (sideslip.signals.calibration.apply_steer_offset); the "
    "graph does not subtract it. A consumer that reads the sensors itself subtracts it once.")


def _steer_doc(doc: dict[str, str], desc: LearnedExport) -> dict[str, str]:
    """The steering column's doc, with the vehicle's steering zero offset where it has one:
    the observer was trained on (and the graph expects) the logged angle minus that offset,
    which the reader subtracts when it is given the vehicle file (:data:`CALIBRATION_HOME`)."""
    offset = float(desc.vehicle.get("steer_offset_rad", 0.0))
    if doc["channel"] != "steer_angle_rad" or offset == 0.0:
        return doc
    return {**doc, "description": f"{doc['description']}; calibrated: the logged angle minus "
            f"the vehicle's steering zero offset steer_offset_rad = {offset!r} rad, which "
            "sideslip.io.read/load subtract when given the vehicle file (see the metadata key "
            "calibration); the graph does not subtract it"}


def _calibration_doc(desc: LearnedExport) -> dict[str, Any]:
    """The ``calibration`` entry: the vehicle calibration the inputs carry and who applies it."""
    return {"steer_offset_rad": float(desc.vehicle.get("steer_offset_rad", 0.0)),
            "applied": CALIBRATION_HOME,
            "inputs_are": "calibrated" if "steer_angle_rad" in desc.channels else
                          "as logged (no steering input)"}


def _interface(desc: LearnedExport, graph: str, dtype: str, validity: bool,
               sigma: bool, states: Sequence[Any]
               ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    channels = list(desc.channels)
    rows = {"mlp": "one row per sample", "gru-cell": "one row per independent stream (one step)",
            "gru-sequence": "one row per time step of one stream, in time order",
            "tcn-step": "one row per independent stream (one step)"}[graph]
    n = "T" if graph == "gru-sequence" else "N"
    inputs: list[dict[str, Any]] = [{
        "name": MEASUREMENTS, "dtype": dtype, "shape": [n, len(channels)],
        "unit": "SI, per column", "columns": [_steer_doc(_channel_doc(c), desc) for c in channels],
        "description": f"raw in-car measurements, {rows}, columns in this order",
    }]
    outputs: list[dict[str, Any]] = [{
        "name": BETA, "dtype": dtype, "shape": [n, 1], "unit": "rad",
        "description": "side-slip angle at the CoG, β = atan2(vy, vx), ISO 8855",
    }]
    if graph != "mlp":
        h = hidden_size(desc)
        streams = 1 if graph == "gru-sequence" else "N"
        inputs.append({"name": HIDDEN_IN, "dtype": dtype, "shape": [1, streams, h],
                       "unit": "1", "description": "GRU hidden state before this step (the "
                       "first row); zeros at the start of a drive (after a reset)"})
        outputs.append({"name": HIDDEN_OUT, "dtype": dtype, "shape": [1, streams, h],
                        "unit": "1", "description": "GRU hidden state after this step (the "
                        "last row); feed it back as hidden_in at the next call"})
    if graph == "tcn-step":
        inputs += [
            {"name": T_S, "dtype": dtype, "shape": [n, 1], "unit": "s",
             "description": "the sample's time (the filter's step is the difference to the "
                            "previous sample's; a step outside (0, dt_max_s] restarts it)"},
            {"name": FAULTS, "dtype": "int32", "shape": [n, 1], "unit": "1",
             "description": "the input monitor's fault bits of this sample "
                            "(sideslip.signals.monitor; 0 where nobody monitors): the filter "
                            "ignores its measurements where one of filter.gated_bits is set"},
            *({"name": st.input, "dtype": dtype, "shape": [n, *st.shape], "unit": "mixed",
               "description": f"{st.description}, before this step; zeros at the start of a "
                              "drive (after a reset)"} for st in states)]
    if validity:
        outputs.append({"name": VALID, "dtype": "bool", "shape": [n, 1], "unit": "1",
                        "description": "inputs inside the training envelope, speed above "
                                       "the minimum, finite output (GRU: the consumer also "
                                       "discards the first warmup_steps steps after a "
                                       "reset)" if graph != "tcn-step" else
                                       "inputs inside the training envelope, speed above "
                                       "the minimum, finite output, the filter in its dynamic "
                                       "mode (the consumer also discards the first "
                                       "warmup_steps steps after a reset: the network's "
                                       "receptive field)"})
    if sigma:
        outputs.append({"name": SIGMA, "dtype": dtype, "shape": [n, 1], "unit": "rad",
                        "description": "standard deviation of beta_rad, calibrated on "
                                       "held-out residuals of the training split (what "
                                       "exactly: sigma.calibrated_on; the formula and its "
                                       "coefficients: metadata key sigma)"})
    outputs += [{"name": st.output, "dtype": dtype, "shape": [n, *st.shape], "unit": "mixed",
                 "description": f"{st.description}, after this step; feed it back as "
                                f"{st.input} at the next call"} for st in states]
    return inputs, outputs


def hidden_size(desc: LearnedExport) -> int:
    """The GRU's hidden size H (0 for a network without a hidden state)."""
    return int(getattr(desc.network, "hidden", 0))


def _sigma_doc(desc: LearnedExport) -> dict[str, Any]:
    """The ``sigma`` entry: the σ model of ``desc`` (coefficients, scale, what it was
    calibrated on) with its formula and constants."""
    from ..observers.uncertainty import SIGMA_FLOOR_RAD, SIGMA_SPEED_REF_MPS
    from ..units import G_MPS2

    assert desc.sigma is not None
    return {
        "formula": "sigma_rad = max(scale * exp(coef[0] + coef[1]*a + coef[2]*a^2 + "
                   "coef[3]*ln(v / speed_ref_mps)), floor_rad); a = min(|ay_mps2|, "
                   "ay_max_mps2) / g_mps2 (ay_mps2 0 where it is not an input column), "
                   "v = min(max(speed, speed_min_mps), speed_max_mps), "
                   "speed = measurements @ speed_weights",
        **desc.sigma.to_dict(),
        "g_mps2": G_MPS2,
        "speed_ref_mps": SIGMA_SPEED_REF_MPS, "floor_rad": SIGMA_FLOOR_RAD,
        "speed_weights": [float(w) for w in desc.speed_weights],
    }


def _numbers(fields: Mapping[str, Any]) -> dict[str, float]:
    return {k: float(v) for k, v in fields.items()}


def build_metadata(desc: LearnedExport, graph: str, dtype: str, validity: bool,
                   monitor_bits: int, sigma: bool,
                   states: Sequence[Any] = ()) -> dict[str, Any]:
    """The metadata of a file holding ``desc`` as ``graph`` (one of :data:`GRAPHS`), with
    ``monitor_bits`` the input-monitor bits that invalidate the observer's output (its fitted
    limits are ``desc.monitor``); ``sigma``:
    the file has the ``sigma_rad`` output (of ``desc.sigma``); ``states``: the TCN step's
    state tensors (``input``, ``output``, ``shape`` after N, ``description``), described in
    the key ``states``, its filter in the key ``filter``."""
    from .. import __version__
    from ..observers.monitoring import FLAGGED_SIGMA_FACTOR
    from ..signals.schema import OBSERVER_RATE_HZ

    inputs, outputs = _interface(desc, graph, dtype, validity, sigma, states)
    st, tg = desc.inputs, desc.target
    validity_rule: dict[str, Any] = {
        "envelope_margin_sigma": float(desc.envelope_margin_sigma),
        "min_speed_mps": float(desc.min_speed_mps),
        "warmup_steps": int(desc.warmup_steps),
    }
    extra: dict[str, Any] = {}
    if graph == "tcn-step":
        assert desc.filter is not None
        extra = {
            "states": [{"input": st.input, "output": st.output, "shape": list(st.shape),
                        "description": st.description} for st in states],
            "filter": {"observer": "ekf-dbm", "gated_bits": int(desc.filter_gated_bits),
                       "features": bool(desc.filter_features),
                       "correction_gain": float(desc.correction_gain),
                       "model": _numbers(desc.filter.model._asdict()),
                       "prior": _numbers(desc.filter.prior._asdict()),
                       "loop": _numbers(desc.filter.loop._asdict())},
            "mirror": None if desc.mirror is None else {
                "signs": [float(x) for x in desc.mirror[0]],
                "source": [int(i) for i in desc.mirror[1]]},
        }
    return {
        "format_version": FORMAT_VERSION,
        "package_version": __version__,
        "observer": desc.observer,
        "graph": graph,
        "config": dict(desc.config),
        "vehicle": dict(desc.vehicle),
        # the steering zero offset the measurements carry subtracted, and where it is applied
        "calibration": _calibration_doc(desc),
        "channels": list(desc.channels),
        "inputs": inputs,
        "outputs": outputs,
        "dtype": dtype,
        # the rate sideslip.io.load resamples every log to, and the observers are trained at
        # (the GRU's dynamics, the warm-up length in steps assume it)
        "rate_hz": OBSERVER_RATE_HZ,
        "standardisation": {
            "origin": "training split",
            "n_train_samples": desc.n_train_samples,
            "input_columns": [*desc.channels, *(desc.feature_names or (desc.extra_feature,))],
            "inputs": {"mean": st.mean.tolist(), "std": st.std.tolist(),
                       "lo": st.lo.tolist(), "hi": st.hi.tolist()},
            "target": {"column": BETA, "mean": tg.mean.tolist(), "std": tg.std.tolist()},
        },
        "validity": validity_rule if validity else None,
        "sigma": _sigma_doc(desc) if sigma else None,
        # input-monitor fault bits (sideslip.signals.monitor) that invalidate this observer's
        # output; the monitor is causal code beside the graph, not in it
        "monitor_bits": int(monitor_bits),
        # the monitor's limits fitted with the observer (sideslip.signals.redundancy), so that
        # a monitored run of the file flags the samples the observer's own run flags
        "monitor": None if desc.monitor is None else dict(desc.monitor),
        # graceful degradation: not in the graph; the runtime wrapper substitutes flagged
        # inputs before the graph reads them, as the observer does
        "degradation": {
            "substitution": True,
            "where": "runtime wrapper: sideslip.observers.monitoring.Monitored "
                     "(OnnxStepper(path, monitor=True)), not the graph",
            "what": "while the input monitor flags a wheel, the gyro (bit yaw_rate) or the "
                    "steering offset, the graph is fed what the other channels imply "
                    "(sideslip.signals.substitute); sigma_rad on every flagged sample widened "
                    "by sigma_factor",
            "sigma_factor": float(FLAGGED_SIGMA_FACTOR)},
        "training": dict(desc.training) or None,
        **extra,
    }


def encode_metadata(meta: Mapping[str, Any]) -> dict[str, str]:
    """``metadata_props`` entries: the prefixed keys with JSON values."""
    return {META_PREFIX + k: json.dumps(v) for k, v in meta.items()}


def decode_metadata(props: Mapping[str, str], origin: Any) -> dict[str, Any]:
    """The ``sideslip.*`` entries of ``props`` JSON-decoded, without the prefix; raises
    :class:`~sideslip.errors.ArtifactError` for a file not written by sideslip or written in
    a format version not in :data:`READABLE_FORMATS` (``origin`` names the file in the
    message)."""
    meta = {k[len(META_PREFIX):]: json.loads(v) for k, v in props.items()
            if k.startswith(META_PREFIX)}
    if "graph" not in meta or "channels" not in meta:
        raise ArtifactError(f"{origin}: not an ONNX file exported by sideslip (no "
                            f"{META_PREFIX}graph / {META_PREFIX}channels metadata); found keys "
                            f"{sorted(props)}")
    version = meta.get("format_version")
    if version not in READABLE_FORMATS:
        raise ArtifactError(f"{origin}: exported in sideslip ONNX format {version} (package "
                            f"{meta.get('package_version', '?')}); this version reads formats "
                            f"{' and '.join(map(str, READABLE_FORMATS))} (format 1 had "
                            "beta_rad/valid of shape (N,), format 2 has (N, 1), format 3 adds "
                            "sigma_rad); export the model again")
    if meta["graph"] not in GRAPHS:
        raise ArtifactError(f"{origin}: unknown graph kind {meta['graph']!r}; known: "
                            f"{', '.join(GRAPHS)}")
    return meta


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The ``sideslip.*`` metadata of an exported file, JSON-decoded, without the prefix."""
    import onnx

    model = onnx.load(str(path), load_external_data=False)
    return decode_metadata({p.key: p.value for p in model.metadata_props}, path)
