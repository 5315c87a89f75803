"""Differential evolution (SciPy's ``differential_evolution``) behind SAMBA's interface.

SciPy runs the algorithm with ``vectorized=True`` (so ``updating="deferred"``): the initial
population and then every generation are one call, i.e. one batch of our
:class:`~taskspace_fsmc.optimize._problem.Evaluator`, which counts the budget and keeps the
best point. The population is exactly ``population`` members, a Latin hypercube drawn from
the run's Generator (``x0`` replaces the first). ``maxiter`` is the number of generations
the budget pays for, rounded up: the last generation is truncated to the evaluations left
and its unevaluated trials are told as worst (never selected). SciPy's polish is off (it
would spend evaluations outside the budget), and its convergence test is off unless ``tol``
is given.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.optimize import Bounds, differential_evolution

from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.optimize._bat import Callback, prepare
from taskspace_fsmc.optimize._generations import Generations, finite_costs, warn_small_budget
from taskspace_fsmc.optimize._problem import Executor, OptimizeResult, check_real

__all__ = ["de"]


def latin_hypercube(n: int, dim: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points in ``[0, 1)^dim``, one in each of the ``n`` slices of every coordinate."""
    slices = np.stack([rng.permutation(n) for _ in range(dim)], axis=1)
    return (slices + rng.random((n, dim))) / n


def de(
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
    strategy: str = "best1bin",
    mutation: float | tuple[float, float] = (0.5, 1.0),
    recombination: float = 0.7,
    tol: float | None = None,
) -> OptimizeResult:
    """Minimise ``fun`` over a box with SciPy's differential evolution (module docstring).

    Args:
        fun, bounds, max_evals, max_iter, seed, callback, vectorized, executor, x0, args: as
            for :func:`~taskspace_fsmc.optimize.samba` (a generation is an iteration).
        population: members (>= 5; None: SciPy's default, 15 per dimension).
        strategy, mutation, recombination: SciPy's (defaults SciPy's).
        tol: SciPy's relative convergence tolerance (the run stops when the population's
            costs spread less than ``tol`` times their mean). None: only the budget stops it.

    Returns:
        :class:`OptimizeResult` (``loudness_history`` and ``pulse_rate_history`` empty).

    Warns:
        BudgetWarning: ``max_evals`` is below ``population``.
    """
    dim = len(bounds.lb) if isinstance(bounds, Bounds) else len(bounds)
    if population is None:
        population = 15 * max(dim, 1)
    ev, rng, x0 = prepare(fun, bounds, max_evals=max_evals, population=population,
                          max_iter=max_iter, seed=seed, callback=callback, vectorized=vectorized,
                          executor=executor, x0=x0, args=args)
    if population < 5:
        raise InvalidParameterError(f"de needs a population >= 5, got {population}")
    if tol is not None:
        tol = check_real("tol", tol, 0.0, low_open=True)
    warn_small_budget("de", max_evals, population)
    low, high = ev.low, ev.high
    init = low + latin_hypercube(population, low.size, rng) * (high - low)
    if x0 is not None:
        init[0] = x0
    generations = max(math.ceil((max_evals - population) / population), 0)
    if max_iter is not None:
        generations = min(generations, max_iter)
    gen = Generations(ev, callback)

    def batch(xT: np.ndarray) -> np.ndarray:
        X = np.clip(np.atleast_2d(xT.T), low, high)
        if not gen.best and X.shape == init.shape:
            X = init  # SciPy's first call is ``init`` scaled to [0, 1] and back: round-off
        cost, _ = ev.evaluate(X)
        return finite_costs(cost)

    def on_generation(intermediate_result: Any) -> None:
        if gen.step():
            raise StopIteration

    if generations == 0:  # the budget pays for the initial population only
        ev.evaluate(init)
        gen.first()
        return gen.final("maximum number of function evaluations reached")
    batch_first = _FirstBatch(gen, batch)
    random_kw = "rng" if "rng" in inspect.signature(differential_evolution).parameters else "seed"
    out = differential_evolution(
        batch_first, list(zip(low, high, strict=True)), strategy=strategy,
        maxiter=generations, popsize=1, init=init, mutation=mutation,
        recombination=recombination, polish=False, vectorized=True, updating="deferred",
        tol=0.0 if tol is None else tol, atol=0.0, callback=on_generation,
        **{random_kw: rng})
    if gen.stopped:
        return gen.final("")
    if ev.remaining > 0 and tol is not None:
        return gen.result(f"converged: {out.message}")
    if ev.remaining > 0:
        return gen.result(f"maximum number of iterations reached ({out.message})")
    return gen.result("maximum number of function evaluations reached")


class _FirstBatch:
    """The objective SciPy calls: the initial population's call also makes history entry 0."""

    def __init__(self, gen: Generations, batch: Callable[[np.ndarray], np.ndarray]):
        self.gen, self.batch = gen, batch

    def __call__(self, xT: np.ndarray) -> np.ndarray:
        out = self.batch(xT)
        if not self.gen.best:
            self.gen.first()
        return out
