"""The compiled kernel on a worker thread, so that a signal stops it.

A thread inside C++ cannot take a signal: Python runs its handlers on the main thread, between
bytecodes, so Ctrl-C or SIGTERM during a long compiled run used to wait for the run's end.
Here the calling thread waits while a worker thread runs the kernel (which releases the GIL);
on an exception while waiting (KeyboardInterrupt, the command line's termination) the kernel
is told to stop through a flag it reads every 256 ticks, and the exception goes on once the
kernel has returned.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TypeVar

import numpy as np

T = TypeVar("T")

#: how often (s) the waiting thread wakes while the run goes on; the wait ends at once when
#: the run does, so this bounds only how late a signal is seen (Python sees it on waking)
_WAKE_S = 0.05


def run_interruptibly(run: Callable[[np.ndarray], T]) -> T:
    """``run(stop)`` on a worker thread while this one waits; ``run``'s result or exception.

    ``stop`` is a one-element int64 array, zero until an exception reaches this thread while
    it waits; ``run`` hands it to the kernel, which then stops every rollout with the status
    ``cancelled``, and the exception propagates after the worker has ended.
    """
    stop = np.zeros(1, dtype=np.int64)
    outcome: dict[str, object] = {}
    # an Event, not Thread.join: a join that a signal interrupts marks the thread as ended
    # while it runs on (Python 3.11's _wait_for_tstate_lock), so the next join returns at once
    done = threading.Event()

    def work() -> None:
        try:
            outcome["value"] = run(stop)
        except BaseException as exc:  # handed to the caller's thread below
            outcome["error"] = exc
        finally:
            done.set()

    threading.Thread(target=work, name="compiled-run", daemon=True).start()
    try:
        while not done.wait(_WAKE_S):
            pass
    except BaseException:
        stop[0] = 1
        # the kernel returns within 256 ticks; a process that exited while it still ran
        # would abort in the thread's return to Python
        done.wait()
        raise
    if "error" in outcome:
        raise outcome["error"]  # type: ignore[misc]  # a BaseException stored by work()
    return outcome["value"]  # type: ignore[return-value]  # run's T
