"""What every command shares: reading logs, resolving the vehicle, the protocol settings."""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from ..errors import ChannelMissingError, ConfigError, VehicleError
from ..evaluation.protocol import ProtocolConfig
from ..evaluation.split import DatasetSplit, SplitConfig
from ..observers import (
    Observer,
    check_compatible,
    load_observer,
    missing_channels,
    observer_traits,
)
from ..signals.calibration import apply_steer_offset
from ..signals.derived import MIN_SPEED_MPS
from ..signals.recording import Recording, recorded_vehicle
from ..signals.schema import OBSERVER_RATE_HZ
from ..vehicle.presets import VehicleParams, get_vehicle

Log = Callable[[str], None]


def quiet(message: str) -> None:
    """A ``log`` that drops the message."""


def read_logs(path: str | Path, mapping: str | None, vehicle: str | None,
              rate_hz: float | None = OBSERVER_RATE_HZ, interpolate_nan_s: float = 0.0, *,
              calibrate: bool = True) -> list[Recording]:
    """The recordings of a log or folder, resampled to ``rate_hz`` (None: the native rate).

    With ``calibrate`` and a vehicle known (``vehicle``, else the one the logs name) that
    carries a steering zero offset, ``steer_angle_rad`` is corrected by it
    (:func:`~sideslip.signals.calibration.apply_steer_offset`; the reader applies each
    recording's own vehicle already, :func:`sideslip.io.read`; here the one vehicle of the run
    is applied, once)."""
    from .. import io as sio

    kw: dict[str, Any] = {"mapping": mapping, "vehicle": vehicle,
                          "interpolate_nan_s": interpolate_nan_s, "calibrate": calibrate}
    recs = sio.read(path, **kw) if rate_hz is None else sio.load(path, rate_hz=rate_hz, **kw)
    if calibrate:
        try:
            veh = vehicle_for(recs, vehicle)
        except VehicleError:  # no single vehicle: nothing to calibrate with
            return recs
        recs = calibrated(recs, veh)
    return recs


def calibrated(recordings: Sequence[Recording], vehicle: VehicleParams) -> list[Recording]:
    """``recordings`` with the steering zero offset of ``vehicle`` applied (once)."""
    return [apply_steer_offset(r, vehicle) for r in recordings]


def vehicle_for(recordings: Sequence[Recording], vehicle: str | None) -> VehicleParams:
    """The vehicle named by ``vehicle`` (preset or TOML), else the one the logs name."""
    if vehicle:
        return get_vehicle(vehicle)
    found = recorded_vehicle(recordings)  # by parameters; raises for mixed or unknown ones
    if found is None:
        raise VehicleError("the log does not say which vehicle it is: pass --vehicle PRESET or "
                           "--vehicle FILE.toml")
    return found


def protocol_config(split_by: str = "blocks", block_s: float = 30.0, seed: int = 0,
                    min_speed_mps: float = MIN_SPEED_MPS) -> ProtocolConfig:
    """The evaluation protocol with a split by ``"blocks"`` of ``block_s`` or by ``"files"``."""
    method: Literal["blocks", "files"] = "files" if split_by == "files" else "blocks"
    return ProtocolConfig(split=SplitConfig(method=method, block_s=block_s, seed=seed),
                          min_speed_mps=min_speed_mps)


def cannot_run(observer_name: str, recordings: Sequence[Recording]) -> str | None:
    """Why observer ``observer_name`` cannot run on (be trained on) every one of
    ``recordings``, in the words ``sideslip info`` prints; None where it can. The one test
    that ``info`` and ``evaluate`` share, so that they never disagree."""
    common = set.intersection(*(set(r.names) for r in recordings)) if recordings else set()
    lacks = missing_channels(observer_name, common)
    return f"observer {observer_name} cannot run on this log: it lacks {'; '.join(lacks)}" \
        if lacks else None


def check_can_run(observer_name: str, recordings: Sequence[Recording]) -> None:
    """:class:`ChannelMissingError` with :func:`cannot_run`'s line where it cannot run."""
    why = cannot_run(observer_name, recordings)
    if why is not None:
        raise ChannelMissingError(why)


def check_inputs(observer_name: str, inputs: Sequence[str] | None) -> None:
    """``--inputs`` is for learned observers only: ConfigError for another one."""
    if inputs is not None and not observer_traits(observer_name).learned:
        raise ConfigError(f"--inputs chooses the inputs of a learned observer; {observer_name} "
                          "reads fixed channels: drop --inputs")


def load_trained(model: str | Path, recordings: Sequence[Recording], vehicle: str | None, *,
                 load: Callable[[str | Path], Observer] = load_observer
                 ) -> tuple[Observer, list[Recording]]:
    """A trained artifact (read by ``load``), checked against every recording (the vehicle
    strictly unless one was named), and the recordings calibrated for its vehicle."""
    obs = load(model)
    recs = calibrated(recordings, obs.vehicle)
    for r in recs:
        check_compatible(obs, r, vehicle_strict=vehicle is None)
    return obs, recs


def cache_root(cache_dir: str | Path | None = None) -> Path:
    """The cache folder of built data sets: ``cache_dir``, else ``$SIDESLIP_CACHE``, else
    ``~/.cache/sideslip``."""
    if cache_dir is not None:
        return Path(cache_dir)
    return Path(os.environ.get("SIDESLIP_CACHE", str(Path.home() / ".cache" / "sideslip")))


def write_json(path: str | Path, document: dict[str, Any]) -> None:
    """``document`` as indented JSON."""
    Path(path).write_text(json.dumps(document, indent=2, default=float))


def collecting_warnings(build: Callable[[], list[Recording]],
                        log: Log, prefix: str) -> list[Recording]:
    """``build()``, logging each warning it raised as ``{prefix}note: message``."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        recs = build()
    for w in caught:
        log(f"{prefix}note: {w.message}")
    return recs


@dataclass(frozen=True)
class Trained:
    """What ``sideslip train`` did."""

    path: Path
    fit_s: float
    description: dict[str, Any]
    #: The channels the observer reads.
    inputs: tuple[str, ...] = ()
    #: Further artifacts written (the pre-trained model of a fine-tuned one).
    also_wrote: tuple[Path, ...] = ()
    #: Samples of the split it was trained on (``train``, ``validation``, ``test``,
    #: ``guard``); the observer fits on those of them with a usable reference.
    counts: dict[str, int] = field(default_factory=dict)


def labelled_pieces(split: DatasetSplit, every: int | None
                    ) -> tuple[list[Recording], list[Recording], dict[str, int]]:
    """The training and validation pieces of ``split`` and their sample counts; with
    ``every`` = N, only those of every N-th recording (the N-th, 2N-th, … in the order
    read: a fraction 1/N of the labelled runs, fixed before training). The test part is
    the split's, whatever ``every``."""
    if every is None:
        return split.train, split.validation, split.counts()
    if every < 1 or every > len(split.recordings):
        raise ConfigError(f"every {every}-th run: the data have {len(split.recordings)} "
                          "recording(s); choose 1 to that many")
    chosen = DatasetSplit(split.config, split.recordings[every - 1::every])
    counts = {**split.counts(), **{k: chosen.counts()[k] for k in ("train", "validation")},
              "labelled_runs": len(chosen.recordings), "runs": len(split.recordings)}
    return chosen.train, chosen.validation, counts
