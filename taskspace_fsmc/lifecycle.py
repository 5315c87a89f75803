"""How a command and its workers end: signals as Ctrl-C, and no worker outliving its parent.

- :func:`termination_as_interrupt`: SIGTERM and SIGHUP raise :class:`Terminated`, a
  KeyboardInterrupt, in the main thread, so every path that saves a checkpoint or removes a
  temporary file on Ctrl-C does the same for them; the command exits with 128 + signal. A
  signal whose exception Python can only report (it arrived in a weakref callback or a
  ``__del__``) is sent again, so no interruption is lost.
- :func:`forget_handled_interrupt`: the exit status of a handled interruption is the
  command's, not CPython's own SIGINT exit.
- :func:`watch_parent`: run in a worker process, it ends the worker as soon as the process
  that started it is gone, whatever ended that one (kill -9 included), so no worker is left
  running with parent 1. A thread polls ``os.getppid()`` (a dead parent's children are
  re-parented), and on Linux ``prctl(PR_SET_PDEATHSIG)`` has the kernel signal the worker
  at once when it can be armed safely.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
from collections.abc import Iterator

#: the signals handled like Ctrl-C
TERMINATING = (signal.SIGTERM, signal.SIGHUP)
#: how long after an interruption that Python could only report it is sent again (s)
RESEND_DELAY_S = 0.05
#: how often a worker checks that its parent is alive (s)
PARENT_POLL_S = 0.5
_PR_SET_PDEATHSIG = 1


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP arrived; ``signum`` says which (exit status 128 + signum)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def exit_status(exc: BaseException) -> int:
    """128 + the signal of an interruption: 130 for Ctrl-C, 143 for SIGTERM, 129 for SIGHUP."""
    return 128 + (exc.signum if isinstance(exc, Terminated) else signal.SIGINT)


def forget_handled_interrupt() -> None:
    """Tell CPython that no KeyboardInterrupt is left unhandled: call once the command has
    handled its interruption and knows its exit status.

    A KeyboardInterrupt that escapes an ``exec()`` of a string sets CPython's "unhandled
    KeyboardInterrupt" flag even when an outer ``except`` handles it; at exit the
    interpreter then kills itself with SIGINT (status -2) instead of returning the command's
    status. SciPy's import runs such an exec (array_api_compat's clone_module), so Ctrl-C
    while SciPy loads did that. Every exec of a string clears the flag before it runs, so a
    successful one leaves it clear.
    """
    exec("pass")


def signal_name(exc: BaseException) -> str:
    return signal.Signals(exc.signum).name if isinstance(exc, Terminated) else "SIGINT"


def _raise_terminated(signum, _frame):
    raise Terminated(signum)


@contextlib.contextmanager
def termination_as_interrupt(ignore_after: bool = False) -> Iterator[None]:
    """Inside the block, SIGTERM and SIGHUP raise :class:`Terminated` (main thread only).

    ``ignore_after``: when the block ends, ignore SIGINT, SIGTERM and SIGHUP instead of
    restoring the handlers. For a process whose command has finished (its outputs written,
    its exit status known): a late signal during interpreter shutdown would otherwise print
    a KeyboardInterrupt traceback or end the process silently with -SIGTERM.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved = {s: signal.signal(s, _raise_terminated) for s in TERMINATING}
    saved[signal.SIGINT] = signal.getsignal(signal.SIGINT)
    previous_hook = sys.unraisablehook

    def redeliver(unraisable) -> None:
        # A signal's exception raised where Python cannot propagate it (a weakref
        # callback, a __del__) is only printed as "Exception ignored ..." and the command
        # would run on: send the signal again, so that it lands in the command's own code.
        # Later and from another thread: sent now, the handler would run (and raise)
        # inside this hook, whose own exceptions Python drops for good.
        exc = unraisable.exc_value
        if isinstance(exc, KeyboardInterrupt):
            signum = exc.signum if isinstance(exc, Terminated) else signal.SIGINT
            resend = threading.Timer(RESEND_DELAY_S, os.kill, (os.getpid(), signum))
            resend.daemon = True
            try:
                resend.start()
                return
            except RuntimeError:  # no new threads at interpreter shutdown
                pass
        previous_hook(unraisable)

    sys.unraisablehook = redeliver
    try:
        yield
    finally:
        sys.unraisablehook = previous_hook
        for s, handler in saved.items():
            signal.signal(s, signal.SIG_IGN if ignore_after else handler)


def watch_parent(parent_pid: int, kernel_signal: bool = False) -> None:
    """End this process when ``parent_pid`` is no longer its parent (call in the worker).

    ``kernel_signal``: also arm PR_SET_PDEATHSIG (Linux). The kernel sends it when the
    *thread* that forked the worker ends, so it is armed only for workers forked by the
    parent's main thread, which lives as long as the process.
    """
    if os.getppid() != parent_pid:  # the parent died before the worker got here
        os._exit(1)
    if kernel_signal and sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        if os.getppid() != parent_pid:  # it died between the check and prctl
            os._exit(1)

    def poll() -> None:
        while True:
            threading.Event().wait(PARENT_POLL_S)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=poll, name="taskspace-fsmc-parent-watch", daemon=True).start()
