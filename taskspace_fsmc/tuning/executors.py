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

A worker that stops answering (stopped with SIGSTOP, hung in native code) is timed out: when
no result arrives for ``timeout_s`` seconds, :class:`ProcessExecutor` kills the pool's
processes and re-runs the missing items on a new pool (counted as a restart), and
:class:`DaskExecutor` restarts the workers that hold the late tasks and resubmits them; past
the retries, :class:`~taskspace_fsmc.errors.WorkerTimeoutError`.

Workers end with their parent: each one watches the process that started it
(:func:`taskspace_fsmc.lifecycle.watch_parent`) and exits when it is gone, so killing the
tuner, even with kill -9, leaves no worker behind.

An exception raised by ``fn`` itself is not retried: it propagates (the tuner's job function
turns a failing rollout into a penalised evaluation before it gets here).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging
import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Iterable
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from taskspace_fsmc.errors import (
    DaskConnectionError,
    InvalidParameterError,
    WorkerLostError,
    WorkerTimeoutError,
)

#: default bound on pool restarts / resubmissions in one map call
MAX_RETRIES = 3
#: default time (s) without any result after which the workers count as unresponsive; a
#: rollout takes milliseconds to seconds, so this is generous
WORKER_TIMEOUT_S = 300.0
#: how long a Dask client waits for its scheduler (s)
DASK_CONNECT_TIMEOUT_S = 10.0


class SerialExecutor:
    """Runs everything in this process."""

    workers = 1
    description = "this process"

    def map(self, fn: Callable, items: Iterable) -> list:
        return [fn(item) for item in items]

    def close(self) -> None:
        pass

    def terminate(self) -> None:
        pass


def _ignore_sigint() -> None:
    """In a pool worker: Ctrl-C in a terminal reaches the whole process group; only the
    tuning process should stop (it saves its checkpoint and shuts the pool down)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _init_worker(parent_pid: int, kernel_signal: bool) -> None:
    """A pool worker: no Ctrl-C, no inherited folder lock, and it ends with its parent."""
    from taskspace_fsmc import lifecycle, outdir

    _ignore_sigint()
    outdir.close_inherited()
    lifecycle.watch_parent(parent_pid, kernel_signal)


def _timeout(value: float | None) -> float | None:
    if value is None:
        return None
    from taskspace_fsmc.validation import positive

    return positive("timeout_s", value)


class ProcessExecutor:
    """A pool of local worker processes (fork on Linux, so models load once per worker).

    A worker that dies (killed, out of memory) breaks the pool; ``map`` then starts a new
    pool and re-runs the items that have no result yet, up to ``max_restarts`` times per call.
    So does a pool from which no result came for ``timeout_s`` seconds (None: wait forever).
    ``restarts`` counts the pools replaced so far, ``timeouts`` those replaced for silence.
    """

    def __init__(self, workers: int, max_restarts: int = MAX_RETRIES,
                 timeout_s: float | None = WORKER_TIMEOUT_S):
        if int(workers) != workers or workers < 1:
            raise InvalidParameterError(f"workers must be an integer >= 1, got {workers}")
        if int(max_restarts) != max_restarts or max_restarts < 0:
            raise InvalidParameterError(
                f"max_restarts must be an integer >= 0, got {max_restarts}")
        self.workers = int(workers)
        self.max_restarts = int(max_restarts)
        self.timeout_s = _timeout(timeout_s)
        self.restarts = 0
        self.timeouts = 0
        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        self._context = multiprocessing.get_context(method)
        self.pool = self._new_pool()
        self.description = f"{self.workers} local worker processes"

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        # workers forked by the main thread may have the kernel signal them when it ends
        kernel_signal = threading.current_thread() is threading.main_thread()
        return cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=self._context,
                                      initializer=_init_worker,
                                      initargs=(os.getpid(), kernel_signal))

    def _collect(self, futures: list, results: dict) -> tuple[bool, bool]:
        """Wait for ``futures`` into ``results``: (the pool broke, it stopped answering)."""
        pending = {f: i for i, f in futures}
        broken = False
        while pending:
            done, _ = cf.wait(pending, timeout=self.timeout_s,
                              return_when=cf.FIRST_COMPLETED)
            if not done:  # nothing for timeout_s seconds: the workers stopped answering
                return broken, True
            for future in done:
                i = pending.pop(future)
                try:
                    results[i] = future.result()
                except BrokenProcessPool:
                    broken = True
        return broken, False

    def _kill_pool(self) -> None:
        """Kill the pool's processes (a stopped process ignores anything gentler)."""
        for process in list(getattr(self.pool, "_processes", {}).values()):
            try:
                process.kill()
            except (OSError, AttributeError):
                pass
        manager = getattr(self.pool, "_executor_manager_thread", None)
        self.pool.shutdown(wait=False, cancel_futures=True)
        # Let the pool's manager thread see the dead workers and close its wake-up pipe:
        # if the interpreter exits first, concurrent.futures' exit hook writes to that pipe
        # as it closes and prints "OSError: Bad file descriptor" (CPython 3.11).
        if manager is not None and manager is not threading.current_thread():
            manager.join(timeout=10.0)

    def map(self, fn: Callable, items: Iterable) -> list:
        items = list(items)
        results: dict[int, Any] = {}
        silent = False
        for attempt in range(self.max_restarts + 1):
            if attempt:  # the last pool broke or hung: replace it and re-run what is missing
                self._kill_pool() if silent else self.pool.shutdown(wait=False,
                                                                     cancel_futures=True)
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
            more_broken, silent = self._collect(futures, results)
            if silent:
                self.timeouts += 1
            if not (broken or more_broken or silent):
                return [results[i] for i in range(len(items))]
        if silent:
            raise WorkerTimeoutError(
                f"no worker process answered for {self.timeout_s:g} s in each of "
                f"{self.max_restarts + 1} attempts at a batch of {len(items)} items "
                f"({len(items) - len(results)} still without a result); a worker may be "
                f"stopped (SIGSTOP) or hung. Allowed: up to max_restarts={self.max_restarts} "
                f"new pools per batch; raise timeout_s if a rollout really takes that long")
        raise WorkerLostError(
            f"a worker process died in each of {self.max_restarts + 1} attempts at a batch of "
            f"{len(items)} items ({len(items) - len(results)} still without a result); a "
            f"worker may be running out of memory or be killed from outside. Allowed: up to "
            f"max_restarts={self.max_restarts} new pools per batch")

    def close(self) -> None:
        self.pool.shutdown(cancel_futures=True)

    def terminate(self) -> None:
        """End at once (an interrupted run): kill the workers instead of letting them finish."""
        self._kill_pool()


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
                 max_retries: int = MAX_RETRIES, timeout_s: float | None = WORKER_TIMEOUT_S):
        if int(max_retries) != max_retries or max_retries < 0:
            raise InvalidParameterError(f"max_retries must be an integer >= 0, got {max_retries}")
        self.max_retries = int(max_retries)
        self.timeout_s = _timeout(timeout_s)
        self.retries = 0
        self.timeouts = 0
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError as exc:  # an optional dependency
            raise InvalidParameterError(
                "Dask is not installed; pip install 'taskspace-fsmc[distributed]' "
                "(dask[distributed]) to use a Dask cluster") from exc
        self.cluster = None
        if address is None:
            # the workers inherit an ignored SIGINT (kept through exec), so that Ctrl-C in a
            # terminal, which reaches the whole process group, stops only the tuner
            with _sigint_ignored():
                self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                            processes=True, host="127.0.0.1",
                                            dashboard_address="127.0.0.1:0",
                                            security=security,
                                            # a closing cluster's workers warn about the
                                            # tasks it cancels: not the user's business
                                            silence_logs=logging.ERROR)
            self.client = Client(self.cluster, security=security)
            # the local workers are this process's children: they end when it does
            self.client.register_plugin(_watch_parent_plugin(), name="watch-parent")
            self.description = f"local Dask cluster, {workers} workers on 127.0.0.1"
        else:
            if not address.startswith(("tcp://", "tls://", "inproc://")):
                raise InvalidParameterError(
                    f"Dask scheduler address must look like tcp://HOST:PORT or tls://HOST:PORT, "
                    f"got {address!r}")
            try:
                self.client = Client(address, security=security,
                                     timeout=f"{DASK_CONNECT_TIMEOUT_S:g}s")
            except (OSError, TimeoutError) as exc:
                raise DaskConnectionError(
                    f"cannot reach the Dask scheduler at {address} within "
                    f"{DASK_CONNECT_TIMEOUT_S:g} s ({type(exc).__name__}: "
                    f"{str(exc).splitlines()[0] if str(exc) else 'no answer'}); check the "
                    f"address and that the scheduler runs") from None
            self.description = f"Dask scheduler {address}"
        self.workers = max(len(self.client.scheduler_info().get("workers", {})), 1)

    def _restart_silent(self, futures: list) -> None:
        """Restart the workers that hold the given unfinished tasks (their nannies kill them)."""
        keys = {f.key for f in futures}
        stuck = [w for w, held in self.client.processing().items() if keys & set(held)]
        if stuck:
            try:
                self.client.restart_workers(stuck, timeout=30)
            except Exception:  # noqa: BLE001 - a worker that cannot be restarted is lost anyway
                pass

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
            try:
                wait(futures, timeout=self.timeout_s)
                silent = False
            except TimeoutError:  # a worker stopped answering: restart it, resubmit
                silent = True
                self.timeouts += 1
                self._restart_silent([f for f in futures if f.status == "pending"])
            lost = []
            done = [(i, f) for i, f in zip(pending, futures, strict=True)
                    if f.status == "finished"]
            for i, f in zip(pending, futures, strict=True):
                if f.status == "error":
                    if not isinstance(f.exception(), KilledWorker):
                        f.result()  # fn's own exception: raise it
                    lost.append(i)
                elif f.status != "finished":  # cancelled or late: its worker was lost
                    lost.append(i)
                    if silent:
                        f.cancel()
            if done:
                values = self.client.gather([f for _, f in done])
                results.update((i, v) for (i, _), v in zip(done, values, strict=True))
            if not lost:
                return [results[i] for i in range(len(items))]
            pending = lost
        if silent:
            raise WorkerTimeoutError(
                f"{len(pending)} of {len(items)} items got no answer from their Dask worker "
                f"within {self.timeout_s:g} s in each of {self.max_retries + 1} submissions; "
                f"a worker may be stopped or hung. Allowed: up to max_retries="
                f"{self.max_retries} resubmissions per batch")
        raise WorkerLostError(
            f"{len(pending)} of {len(items)} items lost their Dask worker in each of "
            f"{self.max_retries + 1} submissions (the scheduler gives up on a task after "
            f"distributed.scheduler.allowed-failures worker deaths); check the workers' memory "
            f"and logs. Allowed: up to max_retries={self.max_retries} resubmissions per batch")

    def close(self) -> None:
        # an interrupted run closes a cluster whose workers may be mid-task: their shutdown
        # chatter is not the user's business
        for name in ("distributed", "tornado"):
            logging.getLogger(name).setLevel(logging.CRITICAL)
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        for name in ("distributed", "tornado"):
            logging.getLogger(name).setLevel(logging.WARNING)

    def terminate(self) -> None:
        self.close()


@contextlib.contextmanager
def _sigint_ignored():
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, saved)


def _watch_parent_plugin():
    """A Dask worker plugin: the worker process ends when the process that started it does
    (a local cluster's nannies run in the tuning process, whose children the workers are).

    Built on first use: Dask is an optional dependency, and Dask accepts only subclasses of
    its plugin classes."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class WatchParent(WorkerPlugin):
        def setup(self, worker) -> None:  # noqa: ARG002 - the plugin interface
            from taskspace_fsmc import lifecycle

            with contextlib.suppress(ValueError):  # only the main thread may set handlers
                signal.signal(signal.SIGINT, signal.SIG_IGN)
            lifecycle.watch_parent(os.getppid())

    return WatchParent()


def make_executor(workers: int = 1, dask_scheduler: str | None = None,
                  local_dask: bool = False, security: Any = None,
                  timeout_s: float | None = WORKER_TIMEOUT_S):
    """The executor the command line asks for."""
    if dask_scheduler is not None or local_dask:
        return DaskExecutor(dask_scheduler, workers=max(workers, 1), security=security,
                            timeout_s=timeout_s)
    if workers == 1:
        return SerialExecutor()
    return ProcessExecutor(workers, timeout_s=timeout_s)
