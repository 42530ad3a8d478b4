"""Where a step's units of work run: in this process, on a local Dask cluster, or on an
existing Dask scheduler's workers (`--workers N`, `--scheduler tcp://HOST:PORT`).

A *unit* is a top-level function of one picklable argument (paths, frozen dataclasses,
small arrays) that writes only its own outputs, atomically: running it twice, or on
another machine that sees the same input, workspace and output folders (a shared file
system), gives the same result. What travels between machines is the argument and the
small value the function returns, never the data: that stays on the shared file system.

`Executor.map(function, units)` runs every unit and returns one `Outcome` per unit, in
the units' order: the function's value, or its failure (the error, the unit's key and
the worker it ran on). A failing unit never stops the others. On a cluster, a unit whose
worker is lost (killed, out of memory) is run again on another worker by Dask's
scheduler (up to `distributed.scheduler.allowed-failures` times).

Dask (`pip install ".[cluster]"`) is imported only when a cluster is asked for; rdc runs
without it in this process, the default. The executors are opened once per run
(`executor_for`) and closed at its end (`close_executors`).
"""

from __future__ import annotations

import logging
import os
import resource
import socket
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from tqdm import tqdm

from rdc.errors import RdcError
from rdc.memory import configure_memory

logger = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")

CONNECT_TIMEOUT_S = 30
"""How long to wait for `--scheduler` to answer."""
INSTALL_FIX = 'install the cluster extra: pip install ".[cluster]" (dask[distributed])'


@dataclass(frozen=True)
class Outcome(Generic[R]):
    """What running one unit gave."""

    key: str
    """The unit's name (a video `<WxH>/<stem>`, a video's frames `<stem> frames 0-24`)."""
    value: R | None = None
    error: str | None = None
    """None when the unit succeeded, else what went wrong."""
    worker: str = ""
    """Where it ran: `this process (host, pid N)` or the Dask worker's address."""
    started: float = 0.0
    seconds: float = 0.0
    max_rss_mb: float = 0.0
    """Peak resident memory of the process that ran it, when it finished (MiB)."""

    @property
    def ok(self) -> bool:
        return self.error is None

    def describe_failure(self) -> str:
        return f"{self.key} failed on {self.worker or 'an unknown worker'}: {self.error}"


def worker_name() -> str:
    """The Dask worker this runs on (address, name, host, pid), or this process."""
    host, pid = socket.gethostname(), os.getpid()
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return f"this process ({host}, pid {pid})"
    name = f" {worker.name}" if worker.name is not None else ""
    return f"worker{name} {worker.address} ({host}, pid {pid})"


def _max_rss_mb() -> float:
    """Peak resident memory of this process, MiB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run_unit(function: Callable[[T], R], key: str, argument: T) -> Outcome[R]:
    """Run one unit where this is called (a worker or this process): its failure is an
    `Outcome`, not an exception, so that it names the unit and the worker."""
    configure_memory()
    started = time.time()
    try:
        value = function(argument)
    except Exception as error:
        logger.debug("unit %s failed:\n%s", key, traceback.format_exc())
        return Outcome(
            key,
            error=str(error) or type(error).__name__,
            worker=worker_name(),
            started=started,
            seconds=time.time() - started,
            max_rss_mb=_max_rss_mb(),
        )
    return Outcome(
        key,
        value=value,
        worker=worker_name(),
        started=started,
        seconds=time.time() - started,
        max_rss_mb=_max_rss_mb(),
    )


class Executor:
    """Runs units of work (see the module docstring)."""

    description = "this process"
    distributed = False
    """True when units run in other processes (then a unit runs its frames one at a time:
    the parallelism is the cluster's)."""

    def map(
        self,
        function: Callable[[T], R],
        units: Sequence[tuple[str, T]],
        *,
        desc: str,
        unit: str = "unit",
    ) -> list[Outcome[R]]:
        """Every `(key, argument)` of `units` run through `function`; their outcomes in the
        units' order. Progress is shown as a bar, and each failure is logged as it comes."""
        outcomes = []
        for key, argument in tqdm(units, desc=desc, unit=unit):
            outcome = run_unit(function, key, argument)
            _log(outcome)
            outcomes.append(outcome)
        return outcomes

    def close(self) -> None:
        """Stop what the executor started (nothing, in this process)."""


def _log(outcome: Outcome[Any]) -> None:
    if outcome.ok:
        logger.info(
            "%s done on %s in %.1f s (process peak %.0f MiB)",
            outcome.key,
            outcome.worker,
            outcome.seconds,
            outcome.max_rss_mb,
        )
    else:
        logger.error("%s", outcome.describe_failure())


class DaskExecutor(Executor):
    """Units as Dask tasks of a `distributed.Client` (a local cluster's or a scheduler's)."""

    distributed = True

    def __init__(self, client: Any, description: str, cluster: Any = None):
        self.client = client
        self.description = description
        self._cluster = cluster

    def map(
        self,
        function: Callable[[T], R],
        units: Sequence[tuple[str, T]],
        *,
        desc: str,
        unit: str = "unit",
    ) -> list[Outcome[R]]:
        from distributed import as_completed

        token = f"{time.time_ns():x}"
        futures = {}
        for index, (key, argument) in enumerate(units):
            task_key = f"rdc-{function.__name__}-{index}-{token}"
            future = self.client.submit(run_unit, function, key, argument, key=task_key, pure=False)
            futures[future] = (index, key)
        outcomes: list[Outcome[R] | None] = [None] * len(units)
        with tqdm(total=len(units), desc=f"{desc} ({self.description})", unit=unit) as bar:
            for future in as_completed(list(futures)):
                index, key = futures[future]
                try:
                    outcome = future.result()
                except Exception as error:  # the task itself was lost (KilledWorker, ...)
                    outcome = Outcome(key, error=f"{type(error).__name__}: {error}", worker="")
                _log(outcome)
                outcomes[index] = outcome
                bar.update()
        return [o for o in outcomes if o is not None]

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def _distributed() -> Any:
    try:
        import distributed
    except ImportError as error:
        raise RdcError(
            "--workers and --scheduler run on Dask, which is not installed", fix=INSTALL_FIX
        ) from error
    return distributed


def check_available(workers: int | None, scheduler: str | None) -> None:
    """Before any work: a clear error when a cluster is asked for without Dask."""
    if workers is not None or scheduler is not None:
        _distributed()


def open_executor(workers: int | None = None, scheduler: str | None = None) -> Executor:
    """A new executor: `scheduler` (an address), else a local cluster of `workers` worker
    processes, else this process."""
    if scheduler is not None and workers is not None:
        raise RdcError("--workers and --scheduler both given", fix="give one of them")
    if scheduler is None and workers is None:
        return Executor()
    distributed = _distributed()
    if scheduler is not None:
        try:
            client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except OSError as error:
            raise RdcError(
                f"no Dask scheduler answers at {scheduler}: {error}",
                fix="start one (dask scheduler) and its workers (dask worker ADDRESS), "
                "or run without --scheduler",
            ) from error
        n = len(client.scheduler_info().get("workers", {}))
        logger.info("Dask scheduler %s: %d workers", scheduler, n)
        return DaskExecutor(client, f"scheduler {scheduler}")
    assert workers is not None
    cluster = distributed.LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
    )
    logger.info("local Dask cluster of %d workers: %s", workers, cluster.scheduler_address)
    return DaskExecutor(distributed.Client(cluster), f"{workers} local workers", cluster)


_OPEN: dict[tuple[int | None, str | None], Executor] = {}


def executor_for(workers: int | None = None, scheduler: str | None = None) -> Executor:
    """The run's executor for these options, opened on first use and kept until
    `close_executors` (a local cluster is started once per run, not once per step)."""
    key = (workers, scheduler)
    if key not in _OPEN:
        _OPEN[key] = open_executor(workers, scheduler)
    return _OPEN[key]


def close_executors() -> None:
    """Stop every executor `executor_for` opened (a local cluster's processes)."""
    while _OPEN:
        _, executor = _OPEN.popitem()
        try:
            executor.close()
        except Exception as error:  # pragma: no cover - closing must not hide a result
            logger.warning("closing %s: %s", executor.description, error)


def unit_threads(executor: Executor) -> int:
    """Threads a unit may use: every CPU in this process, a share of this machine's
    with a local cluster, one on a scheduler's workers."""
    cpus = os.cpu_count() or 1
    if not executor.distributed:
        return cpus
    if isinstance(executor, DaskExecutor) and executor._cluster is not None:
        workers = len(executor._cluster.workers) or 1
        return max(1, cpus // workers)
    return 1
