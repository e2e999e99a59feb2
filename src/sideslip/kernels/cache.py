"""Keep numba's on-disk cache of the package's compiled code in step with its sources.

numba (``cache=True``) checks a cached function against its own source file only: a changed
compiled function that it calls, or a changed global constant that it reads, in another file
goes unnoticed (numba documentation, "Notes on caching": cache invalidation does not recognise
changes in functions defined in a different file). The compiled code of the package calls across
modules (the dense-chain forward of :mod:`sideslip.kernels.dense` from training and from the
observers, the tire model from the plant, the DBM model from the EKF loop); after one of the
modules in :data:`KERNEL_MODULES` changes (an edit, a ``git checkout``) the cached kernels of
the others would silently run the old code.

:func:`refresh_kernel_cache` keeps a SHA-256 of these sources next to their cache and, where it
differs, removes their cache files; numba rebuilds them on first use. It has to run before the
first compiled call of the process, since a kernel loaded from a stale cache stays loaded. The
entry points that compute call it first (constructors only store configuration, so an observer
built and never used touches no file): :meth:`sideslip.observers.Observer.fit`,
:meth:`~sideslip.observers.Observer.estimate`, :meth:`~sideslip.observers.Observer.reset` (and
so the first :meth:`~sideslip.observers.Observer.step`),
:meth:`~sideslip.observers.Observer.held_out_residuals` and
:meth:`~sideslip.observers.Observer.from_artifact` (loading); the EKF's ``filter_outputs``;
:class:`sideslip.observers.Monitored`'s ``estimate`` and first ``step`` (the input monitor is
compiled); a learned observer's streamed fit and the fleet trainer's row writer (a worker's
observer is unpickled, not fitted); :func:`sideslip.sim.integrate.simulate` and
:meth:`sideslip.sim.scenarios.PathBuilder.build`; and the test session first of all.
An installed release is not affected (all its files are new together); this is for a checkout
that is being edited.
"""

from __future__ import annotations

import hashlib
import importlib
import os
import threading
from collections.abc import Sequence
from pathlib import Path

#: The modules with compiled functions, or constants that compiled functions read (by name,
#: so that this module imports none of them until asked).
KERNEL_MODULES: tuple[str, ...] = (
    "sideslip.units", "sideslip.kernels.activations", "sideslip.kernels.dense",
    "sideslip.kernels.exact",
    "sideslip.kernels.gru", "sideslip.vehicle.tire_params", "sideslip.vehicle.tires",
    "sideslip.vehicle.dynamics", "sideslip.vehicle.steady_state",
    "sideslip.signals.monitor", "sideslip.signals.redundancy",
    "sideslip.signals.substitute",
    "sideslip.sim.drivers",
    "sideslip.sim.scenarios", "sideslip.sim.integrate", "sideslip.sim.dataset",
    "sideslip.training.mlp_epoch", "sideslip.training.gru_step", "sideslip.observers.kinematic",
    "sideslip.observers.filters.layout", "sideslip.observers.filters.dbm_generated",
    "sideslip.observers.filters.models", "sideslip.observers.filters.kalman",
    "sideslip.observers.uncertainty",
    "sideslip.observers.filters.kernels", "sideslip.observers.learned.kernels",
)
#: File (in each cache folder) holding the SHA-256 of the sources the cache was built from.
STAMP_NAME = "sideslip-kernel-sources.sha256"

_lock = threading.Lock()
_refreshed = False


def kernel_sources() -> list[Path]:
    """The source files of :data:`KERNEL_MODULES`."""
    paths = []
    for name in KERNEL_MODULES:
        file = importlib.import_module(name).__file__
        assert file is not None, name
        paths.append(Path(file).resolve())
    return paths


def cache_folders(source: Path) -> list[Path]:
    """Where numba may keep the cache of the functions in ``source``: the ``__pycache__``
    next to it and, where ``NUMBA_CACHE_DIR`` is set, the folder numba uses for it there
    (``<folder name>_<SHA-1 of the folder path>``, as ``numba.core.caching`` names it)."""
    from numba.core import config

    folders = [source.parent / "__pycache__"]
    user_dir = getattr(config, "CACHE_DIR", "")  # NUMBA_CACHE_DIR, read when numba is imported
    if user_dir:
        parent = os.path.dirname(os.path.abspath(source))
        sub = f"{os.path.basename(parent)}_{hashlib.sha1(parent.encode()).hexdigest()}"
        folders.append(Path(user_dir) / sub)
    return folders


def drop_stale_cache(sources: Sequence[Path]) -> list[Path]:
    """Remove numba's cache files (``.nbi``, ``.nbc``) of the functions in ``sources`` from
    every cache folder whose stamp (:data:`STAMP_NAME`) is not the SHA-256 of ``sources``, and
    stamp the folder; returns the files removed. A folder that cannot be written is left alone
    (numba then caches elsewhere or compiles in memory)."""
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in sources if p.is_file())).hexdigest()
    stems: dict[Path, set[str]] = {}
    for p in sources:
        for folder in cache_folders(p):
            stems.setdefault(folder, set()).add(p.stem)
    removed: list[Path] = []
    for folder, names in stems.items():
        stamp = folder / STAMP_NAME
        try:
            if stamp.is_file() and stamp.read_text() == digest:
                continue
            folder.mkdir(parents=True, exist_ok=True)
            for f in sorted(folder.iterdir()):
                if f.suffix in (".nbi", ".nbc") and f.name.split(".")[0] in names:
                    f.unlink()
                    removed.append(f)
            stamp.write_text(digest)
        except OSError:
            continue
    return removed


def refresh_kernel_cache() -> list[Path]:
    """:func:`drop_stale_cache` of :func:`kernel_sources`, once per process (later calls
    return ``[]``); see the module docstring for why and when."""
    global _refreshed
    with _lock:
        if _refreshed:
            return []
        _refreshed = True
        return drop_stale_cache(kernel_sources())


__all__ = ["KERNEL_MODULES", "STAMP_NAME", "cache_folders", "drop_stale_cache", "kernel_sources",
           "refresh_kernel_cache"]
