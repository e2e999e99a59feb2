"""The estimate file: per sample, the recording, the time base, β̂, σ and validity.

One row per sample, units in the column names (:data:`COLUMNS`, then ``beta_ref_rad`` where the
recording has a reference and one ``diag_<name>`` column per per-sample diagnostic). Parquet
(``.parquet``) or CSV (``.csv``, full float64 precision). Any object with the fields of
:class:`sideslip.observers.Estimate` can be written (:class:`EstimateColumns`).

Or a ROS 2 bag (``.mcap``, :func:`write_estimates_mcap`), to see β̂ beside the drive in
Foxglove, PlotJuggler or rqt_bag: one message :data:`ESTIMATE_MSG` (``sideslip_msgs/msg/
SideSlipEstimate``, its definition stored in the file) per sample on :data:`ESTIMATE_TOPIC`,
stamped with the drive's own time: ``meta.extra["time_origin_ns"]`` (the absolute time of
``t_s`` = 0 that the CAN and ROS 2 readers record) + ``t_s``; logs without an absolute time
(CSV, Parquet…) are stamped with ``t_s`` since the epoch. :class:`McapEstimateWriter` writes
them one at a time (``sideslip live --out``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..errors import ConfigError
from ..signals.recording import Recording

#: Columns of an estimate file (units in the names).
COLUMNS = ("recording", "t_s", "beta_hat_rad", "sigma_rad", "valid")

#: The ROS 2 topic and message type of estimates written as MCAP.
ESTIMATE_TOPIC = "/sideslip/estimate"
ESTIMATE_TYPE = "sideslip_msgs/msg/SideSlipEstimate"
#: Its definition (ROS 2 .msg, with the types it uses appended as ``ros2 bag`` stores them).
ESTIMATE_MSG = """\
# The side-slip angle estimate of one sample of a drive (sideslip estimate --out X.mcap).
# header.stamp: the drive's own time of the sample; header.frame_id: base_link.
std_msgs/Header header
# beta_hat = atan2(vy, vx) at the centre of gravity, rad; REP 103 / ISO 8855 axes
# (x forward, y left): positive when the car slides to the left.
float64 beta_rad
# The observer's stated 1-sigma uncertainty of beta_rad, rad (NaN where it states none).
float64 sigma_rad
# False where the input monitor flagged the sample (do not trust beta_rad there).
bool valid
# The recording (segment of the log) the sample belongs to.
string recording
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""


class EstimateColumns(Protocol):
    """What the writer reads of an estimate (the fields of :class:`sideslip.observers.Estimate`)."""

    @property
    def t_s(self) -> NDArray[np.float64]: ...
    @property
    def beta_rad(self) -> NDArray[np.float64]: ...
    @property
    def sigma_rad(self) -> NDArray[np.float64] | None: ...
    @property
    def valid(self) -> NDArray[np.bool_] | None: ...
    @property
    def diagnostics(self) -> Mapping[str, NDArray[np.float64]]: ...
    def __len__(self) -> int: ...


def estimates_frame(recordings: Sequence[Recording],
                    estimates: Sequence[EstimateColumns]) -> pd.DataFrame:
    """One table of the estimates of ``recordings`` (in order), the columns of the file."""
    frames = []
    for rec, est in zip(recordings, estimates, strict=True):
        sigma = est.sigma_rad if est.sigma_rad is not None else np.full(len(est), np.nan)
        d = {"recording": rec.meta.name, "t_s": est.t_s, "beta_hat_rad": est.beta_rad,
             "sigma_rad": sigma, "valid": np.asarray(est.valid, dtype=bool)}
        if "beta_ref_rad" in rec:
            d["beta_ref_rad"] = rec["beta_ref_rad"]
        for k, v in est.diagnostics.items():
            if np.shape(v) == (len(est),):
                d[f"diag_{k}"] = v
        frames.append(pd.DataFrame(d))
    return pd.concat(frames, ignore_index=True)


def write_estimates(recordings: Sequence[Recording], estimates: Sequence[EstimateColumns],
                    path: str | Path) -> Path:
    """Write estimates as Parquet (``.parquet``) or CSV (``.csv``), full float64 precision."""
    p = Path(path)
    if p.suffix.lower() == ".mcap":
        return write_estimates_mcap(recordings, estimates, p)
    df = estimates_frame(recordings, estimates)
    p.parent.mkdir(parents=True, exist_ok=True)
    if p.suffix.lower() == ".parquet":
        df.to_parquet(p, index=False)
    elif p.suffix.lower() == ".csv":
        df.to_csv(p, index=False, float_format="%.17g")
    else:
        raise ConfigError(f"output {p}: use a .parquet, .csv or .mcap file name")
    return p


def stamps_ns(recording: Recording) -> NDArray[np.int64]:
    """The absolute time of each sample, ns: ``meta.extra["time_origin_ns"]`` + ``t_s``."""
    origin = int(dict(recording.meta.extra).get("time_origin_ns", "0"))
    return origin + np.round(recording.t_s * 1e9).astype(np.int64)


class McapEstimateWriter:
    """Estimates written to a ROS 2 MCAP file message by message: :data:`ESTIMATE_TYPE` on
    :data:`ESTIMATE_TOPIC` (log and publish time equal the header stamp).

    ``chunk_size`` (bytes) is how much the file's writer collects before it compresses and
    writes a chunk; every chunk written is flushed to the file at once, so a live run
    (small chunks) leaves on disk all but its last chunk if it is killed, and a file that
    :meth:`close` (or the ``with`` block) finishes with its index and summary."""

    def __init__(self, path: str | Path, *, chunk_size: int = 1 << 20) -> None:
        try:
            from mcap_ros2.writer import Writer
        except ImportError:
            raise ConfigError("writing estimates as MCAP needs the packages mcap and "
                              "mcap-ros2-support: pip install 'sideslip[logs]'") from None
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = self.path.open("wb")
        self._w = Writer(self._f, chunk_size=chunk_size)
        self._schema = self._w.register_msgdef(ESTIMATE_TYPE, ESTIMATE_MSG)
        self._closed = False

    def write(self, stamp_ns: int, beta_rad: float, sigma_rad: float, valid: bool,
              recording: str, sequence: int) -> None:
        """One estimate at the absolute time ``stamp_ns`` (ns since the epoch)."""
        self._w.write_message(ESTIMATE_TOPIC, self._schema, {
            "header": {"stamp": {"sec": stamp_ns // 1_000_000_000,
                                 "nanosec": stamp_ns % 1_000_000_000},
                       "frame_id": "base_link"},
            "beta_rad": beta_rad, "sigma_rad": sigma_rad, "valid": valid,
            "recording": recording},
            log_time=stamp_ns, publish_time=stamp_ns, sequence=sequence)
        self._f.flush()  # a no-op until the writer has written a chunk

    def close(self) -> Path:
        """Finish the file (index, summary) and close it; again: nothing."""
        if not self._closed:
            self._closed = True
            try:
                self._w.finish()
            finally:
                self._f.close()
        return self.path

    def __enter__(self) -> McapEstimateWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_estimates_mcap(recordings: Sequence[Recording],
                         estimates: Sequence[EstimateColumns], path: str | Path) -> Path:
    """Write estimates as a ROS 2 MCAP file: :data:`ESTIMATE_TYPE` messages on
    :data:`ESTIMATE_TOPIC` at the drive's time stamps (:func:`stamps_ns`; log and publish time
    equal the header stamp). β̂ and σ are float64, so they read back to the bit."""
    with McapEstimateWriter(path) as w:
        for rec, est in zip(recordings, estimates, strict=True):
            sigma = est.sigma_rad if est.sigma_rad is not None else np.full(len(est), np.nan)
            valid = np.asarray(est.valid, dtype=bool) if est.valid is not None else \
                np.ones(len(est), dtype=bool)
            for k, ns in enumerate(stamps_ns(rec).tolist()):
                w.write(ns, float(est.beta_rad[k]), float(sigma[k]), bool(valid[k]),
                        rec.meta.name, k)
    return Path(path)


def read_estimates(path: str | Path) -> pd.DataFrame:
    """An estimate file written by :func:`write_estimates` (Parquet or CSV) as a table."""
    p = Path(path)
    return pd.read_parquet(p) if p.suffix.lower() == ".parquet" else pd.read_csv(p)


__all__ = ["COLUMNS", "ESTIMATE_MSG", "ESTIMATE_TOPIC", "ESTIMATE_TYPE", "EstimateColumns",
           "McapEstimateWriter",
           "estimates_frame", "read_estimates", "stamps_ns", "write_estimates",
           "write_estimates_mcap"]
