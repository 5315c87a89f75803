"""The polish's end-game: L-BFGS-B in coordinates whitened by a finite-difference Hessian.

Why: near the minimum of an ill-conditioned function the L-BFGS-B polish of :mod:`._polish`
takes finite-difference steps of one size (relative to x) in every coordinate, and on a
distorted quadratic (bbob's T_osz) its curvature pairs stay poor, so it converges only
linearly and stalls near f - f* = 1e-6..1e-7 (rotated ellipsoid f10 and discus f11 in
10-D; docs/optimizers.md). Whitening takes the scale out: with ``H`` a Hessian estimate at
the point ``x_s`` and ``x = x_s + L y``, ``L L^T = H^-1``, the function is about
``f_s + g.y + |y|^2 / 2`` in ``y``; one step size fits every direction and L-BFGS-B sees a
well-conditioned problem.

One cycle, from the best point ``x_s``:

1. The Hessian in the current coordinates (:func:`hessian_points`,
   :func:`hessian_from_values`): one batch of ``1 + 2 dim + dim (dim - 1) / 2`` points
   (``x_s``, ``x_s +- h L e_i``, ``x_s + h L (e_i + e_j)``): central second differences on
   the diagonal, forward mixed differences off it.
2. New coordinates (:func:`whitening`): ``L <- L V |Lambda|^(-1/2)`` for that Hessian's
   eigendecomposition (absolute eigenvalues, floored: a saddle or noise in one direction
   must not give an infinite step).
3. At most :data:`CYCLE_ITERATIONS` L-BFGS-B iterations (and :data:`CYCLE_GRADIENTS`
   gradients) on ``y -> f(x_s + L y)`` (unbounded in y; a point outside the box is clipped
   into it), central-difference gradients of step :data:`GRADIENT_SHARE` ``h``, one batch
   of ``2 dim + 1`` points each. Few iterations because the distortion changes the
   curvature as the iterate approaches the minimum: a fresh Hessian on the new scale is
   worth more than L-BFGS-B's memory (a prototype on bbob 10-D f10, instance 1, from where
   6,000 evaluations of the polish stopped, 4,000 more: 3 iterations per cycle reached 0
   to 7e-15 in 1,600-2,300 evaluations; uncapped cycles 3.5e-12 in 3,900).

The step ``h`` of the next cycle is the distance the cycle moved, in its whitened units:
the curvature is taken on the scale that is left to resolve. The first cycle starts in box
units (``L = diag(high - low)``, as the polish before it) with :data:`FIRST_STEP`.

A cycle improves when the lowest value at its iterates (not at a stencil's neighbours,
which on a rugged function are lower by chance) is below the cycle's start by more than
:data:`MIN_GAIN` relative. One that does not is retried with a step ten times smaller,
from the same point and coordinates; :data:`PATIENCE` such cycles in a row end the
end-game. So do :data:`CRAWL_PATIENCE` cycles in a row that move less than
:data:`CRAWL` times the length of their Hessian's Newton step (the quadratic model does
not hold there: the kinks of bbob's attractive sector f6), a flat Hessian stencil (a
plateau: nothing to whiten by) and a budget that cannot pay for the next batch. Nothing
is random.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from taskspace_fsmc.optimize._lbfgsb import lbfgsb
from taskspace_fsmc.optimize._problem import Evaluator, into_box

__all__ = ["Ending", "hessian_from_values", "hessian_points", "newton_length",
           "polish_whitened", "whitened_cycles", "whitening"]

#: the first cycle's Hessian step, in box units (the polish stops near f - f* ~ 1e-6..1e-4)
FIRST_STEP = 1e-4
#: the gradient's step against the Hessian's (central differences: error ~ (h / distance)^2)
GRADIENT_SHARE = 1e-2
#: L-BFGS-B iterations per cycle (module docstring, 3.)
CYCLE_ITERATIONS = 3
#: gradients per cycle at most: a line search that keeps backtracking (a rugged function,
#: whose Hessian whitens nothing) ends the cycle instead of the budget
CYCLE_GRADIENTS = 3 * CYCLE_ITERATIONS
#: an eigenvalue below this share of the largest is taken as this share (noise, saddles)
EIGEN_FLOOR = 1e-12
#: a cycle improves when it lowers the value by more than this times max(1, |f|)
MIN_GAIN = 1e-13
#: a cycle crawls when it moves less than this share of the Newton step of its Hessian
CRAWL = 0.1
#: crawling cycles in a row that end the end-game
CRAWL_PATIENCE = 3
#: non-improving cycles in a row (each with a ten times smaller step) that end the end-game
PATIENCE = 2


class _Stop(Exception):
    """Internal: the budget cannot pay for the next batch, or the callback asked to stop."""


class _CycleEnd(Exception):
    """Internal: a cycle used its gradients (:data:`CYCLE_GRADIENTS`)."""


def hessian_points(x: np.ndarray, L: np.ndarray, h: float) -> np.ndarray:
    """Rows: ``x``, ``x + h L e_i`` (i = 1..dim), ``x - h L e_i``, then ``x + h L (e_i +
    e_j)`` for i < j in row-major order (``numpy.triu_indices``)."""
    steps = h * L.T  # row i: the step along coordinate i of y
    i, j = np.triu_indices(x.size, 1)
    return np.vstack([x[None, :], x + steps, x - steps, x + steps[i] + steps[j]])


def hessian_from_values(f: np.ndarray, dim: int, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Gradient and Hessian in ``y`` from the values at :func:`hessian_points`."""
    f0, up, down = f[0], f[1:dim + 1], f[dim + 1:2 * dim + 1]
    g = (up - down) / (2.0 * h)
    H = np.empty((dim, dim))
    i, j = np.triu_indices(dim, 1)
    mixed = (f[2 * dim + 1:] - up[i] - up[j] + f0) / (h * h)
    H[i, j] = mixed
    H[j, i] = mixed
    H[np.diag_indices(dim)] = (up - 2.0 * f0 + down) / (h * h)
    return g, H


def whitening(L: np.ndarray, H: np.ndarray) -> np.ndarray:
    """``L V |Lambda|^(-1/2)`` for ``H = V Lambda V^T`` (eigenvalues floored at
    :data:`EIGEN_FLOOR` times the largest): coordinates in which ``H`` is the identity.
    ``L`` itself when ``H`` has no finite positive curvature."""
    lam, V = np.linalg.eigh(0.5 * (H + H.T))
    lam = np.abs(lam)
    top = float(lam.max())
    if not math.isfinite(top) or top <= 0.0:
        return L
    return (L @ V) / np.sqrt(np.maximum(lam, EIGEN_FLOOR * top))


def newton_length(L: np.ndarray, L_new: np.ndarray, g: np.ndarray) -> float:
    """The length of the Newton step in the whitened coordinates of ``L_new`` (where the
    Hessian is the identity): the gradient ``g``, taken in ``L``'s coordinates, there."""
    return float(np.linalg.norm(np.linalg.solve(L, L_new).T @ g))


def _evaluate(ev: Evaluator, P: np.ndarray) -> np.ndarray:
    """One batch, clipped into the box; :class:`_Stop` when the budget cannot pay for it."""
    if ev.remaining < P.shape[0]:
        raise _Stop
    cost, _ = ev.evaluate(into_box(P, ev.low, ev.high))
    return cost


def _cycle(ev: Evaluator, x0: np.ndarray, L: np.ndarray, h: float, maxcor: int,
           after_iteration: Callable[[np.ndarray], None]) -> tuple[float, np.ndarray]:
    """L-BFGS-B on ``y -> f(x0 + L y)`` from y = 0, central gradients of step ``h``; the
    lowest value at one of its iterates and that iterate (a stencil's neighbours do not
    count: on a rugged function they are lower by chance, not by progress)."""
    dim = x0.size
    lowest = (math.inf, x0)
    calls = 0

    def value_and_gradient(y: np.ndarray) -> tuple[float, np.ndarray]:
        nonlocal lowest, calls
        if calls == CYCLE_GRADIENTS:
            raise _CycleEnd
        calls += 1
        x = x0 + L @ y
        f = _evaluate(ev, hessian_points(x, L, h)[:2 * dim + 1])
        if not math.isfinite(f[0]):
            raise _Stop
        if f[0] < lowest[0]:
            lowest = (float(f[0]), into_box(x, ev.low, ev.high))
        with np.errstate(invalid="ignore"):
            g = (f[1:dim + 1] - f[dim + 1:]) / (2.0 * h)
        g[~np.isfinite(g)] = 0.0  # a neighbour that failed (inf)
        return float(f[0]), g

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            lbfgsb(value_and_gradient, np.zeros(dim), maxcor=maxcor, maxiter=CYCLE_ITERATIONS,
                   callback=after_iteration)
    except _CycleEnd:
        pass
    return lowest


def polish_whitened(ev: Evaluator, x0: np.ndarray,
                    on_iteration: Callable[[], bool] | None = None, maxcor: int = 10) -> int:
    """Whitened cycles from ``x0`` (module docstring) with what ``ev`` has left; return the
    L-BFGS-B iterations made. ``on_iteration()`` runs after every iteration, as for
    :func:`~taskspace_fsmc.optimize._polish.polish_lbfgsb`; returning True stops."""
    return whitened_cycles(ev, x0, on_iteration, maxcor).iterations


class Ending(NamedTuple):
    """How :func:`whitened_cycles` ended: its iterations, and why it stopped: "plateau",
    "crawl", "failed" (a value of the Hessian stencil was not finite, or the coordinates
    singular), "patience" (cycles that did not improve) or "budget" (the budget or the
    callback)."""

    iterations: int
    reason: str


def whitened_cycles(ev: Evaluator, x0: np.ndarray,
                    on_iteration: Callable[[], bool] | None = None,
                    maxcor: int = 10) -> Ending:
    """:func:`polish_whitened`, with how it ended (:class:`Ending`)."""
    dim = x0.size
    iterations = 0

    def after_iteration(_yk: np.ndarray) -> None:
        nonlocal iterations
        iterations += 1
        if on_iteration is not None and on_iteration():
            raise _Stop

    L = np.diag(ev.high - ev.low)
    h = FIRST_STEP
    x = np.asarray(x0, dtype=float).copy()
    failures = crawls = 0
    reason = "patience"
    try:
        while failures < PATIENCE:
            f = _evaluate(ev, hessian_points(x, L, h))
            if not np.all(np.isfinite(f)):
                reason = "failed"
                break  # a failed point: no curvature to whiten by
            if np.all(f == f[0]):
                reason = "plateau"
                break  # a plateau: no curvature to whiten by
            g, H = hessian_from_values(f, dim, h)
            L_new = whitening(L, H)
            reached, x_new = _cycle(ev, x, L_new, GRADIENT_SHARE * h, maxcor, after_iteration)
            moved = float(np.linalg.norm(np.linalg.solve(L_new, x_new - x)))
            crawls = crawls + 1 if moved < CRAWL * newton_length(L, L_new, g) else 0
            if crawls == CRAWL_PATIENCE:
                reason = "crawl"
                break  # the quadratic model does not hold (a kink): the central phases go on
            if f[0] - reached > MIN_GAIN * max(1.0, abs(f[0])):
                failures = 0
                h = max(moved, 1e-12)
                L, x = L_new, x_new
            else:
                failures += 1
                h *= 0.1
    except _Stop:
        reason = "budget"
    except np.linalg.LinAlgError:
        reason = "failed"  # singular coordinates (a box of zero width in some coordinate)
    return Ending(iterations, reason)
