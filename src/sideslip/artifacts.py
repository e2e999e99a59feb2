"""Model artifacts: arrays + configuration + vehicle + channel list, never a pickled object.

An artifact is one safetensors file. Its tensors are the fitted arrays (network weights,
normalisation statistics, tuned filter parameters); its string metadata holds JSON for the
observer's configuration, the vehicle preset, the input channels and the package version, and a
SHA-256 over all of it so that a corrupted or edited file is refused. Loading never executes
code from the file: safetensors stores raw little-endian arrays and a JSON header.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ArtifactError

FORMAT = "sideslip-artifact"
FORMAT_VERSION = "1"


@dataclass(frozen=True)
class Artifact:
    observer: str
    config: dict[str, Any]
    vehicle: dict[str, Any]
    channels: list[str]
    arrays: dict[str, NDArray[Any]]
    package_version: str
    info: dict[str, Any]


def _digest(meta: dict[str, str], arrays: dict[str, NDArray[Any]]) -> str:
    h = hashlib.sha256()
    for k in sorted(meta):
        h.update(k.encode())
        h.update(b"\0")
        h.update(meta[k].encode())
        h.update(b"\0")
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(k.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_artifact(path: str | Path, *, observer: str, config: dict[str, Any],
                  vehicle: dict[str, Any], channels: list[str] | tuple[str, ...],
                  arrays: dict[str, NDArray[Any]], info: dict[str, Any] | None = None) -> Path:
    """Write an artifact; returns its path."""
    from safetensors.numpy import save_file

    from . import __version__

    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "observer": observer,
        "config": json.dumps(config, sort_keys=True),
        "vehicle": json.dumps(vehicle, sort_keys=True),
        "channels": json.dumps(list(channels)),
        "package_version": __version__,
        "info": json.dumps(info or {}, sort_keys=True, default=float),
    }
    arrs = {k: np.ascontiguousarray(v) for k, v in arrays.items()}
    if not arrs:  # safetensors needs at least one tensor to be useful across versions
        arrs = {"_empty": np.zeros(1, dtype=np.float64)}
    meta["sha256"] = _digest(meta, arrs)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    save_file(arrs, str(p), metadata=meta)
    return p


def load_artifact(path: str | Path) -> Artifact:
    """Read and verify an artifact. Raises :class:`ArtifactError` on anything unexpected."""
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    p = Path(path)
    if not p.is_file():
        raise ArtifactError(f"model artifact {p} does not exist")
    try:
        from safetensors import safe_open

        with safe_open(str(p), framework="numpy") as f:
            meta = dict(f.metadata() or {})
        arrays = load_file(str(p))
    except (SafetensorError, OSError, ValueError, RuntimeError, json.JSONDecodeError) as e:
        raise ArtifactError(f"{p} is not a readable sideslip model artifact (corrupt, truncated, "
                            f"or another format): {e}") from None
    except Exception as e:  # safetensors' Rust core raises its own exception types
        raise ArtifactError(f"{p} is not a readable sideslip model artifact: "
                            f"{type(e).__name__}: {e}") from None
    if meta.get("format") != FORMAT:
        raise ArtifactError(f"{p} is not a sideslip model artifact (format "
                            f"{meta.get('format')!r})")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ArtifactError(f"{p}: artifact format version {meta.get('format_version')!r} is not "
                            f"supported (expected {FORMAT_VERSION})")
    stored = meta.pop("sha256", None)
    if stored is None or stored != _digest(meta, arrays):
        raise ArtifactError(f"{p}: checksum mismatch: the artifact was modified or corrupted "
                            "after it was written; retrain or restore the original file")
    arrays.pop("_empty", None)
    try:
        return Artifact(
            observer=meta["observer"],
            config=json.loads(meta["config"]),
            vehicle=json.loads(meta["vehicle"]),
            channels=list(json.loads(meta["channels"])),
            arrays=arrays,
            package_version=meta["package_version"],
            info=json.loads(meta.get("info", "{}")),
        )
    except (KeyError, json.JSONDecodeError) as e:
        raise ArtifactError(f"{p}: artifact metadata incomplete: {e}") from None
