"""Where a batch of evaluations runs: in this process, local worker processes, or Dask.

Every executor here has ``map(fn, items) -> list`` in the order of ``items``; the tuner draws
all random numbers itself, so the result is the same on any of them.

Lost workers lose no work. ``fn(item)`` must be a pure function of ``item`` (a rollout is), so
an item whose worker died is simply run again and the answer is the one an undisturbed run
gets:

- :class:`ProcessExecutor`: a killed worker breaks a ``concurrent.futures`` pool
  (``BrokenProcessPool``); the executor starts a new pool and re-runs the items whose results
  are missing, at most ``max_restarts`` times per ``map`` call, then raises
  :class:`~taskspace_fsmc.errors.WorkerLostError`.
- :class:`DaskExecutor`: the scheduler itself re-runs the tasks of a lost worker elsewhere,
  until a task has been on ``distributed.scheduler.allowed-failures`` (default 3) workers
  that died; then its future errs with ``KilledWorker``. Such items (and cancelled ones) are
  submitted again, at most ``max_retries`` times per ``map`` call, then
  :class:`~taskspace_fsmc.errors.WorkerLostError`.

An exception raised by ``fn`` itself is not retried: it propagates (the tuner's job function
turns a failing rollout into a penalised evaluation before it gets here).
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import signal
from collections.abc import Callable, Iterable
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from taskspace_fsmc.errors import InvalidParameterError, WorkerLostError

#: default bound on pool restarts / resubmissions in one map call
MAX_RETRIES = 3


class SerialExecutor:
    """Runs everything in this process."""

    workers = 1
    description = "this process"

    def map(self, fn: Callable, items: Iterable) -> list:
        return [fn(item) for item in items]

    def close(self) -> None:
        pass


def _ignore_sigint() -> None:
    """In a pool worker: Ctrl-C in a terminal reaches the whole process group; only the
    tuning process should stop (it saves its checkpoint and shuts the pool down)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class ProcessExecutor:
    """A pool of local worker processes (fork on Linux, so models load once per worker).

    A worker that dies (killed, out of memory) breaks the pool; ``map`` then starts a new
    pool and re-runs the items that have no result yet, up to ``max_restarts`` times per call.
    ``restarts`` counts the pools replaced so far.
    """

    def __init__(self, workers: int, max_restarts: int = MAX_RETRIES):
        if int(workers) != workers or workers < 1:
            raise InvalidParameterError(f"workers must be an integer >= 1, got {workers}")
        if int(max_restarts) != max_restarts or max_restarts < 0:
            raise InvalidParameterError(
                f"max_restarts must be an integer >= 0, got {max_restarts}")
        self.workers = int(workers)
        self.max_restarts = int(max_restarts)
        self.restarts = 0
        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        self._context = multiprocessing.get_context(method)
        self.pool = self._new_pool()
        self.description = f"{self.workers} local worker processes"

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=self._context,
                                      initializer=_ignore_sigint)

    def map(self, fn: Callable, items: Iterable) -> list:
        items = list(items)
        results: dict[int, Any] = {}
        for attempt in range(self.max_restarts + 1):
            if attempt:  # the last pool broke: replace it and re-run what is missing
                self.pool.shutdown(wait=False, cancel_futures=True)
                self.pool = self._new_pool()
                self.restarts += 1
            broken = False
            futures = []
            try:
                for i in range(len(items)):
                    if i not in results:
                        futures.append((i, self.pool.submit(fn, items[i])))
            except BrokenProcessPool:
                broken = True
            for i, future in futures:
                try:
                    results[i] = future.result()
                except BrokenProcessPool:
                    broken = True
            if not broken:
                return [results[i] for i in range(len(items))]
        raise WorkerLostError(
            f"a worker process died in each of {self.max_restarts + 1} attempts at a batch of "
            f"{len(items)} items ({len(items) - len(results)} still without a result); a "
            f"worker may be running out of memory or be killed from outside. Allowed: up to "
            f"max_restarts={self.max_restarts} new pools per batch")

    def close(self) -> None:
        self.pool.shutdown(cancel_futures=True)


class DaskExecutor:
    """A ``dask.distributed`` client: an existing scheduler or a local loopback cluster.

    Args:
        address: ``tcp://HOST:PORT`` (or ``tls://``) of a running scheduler; None starts a
            LocalCluster bound to 127.0.0.1 only (scheduler, workers and dashboard), since
            Dask's default dashboard listens on every interface.
        workers: worker processes of the local cluster.
        security: a ``distributed.security.Security`` object (TLS certificates) or None.
        max_retries: resubmissions per ``map`` call of items whose workers died (beyond the
            scheduler's own rescheduling, see the module docstring).
    """

    def __init__(self, address: str | None = None, workers: int = 2, security: Any = None,
                 max_retries: int = MAX_RETRIES):
        if int(max_retries) != max_retries or max_retries < 0:
            raise InvalidParameterError(f"max_retries must be an integer >= 0, got {max_retries}")
        self.max_retries = int(max_retries)
        self.retries = 0
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError as exc:  # an optional dependency
            raise InvalidParameterError(
                "Dask is not installed; pip install 'taskspace-fsmc[distributed]' "
                "(dask[distributed]) to use a Dask cluster") from exc
        self.cluster = None
        if address is None:
            self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                        processes=True, host="127.0.0.1",
                                        dashboard_address="127.0.0.1:0", security=security)
            self.client = Client(self.cluster, security=security)
            self.description = f"local Dask cluster, {workers} workers on 127.0.0.1"
        else:
            if not address.startswith(("tcp://", "tls://", "inproc://")):
                raise InvalidParameterError(
                    f"Dask scheduler address must look like tcp://HOST:PORT or tls://HOST:PORT, "
                    f"got {address!r}")
            self.client = Client(address, security=security, timeout="30s")
            self.description = f"Dask scheduler {address}"
        self.workers = max(len(self.client.scheduler_info().get("workers", {})), 1)

    def map(self, fn: Callable, items: Iterable) -> list:
        from dask.distributed import wait
        from distributed.scheduler import KilledWorker

        items = list(items)
        results: dict[int, Any] = {}
        pending = list(range(len(items)))
        for attempt in range(self.max_retries + 1):
            if attempt:
                self.retries += 1
            # pure=False: equal points in one batch are still evaluated (and counted)
            # separately, and a resubmitted item gets a fresh key
            futures = self.client.map(fn, [items[i] for i in pending], pure=False)
            wait(futures)
            lost = []
            done = [(i, f) for i, f in zip(pending, futures, strict=True)
                    if f.status == "finished"]
            for i, f in zip(pending, futures, strict=True):
                if f.status == "error":
                    if not isinstance(f.exception(), KilledWorker):
                        f.result()  # fn's own exception: raise it
                    lost.append(i)
                elif f.status != "finished":  # cancelled: its worker or data were lost
                    lost.append(i)
            if done:
                values = self.client.gather([f for _, f in done])
                results.update((i, v) for (i, _), v in zip(done, values, strict=True))
            if not lost:
                return [results[i] for i in range(len(items))]
            pending = lost
        raise WorkerLostError(
            f"{len(pending)} of {len(items)} items lost their Dask worker in each of "
            f"{self.max_retries + 1} submissions (the scheduler gives up on a task after "
            f"distributed.scheduler.allowed-failures worker deaths); check the workers' memory "
            f"and logs. Allowed: up to max_retries={self.max_retries} resubmissions per batch")

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def make_executor(workers: int = 1, dask_scheduler: str | None = None,
                  local_dask: bool = False, security: Any = None):
    """The executor the command line asks for."""
    if dask_scheduler is not None or local_dask:
        return DaskExecutor(dask_scheduler, workers=max(workers, 1), security=security)
    if workers == 1:
        return SerialExecutor()
    return ProcessExecutor(workers)
