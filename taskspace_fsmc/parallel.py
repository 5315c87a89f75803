"""Where a batch of evaluations runs: in this process, local worker processes, or Dask.

Every executor here has ``map(fn, items) -> list`` in the order of ``items``; the tuner draws
all random numbers itself, so the result is the same on any of them.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
from collections.abc import Callable, Iterable
from typing import Any

from taskspace_fsmc.errors import InvalidParameterError


class SerialExecutor:
    """Runs everything in this process."""

    workers = 1
    description = "this process"

    def map(self, fn: Callable, items: Iterable) -> list:
        return [fn(item) for item in items]

    def close(self) -> None:
        pass


class ProcessExecutor:
    """A pool of local worker processes (fork on Linux, so models load once per worker)."""

    def __init__(self, workers: int):
        if int(workers) != workers or workers < 1:
            raise InvalidParameterError(f"workers must be an integer >= 1, got {workers}")
        self.workers = int(workers)
        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        self.pool = cf.ProcessPoolExecutor(max_workers=self.workers,
                                           mp_context=multiprocessing.get_context(method))
        self.description = f"{self.workers} local worker processes"

    def map(self, fn: Callable, items: Iterable) -> list:
        return list(self.pool.map(fn, items))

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
    """

    def __init__(self, address: str | None = None, workers: int = 2, security: Any = None):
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
        items = list(items)
        # pure=False: equal points in one batch are still evaluated (and counted) separately
        futures = self.client.map(fn, items, pure=False)
        return self.client.gather(futures)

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
