"""L-BFGS-B without ``scipy.optimize.minimize``'s wrappers: the same iterates, less overhead.

The polish (:mod:`._polish`) and the whitened end-game (:mod:`._whitened`) run thousands of
L-BFGS-B iterations per SAMBA run. Per function value, ``minimize`` passes through
``MemoizeJac``, ``ScalarFunction`` (array comparisons, copies, counters) and, per iteration,
builds an ``OptimizeResult`` for the callback: in cProfile of ``benchmarks/samba_overhead.py``
(20-D ellipsoid, 5 runs) 0.36 s of the polish's 1.21 s.
:func:`lbfgsb` calls SciPy's compiled routine ``setulb`` directly with what ``minimize``
would give it (``ftol = gtol = 0``, ``maxls = 20``), evaluates where it asks, with
``ScalarFunction``'s rule that a point equal to the last one is not evaluated again, so the
points evaluated, and hence the results, are bit for bit those of ``minimize``
(tests/test_lbfgsb.py compares the two). ``setulb`` is private to SciPy: where its signature
is not the one this module was written against, :func:`lbfgsb` calls ``minimize`` instead.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.optimize import Bounds, minimize

__all__ = ["lbfgsb"]

FunAndGrad = Callable[[np.ndarray], tuple[float, np.ndarray]]

#: the interface of SciPy's C L-BFGS-B (SciPy >= 1.15); any other: ``minimize``
_SIGNATURE = "setulb(m,x,l,u,nbd,f,g,factr,pgtol,wa,iwa,task,lsave,isave,dsave,maxls,ln_task)"
_MAXLS = 20  # minimize's default line-search limit
# task[0] codes of the reverse communication
_TASK_FG, _TASK_NEW_X, _TASK_STOP = 3, 1, 5
_STOP_MAXITER = 504  # task[1] minimize sets when maxiter is reached


def _find_setulb() -> Callable[..., None] | None:
    try:
        from scipy.optimize import _lbfgsb
    except ImportError:  # pragma: no cover - a SciPy without it
        return None
    setulb = getattr(_lbfgsb, "setulb", None)
    doc = getattr(setulb, "__doc__", None) or ""
    return setulb if doc.startswith(_SIGNATURE) else None


_SETULB = _find_setulb()


def lbfgsb(fun_and_grad: FunAndGrad, x0: np.ndarray, *, maxcor: int,
           bounds: tuple[np.ndarray, np.ndarray] | None = None, maxiter: int | None = None,
           callback: Callable[[np.ndarray], None] | None = None) -> None:
    """``minimize(fun_and_grad, x0, jac=True, method="L-BFGS-B", bounds=bounds,
    callback=callback, options={"maxcor": maxcor, "ftol": 0, "gtol": 0, ...})``, its
    result discarded (the callers keep their best point themselves).

    ``bounds``: finite ``(low, high)`` arrays, or None. ``maxiter``: None for no limit.
    Exceptions raised by ``fun_and_grad`` or ``callback`` propagate, as from ``minimize``.
    """
    if _SETULB is None:
        _with_minimize(fun_and_grad, x0, maxcor, bounds, maxiter, callback)
        return
    x = np.array(x0, dtype=np.float64).reshape(-1)  # setulb moves it in place
    n = x.size
    if bounds is None:
        low, high = np.zeros(n), np.zeros(n)
        nbd = np.zeros(n, np.int32)  # unbounded
    else:
        low = np.array(bounds[0], dtype=np.float64).reshape(-1)
        high = np.array(bounds[1], dtype=np.float64).reshape(-1)
        nbd = np.full(n, 2, np.int32)  # both bounds
        x = np.clip(x, low, high)
    m = maxcor
    wa = np.zeros(2 * m * n + 5 * n + 11 * m * m + 8 * m, np.float64)
    iwa = np.zeros(3 * n, np.int32)
    task = np.zeros(2, np.int32)
    ln_task = np.zeros(2, np.int32)
    lsave = np.zeros(4, np.int32)
    isave = np.zeros(44, np.int32)
    dsave = np.zeros(29, np.float64)
    # minimize evaluates at x0 while it sets up, before setulb's first request (which is
    # for x0 again, answered from that value)
    x_seen = x.copy()
    f_seen, g_seen = _evaluate(fun_and_grad, x)
    f: float | np.ndarray = np.array(0.0)
    g = np.zeros(n)
    iterations = 0
    while True:
        g = g.astype(np.float64)  # a fresh copy per call, as minimize passes it
        _SETULB(m, x, low, high, nbd, f, g, 0.0, 0.0, wa, iwa, task, lsave, isave, dsave,
                _MAXLS, ln_task)
        if task[0] == _TASK_FG:
            # ScalarFunction's rule (np.array_equal's test, without the wrappers)
            if not np.logical_and.reduce(x == x_seen):
                x_seen = x.copy()
                f_seen, g_seen = _evaluate(fun_and_grad, x)
            f, g = f_seen, g_seen
        elif task[0] == _TASK_NEW_X:
            iterations += 1
            if callback is not None:
                callback(x.copy())
            if maxiter is not None and iterations >= maxiter:
                task[0], task[1] = _TASK_STOP, _STOP_MAXITER
        else:
            return


def _evaluate(fun_and_grad: FunAndGrad, x: np.ndarray) -> tuple[float, np.ndarray]:
    f, g = fun_and_grad(x.copy())
    return float(f), np.atleast_1d(np.asarray(g, dtype=np.float64))


def _with_minimize(fun_and_grad: FunAndGrad, x0: np.ndarray, maxcor: int,
                   bounds: tuple[np.ndarray, np.ndarray] | None, maxiter: int | None,
                   callback: Callable[[np.ndarray], None] | None) -> None:
    options = {"maxiter": 10**9 if maxiter is None else maxiter, "maxfun": 10**9,
               "ftol": 0.0, "gtol": 0.0, "maxcor": maxcor}
    minimize(fun_and_grad, x0, jac=True, method="L-BFGS-B",
             bounds=None if bounds is None else Bounds(*bounds), callback=callback,
             options=options)
