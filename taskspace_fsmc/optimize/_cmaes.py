"""CMA-ES (Hansen's ``cma`` package) behind SAMBA's interface, with IPOP restarts.

The search runs in box units, ``u = (x - low) / (high - low)`` in ``[0, 1]^dim``, so one
initial step ``sigma0`` means the same in every coordinate; ``cma``'s own bound handling
(``BoundTransform``) keeps every point inside. Each generation's ``ask`` is one batch.

Restarts (IPOP-CMA-ES, Auger and Hansen 2005): when a round meets one of ``cma``'s
stopping conditions (tolfun, tolx, stagnation, ...) and budget is left, a new round starts
from a uniform point of the box with twice the population. The budget is exact: the last
generation is truncated to the evaluations left (and not told to ``cma``).

Determinism: ``cma`` draws its normal samples from the option ``randn``, which is given the
run's own Generator (and ``seed=nan`` so ``cma`` never touches ``numpy.random``'s global state).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.optimize import Bounds

from taskspace_fsmc.optimize._bat import Callback, prepare
from taskspace_fsmc.optimize._generations import Generations, finite_costs, warn_small_budget
from taskspace_fsmc.optimize._problem import Executor, OptimizeResult, check_real

__all__ = ["cmaes", "default_cma_population"]


def default_cma_population(dim: int) -> int:
    """CMA-ES's default population, ``4 + floor(3 ln dim)``."""
    return 4 + int(3 * math.log(dim))


def cmaes(
    fun: Callable[..., Any],
    bounds: Bounds | Sequence[Sequence[float]],
    *,
    max_evals: int = 10_000,
    population: int | None = None,
    max_iter: int | None = None,
    seed: int | np.random.Generator | None = None,
    callback: Callback | None = None,
    vectorized: bool = False,
    executor: Executor | None = None,
    x0: Any = None,
    args: tuple[Any, ...] = (),
    sigma0: float = 0.3,
    restarts: bool = True,
    tol: float | None = None,
) -> OptimizeResult:
    """Minimise ``fun`` over a box with CMA-ES (see the module docstring).

    Args:
        fun, bounds, max_evals, max_iter, seed, callback, vectorized, executor, args: as
            for :func:`~taskspace_fsmc.optimize.samba` (a generation is an iteration).
        population: the first round's population (None: ``4 + floor(3 ln dim)``, >= 4);
            each restart doubles it.
        x0: the first round's mean and its first evaluated point (None: the box's centre);
            later rounds start uniformly.
        sigma0: initial step in box units (fraction of each bound's width), in (0, 1].
        restarts: start a new round (IPOP) when one converges; False: stop there.
        tol: ``cma``'s ``tolfun`` (the round has converged when its costs spread less than
            this); given, a converged round ends the run (no restart). None: the package's
            default tolfun, and only the budget ends the run.

    Returns:
        :class:`OptimizeResult` (``loudness_history`` and ``pulse_rate_history`` empty).

    Warns:
        BudgetWarning: ``max_evals`` is below ``population``.
    """
    import cma

    dim = len(bounds.lb) if isinstance(bounds, Bounds) else len(bounds)
    if population is None:
        population = default_cma_population(max(dim, 1))
    ev, rng, x0 = prepare(fun, bounds, max_evals=max_evals, population=population,
                          max_iter=max_iter, seed=seed, callback=callback, vectorized=vectorized,
                          executor=executor, x0=x0, args=args)
    sigma0 = check_real("sigma0", sigma0, 0.0, 1.0, low_open=True)
    if tol is not None:
        tol = check_real("tol", tol, 0.0, low_open=True)
    warn_small_budget("cmaes", max_evals, population)
    low, width = ev.low, ev.high - ev.low
    gen = Generations(ev, callback)
    n, rounds = population, 0
    message = "maximum number of function evaluations reached"
    while ev.remaining > 0 and not gen.stopped:
        if rounds == 0:
            mean = np.full(low.size, 0.5) if x0 is None else (x0 - low) / width
        else:
            mean = rng.random(low.size)
        options: dict[str, Any] = {
            "bounds": [0.0, 1.0], "popsize": n, "seed": math.nan, "verbose": -9,
            "randn": lambda lam, d: rng.standard_normal((lam, d)),
            "maxfevals": math.inf, "tolfun": 1e-11 if tol is None else tol}
        es = cma.CMAEvolutionStrategy(np.clip(mean, 0.0, 1.0), sigma0, options)
        if rounds == 0 and x0 is not None:
            es.inject([np.clip(mean, 0.0, 1.0)], force=True)  # x0 itself is evaluated first
        rounds += 1
        while ev.remaining > 0 and not gen.stopped:
            if max_iter is not None and gen.nit >= max_iter:
                return gen.result(f"maximum number of iterations reached ({rounds} round(s))")
            U = np.clip(np.array(es.ask()), 0.0, 1.0)
            X = np.minimum(low + U * width, ev.high)
            cost, done = ev.evaluate(X)
            gen.step()
            if done < len(X):
                break  # the budget ends inside this generation: nothing more to tell
            es.tell(list(U), finite_costs(cost).tolist())
            if es.stop():
                break
        converged = ev.remaining > 0 and not gen.stopped  # the round met a stop condition
        if converged and (not restarts or tol is not None):
            message = f"converged: {', '.join(es.stop())}"
            break
        n *= 2
    return gen.final(f"{message} ({rounds} CMA-ES round(s))")
