"""``sideslip estimate`` over a fleet: one estimate file per drive, on Dask or in-process.

A *drive* is one log the readers read as a unit: a file, or a folder of one-signal text files.
Each drive is read, estimated, written and dropped by one worker
(:func:`estimate_drive`), so memory holds one drive per worker whatever the fleet's size.
Its file ``DIR/<drive>.parquet`` (the format of :mod:`sideslip.io.estimates`) is written under
a temporary name in ``DIR`` and renamed (``os.replace``) when complete: an interrupted run
leaves only complete files, and a rerun skips the drives whose file exists (``resume``).
``DIR/summary.json`` records each drive's status (``done``, ``skipped``, ``failed``), its
samples and, for a failure, the reason.

The drives are spread by ``dask.distributed`` (the ``fleet`` extra): ``workers`` = N starts
a local cluster of N single-threaded processes, ``scheduler`` connects to a running one
(``dask scheduler`` / ``dask worker``); with neither, they run one after the other in this
process.
"""

from __future__ import annotations

import functools
import glob
import json
import os
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

from ..errors import ConfigError
from ..files import atomic_path
from ..observers import Observer, load_observer
from .common import Log, quiet
from .distributed import Engine, check_cluster, failure_reason, progress
from .scoring import check_estimate_source, estimate

#: The summary file in the output folder.
SUMMARY_NAME = "summary.json"
#: The suffix of a drive's file while it is being written (never counted as done).
PARTIAL_SUFFIX = ".partial.parquet"

Status = Literal["done", "skipped", "failed"]


@dataclass(frozen=True)
class DriveResult:
    """What happened to one drive (a line of ``summary.json``)."""

    drive: str
    source: str
    status: Status
    output: str | None
    n_samples: int | None
    n_recordings: int | None = None
    n_flagged_invalid: int | None = None
    reason: str | None = None


@dataclass(frozen=True)
class FleetEstimated:
    """What ``sideslip estimate --out DIR/`` did, drive by drive."""

    out_dir: Path
    summary_path: Path
    drives: tuple[DriveResult, ...]

    def count(self, status: Status) -> int:
        """The number of drives with ``status``."""
        return sum(d.status == status for d in self.drives)

    @property
    def n_samples(self) -> int:
        """Samples in the output files, written now or before (skipped)."""
        return sum(d.n_samples or 0 for d in self.drives)


def is_fleet_output(out_path: str | Path, n_inputs: int) -> bool:
    """Whether ``--out`` names a folder of per-drive files: it ends with a path separator,
    is a folder already, or several inputs are given (ConfigError where several inputs are
    given with a file name)."""
    s = str(out_path)
    if s.endswith(("/", os.sep)) or Path(s).is_dir():
        return True
    if n_inputs > 1 and Path(s).suffix.lower() in (".parquet", ".csv"):
        raise ConfigError(f"several logs write one file per drive into a folder: give --out "
                          f"DIR/ instead of {s}")
    return n_inputs > 1


def drive_paths(inputs: Sequence[str | Path]) -> list[Path]:
    """The drives of ``inputs``: a file is one drive; a folder of one-signal text files is one
    drive; another folder gives each log file in it and each such subfolder (what
    :func:`sideslip.io.read` reads of it); a glob pattern gives the drives of its matches.
    ReaderError where an input is missing or a pattern matches nothing."""
    from ..errors import ReaderError
    from ..io import log_paths
    from ..io.stanford import is_stanford_dir

    found: list[Path] = []
    for item in inputs:
        p = Path(item)
        if not p.exists() and glob.has_magic(str(item)):
            matches = sorted(glob.glob(str(item)))
            if not matches:
                raise ReaderError(f"{item}: the pattern matches no file or folder")
            found.extend(drive_paths(matches))
        elif not p.exists():
            raise ReaderError(f"{p}: no such file or folder")
        elif p.is_dir() and not is_stanford_dir(p):
            found.extend(log_paths(p))
        else:
            found.append(p)
    return found


def output_name(drive: Path) -> str:
    """The estimate file of ``drive``: its name without suffix, ``.parquet``."""
    return f"{drive.stem if drive.is_file() else drive.name}.parquet"


@functools.lru_cache(maxsize=4)
def _artifact(path: str, mtime_ns: int, size: int) -> Observer:
    return load_observer(path)


def load_model(path: str | Path) -> Observer:
    """The trained observer of the artifact ``path``, read once per process (again where the
    file changed)."""
    st = os.stat(path)
    return _artifact(str(Path(path).resolve()), st.st_mtime_ns, st.st_size)


def estimate_drive(source: str, out_path: str, *, model: str | None = None,
                   observer_name: str | None = None, vehicle: str | None = None,
                   mapping: str | None = None) -> DriveResult:
    """The work unit: read the drive ``source``, estimate it and write ``out_path``
    atomically (a temporary file beside it, then renamed); a drive that fails to read or
    estimate gives a ``failed`` result with the reason, and no file."""
    out = Path(out_path)
    drive = out.name.removesuffix(".parquet")
    for stale in out.parent.glob(f".{glob.escape(drive)}.{'[0-9a-f]' * 32}{PARTIAL_SUFFIX}"):
        # left by a killed run
        stale.unlink(missing_ok=True)
    try:
        with atomic_path(out, stem=drive, suffix=PARTIAL_SUFFIX, fsync=True) as tmp:
            done = estimate(source, out_path=tmp, model=model, observer_name=observer_name,
                            vehicle=vehicle, mapping=mapping, load=load_model)
    except Exception as e:  # any failure of one drive is reported, the others go on
        return DriveResult(drive, source, "failed", None, None, reason=failure_reason(e))
    return DriveResult(drive, source, "done", str(out), done.n_samples, done.n_recordings,
                       done.n_flagged_invalid)


def _skipped(drive: str, source: Path, out: Path) -> DriveResult | None:
    """The drive's result where its file exists and is readable Parquet, else None."""
    import pyarrow.parquet as pq

    try:
        n_rows = pq.read_metadata(out).num_rows
    except (OSError, ValueError):  # not a file this command wrote: estimate the drive again
        return None
    return DriveResult(drive, str(source), "skipped", str(out), n_rows,
                       reason="its file exists (--overwrite redoes it)")


def _run(jobs: list[tuple[str, str]], kw: dict[str, Any], workers: int | None,
         scheduler: str | None) -> Iterator[DriveResult]:
    """The results of :func:`estimate_drive` on ``jobs`` (source, output), as they finish."""
    with Engine(workers, scheduler) as engine:
        for i, r in engine.map(estimate_drive, jobs, kw):
            if isinstance(r, BaseException):  # the worker died (memory, killed): it failed
                source, out = jobs[i]
                r = DriveResult(Path(out).name.removesuffix(".parquet"), source, "failed",
                                None, None, reason=failure_reason(r))
            yield r


def estimate_fleet(inputs: Sequence[str | Path], *, out_dir: str | Path,
                   model: str | None = None, observer_name: str | None = None,
                   vehicle: str | None = None, mapping: str | None = None,
                   resume: bool = True, workers: int | None = None,
                   scheduler: str | None = None, log: Log = quiet) -> FleetEstimated:
    """Estimate every drive of ``inputs`` (:func:`drive_paths`) into ``out_dir``, one file per
    drive (:func:`estimate_drive`), skipping those whose file exists where ``resume``; log a
    line per drive (with the drives and samples so far) and write ``summary.json``."""
    check_estimate_source(model, observer_name)
    check_cluster(workers, scheduler)
    drives = [d.resolve() for d in drive_paths(inputs)]
    if not drives:
        raise ConfigError(f"{', '.join(map(str, inputs))}: no drive to estimate")
    names = [output_name(d) for d in drives]
    clash = sorted({n for n in names if names.count(n) > 1})
    if clash:
        raise ConfigError(f"several drives would write {', '.join(clash[:5])}: their names "
                          "must differ; run them into separate --out folders")
    kw = {"model": None if model is None else str(Path(model).resolve()),
          "observer_name": observer_name, "vehicle": vehicle,
          "mapping": None if mapping is None else str(Path(mapping).resolve())}
    if model is not None:
        load_model(model)  # a broken artifact fails here, once, not on every drive
    folder = Path(out_dir).resolve()
    summary = folder / SUMMARY_NAME
    if resume and summary.is_file():
        before = json.loads(summary.read_text()).get("run")
        if before is not None and before != kw:
            raise ConfigError(f"{folder} holds the estimates of another run ({before}): "
                              "resuming would mix them; use --overwrite or another --out folder")
    folder.mkdir(parents=True, exist_ok=True)
    results: list[DriveResult] = []
    jobs: list[tuple[str, str]] = []
    for d, name in zip(drives, names, strict=True):
        out = folder / name
        done = _skipped(name.removesuffix(".parquet"), d, out) if resume else None
        if done is not None:
            results.append(done)
        else:
            jobs.append((str(d), str(out)))
    samples = sum(r.n_samples or 0 for r in results)
    if results:
        log(f"{len(results)} of {len(drives)} drive(s) done before ({samples} samples): skipped")
    bar = progress(len(jobs), "estimate")
    for r in _run(jobs, kw, workers, scheduler):
        results.append(r)
        samples += r.n_samples or 0
        bar.update(1)
        bar.set_postfix(samples=samples)
        what = f"{r.n_samples} samples" if r.status == "done" else f"FAILED: {r.reason}"
        if bar.disable or r.status == "failed":
            log(f"[{len(results)}/{len(drives)} drives, {samples} samples] {r.drive}: {what}")
    bar.close()
    order = {n.removesuffix(".parquet"): i for i, n in enumerate(names)}
    results.sort(key=lambda r: order[r.drive])
    doc = {"out_dir": str(folder), "run": kw,
           "counts": {s: sum(r.status == s for r in results) for s in ("done", "skipped",
                                                                       "failed")},
           "n_samples": samples, "drives": [asdict(r) for r in results]}
    with atomic_path(summary) as tmp:
        tmp.write_text(json.dumps(doc, indent=2))
    return FleetEstimated(folder, summary, tuple(results))
