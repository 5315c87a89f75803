"""Random search: points uniform in the box, ``population`` at a time (the floor any
optimizer must beat per evaluation)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.optimize import Bounds

from taskspace_fsmc.optimize._bat import Callback, prepare
from taskspace_fsmc.optimize._generations import Generations, warn_small_budget
from taskspace_fsmc.optimize._problem import Executor, OptimizeResult, Tolerance

__all__ = ["random_search"]


def random_search(
    fun: Callable[..., Any],
    bounds: Bounds | Sequence[Sequence[float]],
    *,
    max_evals: int = 10_000,
    population: int = 40,
    max_iter: int | None = None,
    seed: int | np.random.Generator | None = None,
    callback: Callback | None = None,
    vectorized: bool = False,
    executor: Executor | None = None,
    x0: Any = None,
    args: tuple[Any, ...] = (),
    tol: float | None = None,
    tol_window: int = 20,
) -> OptimizeResult:
    """Minimise ``fun`` by sampling the box uniformly, one batch of ``population`` points per
    iteration, until ``max_evals`` (the last batch truncated to fit) or ``max_iter``.

    The arguments are :func:`~taskspace_fsmc.optimize.samba`'s; ``x0`` is the first point
    evaluated; ``tol`` and ``tol_window`` stop early as samba's do. Warns
    :class:`~taskspace_fsmc.errors.BudgetWarning` when ``max_evals`` is below ``population``.
    """
    ev, rng, x0 = prepare(fun, bounds, max_evals=max_evals, population=population,
                          max_iter=max_iter, seed=seed, callback=callback, vectorized=vectorized,
                          executor=executor, x0=x0, args=args)
    warn_small_budget("random_search", max_evals, population)
    stop = None if tol is None else Tolerance(tol, tol_window, callback)
    gen = Generations(ev, callback if stop is None else stop)
    width = ev.high - ev.low
    result = None
    while ev.remaining > 0 and not gen.stopped:
        if max_iter is not None and gen.nit >= max_iter:
            result = gen.result("maximum number of iterations reached")
            break
        X = np.minimum(ev.low + rng.random((population, ev.low.size)) * width, ev.high)
        if x0 is not None and not gen.best:
            X[0] = x0
        ev.evaluate(X)
        gen.step()
    if result is None:
        result = gen.final("maximum number of function evaluations reached")
    return result if stop is None else stop.finish(result)
