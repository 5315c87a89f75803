"""A restart round's local phase by a large-population evolution strategy (``es_rounds``).

Why: on rugged multimodal functions (bbob's Weierstrass f16, Schaffer f17/f18) a round's
finite-difference L-BFGS-B polish crawls through micro-basins (docs/optimizers.md:
950-6,000 evaluations for gains of 0.03-0.2 on f17/f18), while CMA-ES wins there with IPOP
restarts: a large population's weighted recombination averages out the small-scale
ruggedness and follows the global structure. Here, where the rugged test at a round's start
fires (:func:`is_rugged`), round k's local phase begins with the strategy of :mod:`._es`
from the swarm's best bat, step :data:`ES_ROUND_SIGMA` of the box, population
:data:`ES_ROUND_POP_FACTOR` ``2^k (4 + 3 ln dim)`` (it doubles from round to round as the
swarm does); the round polish follows it (Griewank-Rosenbrock f19 and Katsuura f23 need
it). Settings measured on bbob, each against the others (docs/optimizers.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from taskspace_fsmc.optimize._es import polish_es
from taskspace_fsmc.optimize._polish import _Stencil, _StopPolish
from taskspace_fsmc.optimize._problem import into_box

__all__ = ["ES_ROUND_MIN_GENERATIONS", "ES_ROUND_POP_FACTOR", "ES_ROUND_SIGMA",
           "RUGGED_COSINE", "RUGGED_SPAN", "es_round", "es_round_population",
           "gradient_cosine", "is_rugged", "rugged_test_cost", "worth_testing"]

#: the rugged test fires below this cosine (0.9 missed Schaffer f17 more often)
RUGGED_COSINE = 0.99
#: the test's second step against the polish's central step (300 and 1,000 also flagged
#: the smooth Gallagher f22 and rotated ellipsoid f10)
RUGGED_SPAN = 100.0
#: the strategy's first step in box units (0.2 and 0.3 lost 10-D Rastrigin f15)
ES_ROUND_SIGMA = 0.1
#: its population against CMA-ES's default ``4 + 3 ln dim``, times 2^k in round k
#: (8 was better in 10-D/20-D and worse in 5-D, 16 worse)
ES_ROUND_POP_FACTOR = 5
#: the test runs only where the round has this many of the strategy's generations left
#: after it: with less, the strategy could not use a positive answer, and the test's
#: evaluations are taken from the polish (reproduce's 400-rollout Step 3: 34 of the 206
#: left, best cost 2.80e-4 -> 2.95e-4)
ES_ROUND_MIN_GENERATIONS = 10


def is_rugged(view: Any, X: np.ndarray, cost: np.ndarray, threshold: float = RUGGED_COSINE,
              span: float = RUGGED_SPAN) -> bool:
    """The rugged test at a round's start: True when :func:`gradient_cosine` at the
    swarm's best is below ``threshold``, unless the small-step gradient is zero (a
    plateau: the whitened end-game's plateau strategy is there for it) or negligible on
    the swarm's scale (``|g std(X)|`` at most the swarm's median cost minus its best: near
    a stationary point of a smooth function the larger step's error decides the cosine)."""
    probe = gradient_cosine(view, view.best_x.copy(), span)
    if probe is None:
        return False
    cosine, g1 = probe
    if not g1.any():
        return False
    if float(np.linalg.norm(g1 * X.std(axis=0))) <= float(np.median(cost) - cost.min()):
        return False
    return cosine < threshold


def gradient_cosine(ev: Any, x: np.ndarray,
                    span: float = RUGGED_SPAN) -> tuple[float, np.ndarray] | None:
    """The cosine of two central-difference gradients at ``x``, of the polish's central
    step and ``span`` times it (``2 (2 dim + 1)`` evaluations); 0 when either is zero (a
    plateau), with the small-step gradient; None when ``ev`` cannot pay for them or
    ``f(x)`` is not finite.

    On a smooth function they agree (a quadratic's central differences are exact at any
    step); on a function rugged on a scale finer than the larger step they do not
    (0.95-1.00 on bbob's smooth functions, -0.63 to 0.84 on Weierstrass f16 in 5-D).
    """
    x = into_box(np.asarray(x, dtype=float), ev.low, ev.high)
    if ev.remaining < rugged_test_cost(x.size):
        return None
    try:
        _, g1 = _Stencil(ev, True)(x)
        _, g2 = _Stencil(ev, True, span)(x)
    except _StopPolish:
        return None
    n1, n2 = float(np.linalg.norm(g1)), float(np.linalg.norm(g2))
    return (float(g1 @ g2) / (n1 * n2) if n1 > 0.0 and n2 > 0.0 else 0.0), g1


def es_round_population(k: int, dim: int) -> int:
    """The strategy's population in round ``k`` (0 first)."""
    return ES_ROUND_POP_FACTOR * 2 ** k * (4 + int(3 * math.log(dim)))


def rugged_test_cost(dim: int) -> int:
    """Evaluations of :func:`gradient_cosine`: two central-difference stencils."""
    return 2 * (2 * dim + 1)


def worth_testing(remaining: int, k: int, dim: int) -> bool:
    """Whether round ``k`` has enough left for the rugged test and, after it,
    :data:`ES_ROUND_MIN_GENERATIONS` generations of its strategy."""
    return remaining >= rugged_test_cost(dim) + ES_ROUND_MIN_GENERATIONS * es_round_population(
        k, dim)


def es_round(view: Any, X: np.ndarray, cost: np.ndarray, k: int, rng: np.random.Generator,
             on_iteration: Callable[[], bool]) -> int:
    """Round ``k``'s (0 first) strategy on what ``view`` has left, from the best of the
    swarm's ``X``/``cost``; returns its generations (0 when a generation cannot be paid)."""
    dim = X.shape[1]
    width = view.high - view.low
    lam = es_round_population(k, dim)
    if view.remaining < lam:
        return 0
    L = np.diag(np.where(width > 0.0, width, 1.0))
    x0 = X[int(np.argmin(cost))].copy()
    return polish_es(view, x0, L, ES_ROUND_SIGMA, rng, on_iteration, popsize=lam)
