"""A local polish of the best point: L-BFGS-B on finite-difference gradients, batch by batch.

Population methods locate the basin of a good minimum quickly and then refine it slowly;
a quasi-Newton method does the opposite. SciPy's ``differential_evolution`` ends with an
L-BFGS-B polish for that reason (``polish=True``), and SAMBA does the same with a share of
its budget (see :func:`taskspace_fsmc.optimize.samba`).

Every function value L-BFGS-B asks for comes with a gradient, and the two are computed as
one batch: the point and its finite-difference stencil go to the objective together, so a
vectorised objective or an executor evaluates them at once (the tuner's rollouts run in
parallel). Two phases:

1. Forward differences (``dim + 1`` points per batch), step ``sqrt(eps) max(1, |x_j|)``
   taken inwards at an upper bound. Cheap, and accurate to about ``sqrt(eps)`` relative,
   which is enough until the iterate nears the minimum; there the line search fails
   (L-BFGS-B reports an abnormal line-search termination) and phase 2 starts from the best
   point seen.
2. Central differences (``2 dim + 1`` points), step ``eps^(1/3) max(1, |x_j|)`` clipped to
   the box (the quotient uses the clipped step): error ``O(h^2)``, so the iterate can go on
   to the precision of the objective itself.

3. ``refine`` more phases (SAMBA's restart rounds use them), each central as phase 2, from
   the best point, with a step :data:`REFINE_SHRINK` times the phase before's. Why: phase
   2's step, about ``6e-6 max(1, |x_j|)``, is far wider than the scale on which an
   ill-conditioned function must be resolved near its minimum (condition 1e6: a stiff
   coordinate is within 1e-7 of the optimum at f - f* = 1e-8), and on functions that are
   not quadratic there (bbob's T_osz oscillation, the different powers of f14) its
   gradients are too wrong to go on. The smaller steps cost rounding error instead
   (``eps |f| / h``), far below the gradients that matter at 1e-8. Measured on bbob 20-D,
   3 instances (docs/optimizers.md): discus f11 median 6.2e-05 -> 9.3e-09, different
   powers f14 4.6e-06 -> 4.4e-07 with three phases.

The polish stops when its share of the budget cannot pay for another batch, when the last
phase's line search fails as well, when the point's own value is not finite, or when the callback
asks for it. Nothing is random: the polish draws no random numbers.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import numpy as np

from taskspace_fsmc.optimize._lbfgsb import lbfgsb
from taskspace_fsmc.optimize._problem import Evaluator, into_box

__all__ = ["polish_lbfgsb"]

_EPS = float(np.finfo(float).eps)
_FORWARD_STEP = float(np.sqrt(_EPS))  # times max(1, |x_j|): phase 1's step
_CENTRAL_STEP = _EPS ** (1.0 / 3.0)  # phase 2's
#: step factor of each refinement phase (``refine``) against the phase before it
REFINE_SHRINK = 1e-2


class _StopPolish(Exception):
    """Internal: the polish ends here (budget, a non-finite value or the callback)."""


class _Stencil:
    """Function value and finite-difference gradient from one batch of evaluations."""

    def __init__(self, ev: Evaluator, central: bool, shrink: float = 1.0):
        self.ev = ev
        self.central = central
        self.low, self.high = ev.low, ev.high
        self.shrink = shrink  # the refinement phases' smaller steps (polish_lbfgsb's refine)
        self.lowest = np.inf  # the lowest value at a point of the phase (not its stencil)
        # flat positions of the moved coordinates in points()' rows: (j + 1, j), then
        # (j + 1 + dim, j) for the central steps down
        dim = self.low.size
        j = np.arange(dim)
        self.up = (j + 1) * dim + j
        self.down = (j + 1 + dim) * dim + j

    @property
    def batch_size(self) -> int:
        dim = self.low.size
        return 2 * dim + 1 if self.central else dim + 1

    def points(self, x: np.ndarray) -> np.ndarray:
        """Rows: ``x``, then ``x`` moved in coordinate j for j = 1..dim (central: up, then
        down), each moved coordinate clipped into the box."""
        return self._points(x)[0]

    def _points(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`points`, and the moved coordinates up and down (forward: ``x`` itself
        down), as written into the rows."""
        scale = self.shrink * np.maximum(1.0, np.abs(x))
        P = np.empty((self.batch_size, x.size))
        P[...] = x
        flat = P.reshape(-1)
        if not self.central:
            h = _FORWARD_STEP * scale
            np.negative(h, out=h, where=x + h > self.high)  # step inwards at the upper bound
            up = into_box(x + h, self.low, self.high)
            flat[self.up] = up
            return P, up, x
        h = _CENTRAL_STEP * scale
        up = into_box(x + h, self.low, self.high)
        down = into_box(x - h, self.low, self.high)
        flat[self.up] = up
        flat[self.down] = down
        return P, up, down

    def __call__(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        x = into_box(np.asarray(x, dtype=float), self.low, self.high)
        if self.ev.remaining < self.batch_size:
            raise _StopPolish
        P, up, down = self._points(x)
        cost, _ = self.ev.evaluate(P)
        f0 = float(cost[0])
        if not math.isfinite(f0):
            raise _StopPolish
        self.lowest = min(self.lowest, f0)
        dim = x.size
        f_up = cost[1:dim + 1]
        # forward differences: the point itself below
        f_down: np.ndarray | float = cost[dim + 1:] if self.central else f0
        step = up - down  # the coordinates as evaluated (the gathers from P's rows before)
        with np.errstate(invalid="ignore", divide="ignore"):
            g = (f_up - f_down) / step
        # a coordinate whose neighbour failed (inf) or whose box is narrower than the step
        finite = np.isfinite(g)
        if not np.logical_and.reduce(finite):  # ndarray.all without its wrapper
            g[~finite] = 0.0
        return f0, g


def polish_lbfgsb(ev: Evaluator, x0: np.ndarray,
                  on_iteration: Callable[[], bool] | None = None, maxcor: int = 10,
                  refine: int = 0, forward: bool = True, central: bool = True) -> int:
    """Polish from ``x0`` with the evaluations ``ev`` has left; return the iterations made.

    ``on_iteration()`` runs after every L-BFGS-B iteration; returning True stops the polish.
    The best point is whatever ``ev`` has seen best, so the polish can only improve it.
    ``maxcor``: L-BFGS-B's memory (SciPy's default 10; SAMBA's default variant uses more).
    ``refine``: phases after the two above, each central, from the best point, with a step
    ``REFINE_SHRINK`` times the one before (see :data:`REFINE_SHRINK`); the first of them
    that does not lower the value ends the polish.
    ``forward``, ``central``: run phase 1, and phase 2 with the refinements (SAMBA's rounds
    run the whitened end-game of :mod:`._whitened` between the two).
    """
    iterations = 0
    stopped = False

    def after_iteration(_xk: np.ndarray) -> None:
        nonlocal iterations, stopped
        iterations += 1
        if on_iteration is not None and on_iteration():
            stopped = True
            raise _StopPolish

    # L-BFGS-B starts from an identity Hessian, so it works in box units u = (x - low) / width:
    # a unit step means the same in every coordinate (gains of 100s beside widths of 0.1)
    low, width = ev.low, ev.high - ev.low
    unit_box = (np.zeros_like(low), np.ones_like(low))
    start = np.asarray(x0, dtype=float)
    phases = [(False, 1.0)] if forward else []
    if central:
        phases += [(True, 1.0)] + [(True, REFINE_SHRINK ** (k + 1)) for k in range(refine)]
    reached = np.inf
    for is_central, shrink in phases:
        stencil = _Stencil(ev, is_central, shrink)

        def in_box_units(u: np.ndarray, stencil: _Stencil = stencil) -> tuple[float, np.ndarray]:
            f, g = stencil(low + u * width)
            return f, g * width  # chain rule; the stencil's steps stay relative to x

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                lbfgsb(in_box_units, np.clip((start - low) / width, 0.0, 1.0), maxcor=maxcor,
                       bounds=unit_box, callback=after_iteration)
        except _StopPolish:
            if stopped or ev.remaining < stencil.batch_size:
                break
        if shrink < 1.0 and stencil.lowest >= reached:
            break  # a refinement phase that did not improve: the next one would not either
        reached = min(reached, stencil.lowest)
        start = ev.best_x.copy()
    return iterations
