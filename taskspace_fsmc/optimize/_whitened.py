"""The end-game of the polish: L-BFGS-B again, in coordinates whitened by a local Hessian.

Why: near the minimum of an ill-conditioned function the polish of :mod:`._polish` takes
finite-difference steps of one size in every coordinate, so in the flat directions its
gradients are rounding noise while in the stiff ones the step is wider than the scale the
minimum must be resolved on; and on a distorted quadratic (bbob's T_osz) L-BFGS-B's own
curvature pairs stay poor, so it converges only linearly and stalls near 1e-6..1e-7
(rotated ellipsoid f10, discus f11 in 10-D). Whitening fixes the scale: with ``H`` the
Hessian at the stall and ``x = x_s + L y``, ``L L^T = H^-1``, the function is about
``f_s + g.y + |y|^2 / 2`` in ``y``; one step size fits every direction and L-BFGS-B sees a
well-conditioned problem.

One cycle:

1. The Hessian in the current coordinates ``y`` (:func:`hessian_points`,
   :func:`hessian_from_values`): one batch of ``1 + 2 dim + dim (dim - 1) / 2`` points,
   ``x``, ``x +- h L e_i`` and ``x + h L (e_i + e_j)``; central second differences on the
   diagonal, forward mixed differences off it. The step ``h`` is the distance the cycle
   before moved (in its whitened units), so the curvature is taken on the scale that is
   left to resolve; the first cycle, in box units, uses :data:`FIRST_STEP`.
2. New coordinates (:func:`whitening`): ``L <- L V |Lambda|^(-1/2)`` from the
   eigendecomposition of that Hessian (absolute eigenvalues, floored: a saddle or noise in
   one direction must not give an infinite step).
3. L-BFGS-B on ``y -> f(x_s + L y)`` (unbounded; a point outside the box is clipped into
   it) with central-difference gradients of step :data:`GRADIENT_SHARE` times ``h`` (one
   batch of ``2 dim + 1`` points each), until its line search fails.

Cycles repeat from the best point until one does not lower the value by more than
:data:`MIN_GAIN` relative (or the budget cannot pay for a Hessian). Nothing is random.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable

import numpy as np
from scipy.optimize import minimize

from taskspace_fsmc.optimize._problem import Evaluator, into_box

__all__ = ["hessian_from_values", "hessian_points", "polish_whitened", "whitening"]

#: the first cycle's Hessian step, in box units (the polish stalls at f - f* ~ 1e-6)
FIRST_STEP = float(__import__("os").environ.get("WFIRST", "1e-4"))
#: the gradient's step against the Hessian's (central differences: error (h/r)^2)
GRADIENT_SHARE = 1e-2
#: an eigenvalue below this share of the largest is taken as this share (noise, saddles)
EIGEN_FLOOR = 1e-12
#: a cycle must lower the value by more than this relative to |f| for the next one to run
MIN_GAIN = 1e-13


import os
_DEBUG = bool(os.environ.get('WDEBUG'))


class _Stop(Exception):
    """Internal: the budget cannot pay for the next batch, or the callback asked to stop."""


def hessian_points(x: np.ndarray, L: np.ndarray, h: float) -> np.ndarray:
    """Rows: ``x``, ``x + h L e_i`` (i = 1..dim), ``x - h L e_i``, then ``x + h L (e_i +
    e_j)`` for i < j in row-major order."""
    dim = x.size
    steps = h * L.T  # row i: the step along coordinate i of y
    i, j = np.triu_indices(dim, 1)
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
    """``L V |Lambda|^(-1/2)`` for ``H = V Lambda V^T`` (eigenvalues floored, see
    :data:`EIGEN_FLOOR`): coordinates in which ``H`` becomes the identity."""
    lam, V = np.linalg.eigh(0.5 * (H + H.T))
    lam = np.abs(lam)
    top = float(lam.max()) if lam.size else 0.0
    if not math.isfinite(top) or top <= 0.0:
        return L  # no curvature to whiten by: keep the coordinates
    lam = np.maximum(lam, EIGEN_FLOOR * top)
    return (L @ V) / np.sqrt(lam)


def _evaluate(ev: Evaluator, P: np.ndarray) -> np.ndarray:
    if ev.remaining < P.shape[0]:
        raise _Stop
    P = into_box(P, ev.low, ev.high)
    cost, _ = ev.evaluate(P)
    return cost


def _cycle_lbfgsb(ev: Evaluator, x0: np.ndarray, L: np.ndarray, h: float, maxcor: int,
                  after_iteration: Callable[[np.ndarray], None]) -> None:
    """L-BFGS-B on ``y -> f(x0 + L y)`` from y = 0, central gradients of step ``h``."""
    dim = x0.size

    def value_and_gradient(y: np.ndarray) -> tuple[float, np.ndarray]:
        x = x0 + L @ y
        f = _evaluate(ev, hessian_points(x, L, h)[:2 * dim + 1])
        if not math.isfinite(f[0]):
            raise _Stop
        g = (f[1:dim + 1] - f[dim + 1:]) / (2.0 * h)
        g[~np.isfinite(g)] = 0.0
        return float(f[0]), g

    options = {"maxiter": int(os.environ.get("WITER", 10**9)), "maxfun": 10**9, "ftol": 0.0, "gtol": 0.0, "maxcor": maxcor}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        minimize(value_and_gradient, np.zeros(dim), jac=True, method="L-BFGS-B",
                 callback=after_iteration, options=options)


def polish_whitened(ev: Evaluator, x0: np.ndarray,
                    on_iteration: Callable[[], bool] | None = None, maxcor: int = 10,
                    patience: int = int(os.environ.get("WPAT", 2))) -> int:
    """Whitened cycles from ``x0`` (module docstring) with what ``ev`` has left; return the
    L-BFGS-B iterations made. ``on_iteration()`` as for
    :func:`~taskspace_fsmc.optimize._polish.polish_lbfgsb` (True stops)."""
    dim = x0.size
    iterations = 0
    stopped = False

    def after_iteration(_yk: np.ndarray) -> None:
        nonlocal iterations, stopped
        iterations += 1
        if on_iteration is not None and on_iteration():
            stopped = True
            raise _Stop

    L = np.diag(ev.high - ev.low)  # box units to start with, as the polish before
    h = FIRST_STEP
    x = np.asarray(x0, dtype=float).copy()
    failures = 0
    while True:
        before = ev.best_cost
        try:
            f = _evaluate(ev, hessian_points(x, L, h))
            if not np.all(np.isfinite(f)):
                break
            L_new = whitening(L, hessian_from_values(f, dim, h)[1])
            _cycle_lbfgsb(ev, x, L_new, GRADIENT_SHARE * h, maxcor, after_iteration)
        except _Stop:
            break
        if before - ev.best_cost > MIN_GAIN * max(1.0, abs(before)):
            failures = 0
            L = L_new
            h = max(float(np.linalg.norm(np.linalg.solve(L, ev.best_x - x))), 1e-12)
            x = ev.best_x.copy()
        else:
            failures += 1
            if failures > patience:
                break
            h *= 0.1
        if _DEBUG: print('cycle', ev.nfev, ev.best_cost, h, iterations, failures)
    return iterations
