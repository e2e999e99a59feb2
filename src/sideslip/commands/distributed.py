"""Where the fleet commands run their work units: on Dask (``dask.distributed``) or here.

A *work unit* is a module-level function applied to one job (one drive, mostly) whose result
is small; the fleet commands (:mod:`.fleet`, :mod:`.fleet_evaluate`, :mod:`.fleet_train`)
hand their units to :func:`run_units`:

* neither ``workers`` nor ``scheduler``: one after the other in this process, in order;
* ``workers`` = N: a local Dask cluster of N single-threaded worker processes, started and
  closed here;
* ``scheduler`` = ``tcp://HOST:PORT``: a running cluster (``dask scheduler`` and ``dask
  worker`` started by the user; the paths the jobs name must be the same on its workers).

Results arrive as units finish (in any order with Dask), each with its job's index; a unit
that raised, or whose worker died (memory, killed), yields the exception instead of a result,
so one bad drive never stops the others. The functions must be deterministic: the same jobs give the same
results wherever they run.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from tqdm.auto import tqdm

from ..errors import ConfigError


def check_cluster(workers: int | None, scheduler: str | None) -> None:
    """ConfigError where both or a bad value are given."""
    if workers is not None and scheduler is not None:
        raise ConfigError("give --workers N (a local cluster) or --scheduler ADDRESS (a running "
                          "one), not both")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {workers}")


def run_units(fn: Callable[..., Any], jobs: Sequence[tuple[Any, ...]], *,
              workers: int | None = None, scheduler: str | None = None,
              kwargs: dict[str, Any] | None = None) -> Iterator[tuple[int, Any]]:
    """``(i, fn(*jobs[i], **kwargs))`` for every job, as the units finish; where a unit raised
    or its Dask worker died, ``(i, exception)``."""
    check_cluster(workers, scheduler)
    kw = dict(kwargs or {})
    if workers is None and scheduler is None:
        for i, job in enumerate(jobs):
            try:
                result = fn(*job, **kw)
            except Exception as e:  # reported per job, as on a worker
                result = e
            yield i, result
        return
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise ConfigError("--workers and --scheduler run on Dask: pip install -e '.[fleet]'") \
            from None
    cluster = (LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                            dashboard_address=None) if scheduler is None else None)
    client = Client(cluster if cluster is not None else scheduler)
    try:
        futures = {client.submit(fn, *job, pure=False, **kw): i for i, job in enumerate(jobs)}
        for fut in as_completed(futures):
            i = futures[fut]
            try:
                result = fut.result()
            except Exception as e:  # fn raised there, or the worker died
                result = e
            fut.release()
            yield i, result
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def progress(total: int, desc: str) -> Any:
    """A progress bar on stderr counting ``total`` drives, shown where stderr is a terminal
    (``disable=None``); the caller sets its postfix (samples so far)."""
    return tqdm(total=total, desc=desc, unit="drive", file=sys.stderr, leave=False,
                disable=None)
