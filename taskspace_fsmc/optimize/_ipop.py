"""A restart round's local phase by a large-population evolution strategy (``es_rounds``).

Why: on rugged multimodal functions (bbob's rotated Rastrigin f15, Weierstrass f16,
Schaffer f17/f18) a round's finite-difference L-BFGS-B polish crawls through micro-basins
(docs/optimizers.md: 950-6,000 evaluations for gains of 0.03-0.2 on f17/f18), while
CMA-ES wins there with IPOP restarts: a large population's weighted recombination averages
out the small-scale ruggedness and follows the global structure. Here round k's local
phase is the strategy of :mod:`._es` started from the round's swarm, with a population that
doubles from round to round as the swarm does (five times CMA-ES's default population
``4 + 3 ln d`` times ``2^k`` in round k), where the rugged test at the round's start
(:func:`is_rugged`) fires; the round polish follows it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from taskspace_fsmc.optimize._es import polish_es
from taskspace_fsmc.optimize._polish import _Stencil, _StopPolish
from taskspace_fsmc.optimize._problem import into_box

__all__ = ["ES_ROUND_DEFAULTS", "es_round", "gradient_cosine", "is_rugged", "swarm_shape"]

#: the options of ``samba(es_rounds=...)``: ``True`` takes these (measured on bbob, see
#: docs/optimizers.md), a dict overrides some of them
ES_ROUND_DEFAULTS: dict[str, Any] = {
    "start": "best",  # "best": the swarm's best bat; "mean": its rank-weighted mean
    "shape": "box",  # "box": the box widths; "cov": the swarm's covariance (swarm_shape)
    "sigma": 0.1,  # the first step in units of the shape (0.05-0.1 of the box did best)
    # a number f: lambda = f 2^k (4 + 3 ln d) in round k (40 2^k in 5-D, the round's bats;
    # 50 2^k in 10-D, 60 2^k in 20-D); "swarm": the round's bats (40 2^k in 5-D to 20-D)
    "pop": 5,
    "polish": True,  # the L-BFGS-B round polish after the strategy (f19, f23 need it)
    "rugged": 0.99,  # > 0: the strategy only where the rugged test fires (else the polish)
    "span": 100.0,  # the rugged test's second step against the polish's central step
    "budget": 1.0,  # the strategy's share of what the round has left (the polish the rest)
    # a plateau (both gradients zero) counts as rugged: off, the whitened end-game's
    # plateau strategy is there for it (bbob f7)
    "plateau": False,
}


class _Capped:
    """An evaluator as the strategy sees it: at most ``cap`` more evaluations."""

    def __init__(self, ev: Any, cap: int):
        self.ev, self.low, self.high = ev, ev.low, ev.high
        self.end = ev.nfev + cap

    @property
    def remaining(self) -> int:
        return min(self.ev.remaining, self.end - self.ev.nfev)

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, int]:
        return self.ev.evaluate(X[:max(self.remaining, 0)])


def is_rugged(view: Any, X: np.ndarray, cost: np.ndarray, threshold: float,
              span: float = 100.0, plateau: bool = True) -> bool:
    """The rugged test at a round's start (branch samba-rugged's, commit e525bc3): True
    when :func:`gradient_cosine` at the swarm's best is below ``threshold`` (0 on a
    plateau), unless the small-step gradient is negligible on the swarm's scale
    (``|g std(X)|`` at most the swarm's median cost minus its best: near a stationary
    point of a smooth function the larger step's error decides the cosine)."""
    probe = gradient_cosine(view, view.best_x.copy(), span)
    if probe is None:
        return False
    cosine, g1 = probe
    if not g1.any() and not plateau:
        return False
    if g1.any() and float(np.linalg.norm(g1 * X.std(axis=0))) <= float(
            np.median(cost) - cost.min()):
        return False
    return cosine < threshold


def gradient_cosine(ev: Any, x: np.ndarray,
                    span: float = 100.0) -> tuple[float, np.ndarray] | None:
    """The cosine of two central-difference gradients at ``x``, of the polish's central
    step and ``span`` times it (``2 (2 dim + 1)`` evaluations); 0 when either is zero (a
    plateau), with the small-step gradient; None when ``ev`` cannot pay for them or
    ``f(x)`` is not finite.

    On a smooth function they agree (a quadratic's central differences are exact at any
    step); on a function rugged on a scale finer than the larger step they do not (the
    test of branch samba-rugged, commit e525bc3: 0.95-1.00 on bbob's smooth functions,
    -0.63 to 0.84 on Weierstrass f16 in 5-D).
    """
    x = into_box(np.asarray(x, dtype=float), ev.low, ev.high)
    if ev.remaining < 2 * (2 * x.size + 1):
        return None
    try:
        _, g1 = _Stencil(ev, True)(x)
        _, g2 = _Stencil(ev, True, span)(x)
    except _StopPolish:
        return None
    n1, n2 = float(np.linalg.norm(g1)), float(np.linalg.norm(g2))
    return (float(g1 @ g2) / (n1 * n2) if n1 > 0.0 and n2 > 0.0 else 0.0), g1


def swarm_shape(X: np.ndarray, cost: np.ndarray, width: np.ndarray,
                start: str = "best") -> tuple[np.ndarray, np.ndarray]:
    """``(x0, L)`` from a swarm: ``x0`` its best bat or rank-weighted mean (CMA-ES's
    weights over the better half), ``L`` a square root of the bats' covariance about their
    mean (``L L^T = C``), each eigenvalue floored at ``(1e-10 width)^2`` so a collapsed
    swarm still gives the strategy a step."""
    n, dim = X.shape
    order = np.argsort(cost, kind="stable")
    if start == "mean":
        mu = max(1, n // 2)
        w = math.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
        x0 = (w / w.sum()) @ X[order[:mu]]
    else:
        x0 = X[order[0]].copy()
    scale = np.where(width > 0.0, width, 1.0)
    U = (X - X.mean(axis=0)) / scale  # box units: a huge box does not overflow
    C = U.T @ U / max(n - 1, 1)
    vals, vecs = np.linalg.eigh(C)
    vals = np.maximum(vals, 1e-20)
    L = (vecs * np.sqrt(vals)) * scale[:, None]
    return x0, L


def es_round(view: Any, X: np.ndarray, cost: np.ndarray, n_bats: int, k: int,
             rng: np.random.Generator, on_iteration: Callable[[], bool],
             opts: dict[str, Any]) -> int:
    """Round ``k``'s (0 first) strategy on what ``view`` has left: from the swarm's
    ``X``/``cost`` (:func:`swarm_shape`), population per ``opts["pop"]``; returns its
    generations."""
    dim = X.shape[1]
    width = view.high - view.low
    if opts["shape"] == "box":
        x0 = X[int(np.argmin(cost))].copy() if opts["start"] == "best" else \
            swarm_shape(X, cost, width, "mean")[0]
        L = np.diag(np.where(width > 0.0, width, 1.0))
    else:
        x0, L = swarm_shape(X, cost, width, opts["start"])
    pop = opts["pop"]
    if pop == "swarm":
        lam = n_bats
    else:
        lam = int(round(float(pop) * 2 ** k * (4 + int(3 * math.log(dim)))))
    lam = max(lam, 4)
    if opts.get("budget", 1.0) < 1.0:
        view = _Capped(view, int(opts["budget"] * view.remaining))
    if view.remaining < lam:
        return 0
    return polish_es(view, x0, L, float(opts["sigma"]), rng, on_iteration, popsize=lam)
