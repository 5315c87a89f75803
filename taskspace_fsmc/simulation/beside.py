"""The compiled kernel on a worker thread, with Python work beside it and Ctrl-C honoured.

The kernel releases the GIL, so while it runs on a worker thread the calling thread can do
Python work that does not need its result: ``simulate`` checks the reference along an
inverse-kinematics path there (0.6 s of a 60 s run of the paper's arm, before this ran
beside the run). The calling thread also stays able to take a signal, which a thread inside
C++ is not: on Ctrl-C or SIGTERM the kernel is told to stop through a flag it reads every
256 ticks, and the exception goes on once the kernel has returned.

Errors keep the order of the sequential code: an exception of the work beside the run wins
(the run is stopped and its result dropped, as if it had never started); otherwise the run's
own result or exception is returned or raised.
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


def run_beside(run: Callable[[np.ndarray], T], beside: Callable[[], None] | None = None) -> T:
    """``run(stop)`` on a worker thread and ``beside()`` on this one; ``run``'s result.

    ``stop`` is a one-element int64 array, zero until this thread wants the run to end: on
    an exception of ``beside`` and on any exception while waiting (KeyboardInterrupt, the
    command line's termination). ``run`` hands it to the kernel, which then stops every
    rollout with the status ``cancelled``; the exception propagates after the thread ends.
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
        if beside is not None:
            beside()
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
