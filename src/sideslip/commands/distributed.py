"""Where the fleet commands run their work units: on Dask (``dask.distributed``) or here.

A *work unit* is a module-level function applied to one job (one drive, mostly) whose result
is small; the fleet commands (:mod:`.fleet`, :mod:`.fleet_evaluate`, :mod:`.fleet_train`)
hand their units to an :class:`Engine`:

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
from ..progress import bar_disable


def check_cluster(workers: int | None, scheduler: str | None) -> None:
    """ConfigError where both or a bad value are given."""
    if workers is not None and scheduler is not None:
        raise ConfigError("give --workers N (a local cluster) or --scheduler ADDRESS (a running "
                          "one), not both")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {workers}")


class Engine:
    """The place the work units of one command run (module docstring); a context manager:
    the Dask client (and the local cluster it started) is made at the first :meth:`map`, so
    the passes of a command share one cluster, and closed on exit."""

    def __init__(self, workers: int | None = None, scheduler: str | None = None) -> None:
        check_cluster(workers, scheduler)
        self.workers, self.scheduler = workers, scheduler
        self._client: Any = None
        self._cluster: Any = None

    @property
    def distributed(self) -> bool:
        """Whether the units run on Dask."""
        return self.workers is not None or self.scheduler is not None

    def __enter__(self) -> Engine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the client and the local cluster, where started."""
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        self._client = self._cluster = None

    def _dask(self) -> Any:
        if self._client is None:
            try:
                from dask.distributed import Client, LocalCluster
            except ImportError:
                raise ConfigError("--workers and --scheduler run on Dask: pip install -e "
                                  "'.[fleet]'") from None
            if self.scheduler is None:
                self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1,
                                             processes=True, dashboard_address=None)
            self._client = Client(self._cluster if self._cluster is not None
                                  else self.scheduler)
        return self._client

    def map(self, fn: Callable[..., Any], jobs: Sequence[tuple[Any, ...]],
            kwargs: dict[str, Any] | None = None) -> Iterator[tuple[int, Any]]:
        """``(i, fn(*jobs[i], **kwargs))`` for every job, as the units finish; where a unit
        raised or its Dask worker died, ``(i, exception)``."""
        kw = dict(kwargs or {})
        if not self.distributed:
            for i, job in enumerate(jobs):
                try:
                    result = fn(*job, **kw)
                except Exception as e:  # reported per job, as on a worker
                    result = e
                yield i, result
            return
        from dask.distributed import as_completed

        client = self._dask()
        futures = {client.submit(fn, *job, pure=False, **kw): i for i, job in enumerate(jobs)}
        try:
            for fut in as_completed(futures):
                try:
                    result = fut.result()
                except Exception as e:  # fn raised there, or the worker died
                    result = e
                fut.release()
                yield futures[fut], result
        finally:
            client.cancel(list(futures))  # a caller that stops early leaves no work behind

    def gather(self, fn: Callable[..., Any], jobs: Sequence[tuple[Any, ...]], desc: str,
               kwargs: dict[str, Any] | None = None) -> list[Any]:
        """:meth:`map`'s results in the jobs' order (an exception where a unit failed), with
        a progress bar of the drives."""
        out: list[Any] = [None] * len(jobs)
        bar = progress(len(jobs), desc)
        for i, r in self.map(fn, jobs, kwargs):
            out[i] = r
            bar.update(1)
        bar.close()
        return out


def failure_reason(error: BaseException) -> str:
    """How a failed work unit is reported: the exception's type and message."""
    return f"{type(error).__name__}: {error}"


def progress(total: int, desc: str) -> Any:
    """A progress bar on stderr counting ``total`` drives, shown where stderr is a terminal
    (``disable=None``); the caller sets its postfix (samples so far)."""
    return tqdm(total=total, desc=desc, unit="drive", file=sys.stderr, leave=False,
                disable=bar_disable())
