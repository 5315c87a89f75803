"""A run's figures drawn by a process forked before the run, so matplotlib loads meanwhile.

Importing matplotlib and the figure module costs a command about as much as a 60 s run of
the paper's arm on the compiled kernel (0.6-1.3 s on this project's machines), and on a
machine with two or more cores the second core is idle while the command builds the models
and runs. So ``simulate`` starts a :class:`FigureWorker` first: a forked process that imports
the figure module at once, then waits. When the run is done the command sends it the
result through a pipe (pickled: about 0.1 s for a 60 s run of a 7-joint arm) and writes its
own outputs while the worker draws, with a process of its own beside it
(:func:`~taskspace_fsmc.viz.figures.write_run_figures`'s parallel drawing).

Whatever goes wrong in the worker, the figures are still drawn: where it cannot be forked
(one core, no ``fork``), dies, or reports a failure, the command draws them itself, and a
real error in the drawing is then raised there, with its traceback. The worker ignores
Ctrl-C: the command is interrupted, and closing the pipe ends the worker.

This module imports neither matplotlib nor the figure module; only the worker does.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path
from typing import Any

#: seconds the worker may take to leave once told to (it is then terminated)
_LEAVE_S = 2.0


def _serve(conn, parents_end) -> None:
    """The worker: import the figure module, then draw the one job it is sent (None: none)."""
    parents_end.close()  # else this process's own copy keeps the pipe open: no EOF on exit
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the command handles Ctrl-C, then closes
    from taskspace_fsmc.viz import figures

    try:
        job = conn.recv()
    except (EOFError, OSError):  # the command ended (or failed) before its run was done
        return
    if job is None:
        return
    try:
        paths = figures.write_run_figures(**job)
    except BaseException as exc:  # reported, and the command draws them itself
        conn.send(("failed", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("done", {key: str(path) for key, path in paths.items()}))


class FigureWorker:
    """Draws one run's figures in a process forked early (see the module text).

    Use it as a context manager around the run, so the worker always ends::

        with FigureWorker.start() as worker:
            result = ...                      # the run, while the worker imports matplotlib
            worker.write_run_figures(result, name, out_dir, settle, alongside=other_output)
    """

    def __init__(self, process=None, conn=None):
        self._process = process
        self._conn = conn
        #: why the figures were drawn in this process, if they were (None: by the worker)
        self.fallback_reason: str | None = None

    @classmethod
    def start(cls) -> FigureWorker:
        """A started worker; one that draws in this process where forking would not help
        (one core) or is not available."""
        import multiprocessing as mp

        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
        if cores < 2 or "fork" not in mp.get_all_start_methods():
            worker = cls()
            worker.fallback_reason = "one core or no fork: drawn in this process"
            return worker
        context = mp.get_context("fork")
        here, there = context.Pipe()
        # not a daemon: the worker forks a drawing process of its own, which daemons may not
        process = context.Process(target=_serve, args=(there, here), name="figure-worker")
        process.start()
        there.close()
        return cls(process, here)

    def __enter__(self) -> FigureWorker:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def write_run_figures(self, result, name: str, out_dir: str | Path, settle: float,
                          model=None, trace=None, alongside=None) -> dict[str, Path]:
        """:func:`taskspace_fsmc.viz.figures.write_run_figures` of the run, drawn by the
        worker while ``alongside()`` (the command's other output) runs here; drawn here if
        the worker cannot. Returns {key: path}."""
        job: dict[str, Any] = dict(result=result, name=name, out_dir=str(out_dir),
                                   settle=settle, model=model, trace=trace)
        sent = self._send(job)
        if alongside is not None:
            alongside()
        reply = self._receive() if sent else None
        if reply is not None and reply[0] == "done":
            return {key: Path(path) for key, path in reply[1].items()}
        if reply is not None:
            self.fallback_reason = f"the figure worker failed ({reply[1]})"
        self.close()
        from taskspace_fsmc.viz import figures

        return figures.write_run_figures(**job)

    def _send(self, job: dict) -> bool:
        if self._conn is None:
            return False
        try:
            self._conn.send(job)
        except (OSError, EOFError) as exc:  # the worker is gone: draw here
            self.fallback_reason = f"the figure worker is gone ({exc})"
            return False
        return True

    def _receive(self):
        try:
            return self._conn.recv()
        except (OSError, EOFError):
            code = self._process.exitcode if self._process is not None else None
            self.fallback_reason = f"the figure worker ended without a reply (exit {code})"
            return None

    def close(self) -> None:
        """End the worker: tell it there is no job (or let it finish the one it has)."""
        if self._conn is not None:
            self._conn.close()  # an idle worker sees EOF and leaves
            self._conn = None
        if self._process is not None:
            self._process.join(_LEAVE_S)
            if self._process.is_alive():  # drawing a job nobody waits for any more
                self._process.terminate()
                self._process.join()
            self._process = None
