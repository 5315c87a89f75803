"""What every optimizer here shares: bounds, seeds, budget-counting evaluation, the result.

Nothing in this module knows about robots. An objective is any callable ``fun(x) -> float``
on a 1-D array (or, with ``vectorized=True``, ``fun(X) -> (n,)`` on an ``(n, dim)`` array).

Determinism: every random number is drawn in the calling process from one
:class:`numpy.random.Generator`, in a fixed order, and candidate points are generated as a
whole batch before the batch is evaluated. The evaluation itself (serial, vectorized or
through ``executor.map``) draws nothing, so the same seed gives the same result whatever the
executor or number of workers.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
from scipy.optimize import Bounds

from taskspace_fsmc.errors import InvalidParameterError, ShapeError
from taskspace_fsmc.validation import check_int, check_real  # noqa: F401 (used here and by the optimizers)

__all__ = ["Executor", "OptimizeResult", "reflect_into_bounds"]


class Executor(Protocol):
    """Anything with an order-preserving ``map``: concurrent.futures executors, adapters."""

    def map(self, fn: Callable[..., Any], *iterables: Any) -> Any: ...


@dataclass(frozen=True)
class OptimizeResult:
    """Outcome of :func:`~taskspace_fsmc.optimize.samba` or :func:`~taskspace_fsmc.optimize.bat`.

    Attributes:
        x: Best point ever evaluated, shape ``(dim,)``, inside the bounds.
        fun: ``fun(x)`` exactly as the objective returned it (``inf`` only if no finite
            value was ever seen).
        nfev: Number of objective evaluations (never more than ``max_evals``).
        nit: Number of completed iterations (the initial population is iteration 0).
        message: Why the run stopped.
        success: True when the run ended on its budget or iteration limit, False when a
            callback stopped it.
        best_history: Best cost after each iteration, shape ``(nit + 1,)`` (entry 0 is the
            initial population); non-increasing.
        loudness_history: Mean loudness A of the swarm after each iteration.
        pulse_rate_history: Mean pulse rate r of the swarm after each iteration.
        pr1_history, pr2_history: SAMBA only: probability of modification 1 and 2 used in
            each iteration (entry 0 is the initial 0.5); empty for :func:`bat`.
        polish_nfev: SAMBA only: evaluations spent by the final local polish (0 if none).
    """

    x: np.ndarray
    fun: float
    nfev: int
    nit: int
    message: str
    success: bool
    best_history: np.ndarray = field(repr=False)
    loudness_history: np.ndarray = field(repr=False)
    pulse_rate_history: np.ndarray = field(repr=False)
    pr1_history: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    pr2_history: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    polish_nfev: int = 0


class BudgetExhausted(Exception):
    """Internal: the evaluation budget is spent; the run ends after this batch."""


def as_bounds(bounds: Bounds | Sequence[Sequence[float]]) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(low, high)`` float arrays from (low, high) pairs or ``scipy.optimize.Bounds``.

    Raises:
        ShapeError: pairs are not of shape ``(dim, 2)`` or Bounds arrays differ in shape.
        InvalidParameterError: a bound is not finite or ``low >= high``.
    """
    if isinstance(bounds, Bounds):
        low = np.atleast_1d(np.asarray(bounds.lb, dtype=float))
        high = np.atleast_1d(np.asarray(bounds.ub, dtype=float))
        if low.shape != high.shape or low.ndim != 1:
            raise ShapeError(
                f"Bounds lb and ub must be 1-D of one shape, got {low.shape} and {high.shape}"
            )
    else:
        try:
            arr = np.asarray(bounds, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InvalidParameterError(
                f"bounds must be a sequence of (low, high) pairs of numbers, got {bounds!r}"
            ) from exc
        if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] == 0:
            raise ShapeError(f"bounds must have shape (dim, 2) with dim >= 1, got {arr.shape}")
        low, high = arr[:, 0].copy(), arr[:, 1].copy()
    if low.size == 0:
        raise ShapeError("bounds must describe at least one dimension, got 0")
    bad = ~(np.isfinite(low) & np.isfinite(high))
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        raise InvalidParameterError(
            f"bounds must be finite, got ({low[j]}, {high[j]}) for dimension {j}"
        )
    bad = low >= high
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        raise InvalidParameterError(
            f"bounds need low < high, got ({low[j]}, {high[j]}) for dimension {j}"
        )
    with np.errstate(over="ignore"):
        bad = ~np.isfinite(high - low)
    if bad.any():  # sampling and reflection work with the width
        j = int(np.flatnonzero(bad)[0])
        raise InvalidParameterError(
            f"bounds need a width high - low below {np.finfo(float).max:.4g} (the largest "
            f"float), got ({low[j]}, {high[j]}) for dimension {j}"
        )
    return low, high


def as_generator(seed: int | np.random.Generator | None) -> np.random.Generator:
    """A Generator from an int, None (fresh entropy) or an existing Generator (used as is)."""
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is None or (isinstance(seed, numbers.Integral) and not isinstance(seed, bool)):
        if seed is not None and int(seed) < 0:
            raise InvalidParameterError(f"seed must be a non-negative int, got {seed}")
        return np.random.default_rng(seed)
    raise InvalidParameterError(
        f"seed must be an int, None or numpy.random.Generator, got {type(seed).__name__}"
    )


def reflect_into_bounds(
    x: np.ndarray, low: np.ndarray, high: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """Bring points back into the box without piling them on its faces.

    Rule, component by component: a coordinate below ``low`` is mirrored to
    ``2 low - x`` (above ``high``: ``2 high - x``); a coordinate that is still outside after
    that one reflection (it overshot by more than the box width) is replaced by a uniform
    draw in ``[low, high]``. Coordinates inside are untouched. A final clip only removes
    rounding error. ``rng`` is used once per call, for a full-size uniform array, so the
    stream of random numbers does not depend on how many coordinates left the box.

    Args:
        x: Points, shape ``(n, dim)`` (or ``(dim,)``).
        low, high: Bounds, shape ``(dim,)``, or repeated to the shape of ``x`` (the same
            result, computed faster).
        rng: Generator for the resampling draws.

    Returns:
        A new array of the shape of ``x`` inside ``[low, high]``.
    """
    x = np.asarray(x, dtype=float)
    return reflect_with_draws(x, np.asarray(low, dtype=float), np.asarray(high, dtype=float),
                              rng.random(x.shape))


def reflect_with_draws(x: np.ndarray, low: np.ndarray, high: np.ndarray,
                       draws: np.ndarray) -> np.ndarray:
    """:func:`reflect_into_bounds` with its uniform draws given (``draws``, the shape of the
    float array ``x``): the swarm takes them with the iteration's other draws in one call of
    the generator, the same numbers in the same order."""
    y = into_box(x, low, high)  # a new array; the coordinates inside keep their values
    flat = (y != x).reshape(-1).nonzero()[0]  # moved by the clip, or NaN
    if not flat.size:
        return y
    # the rule applied to the coordinates outside only (few of them, so the swarm's
    # iteration does not pay for the whole array); the same operations, value by value.
    # low and high: one bound per point and coordinate, per column, or one for all
    col = flat if low.size == x.size else flat % low.size
    lo, hi = low.take(col), high.take(col)
    out = x.reshape(-1).take(flat)
    # the mirrors at the lower and upper faces (lo + lo is 2 lo exactly, and cheaper)
    out = np.where(out < lo, (lo + lo) - out, out)
    out = np.where(out > hi, (hi + hi) - out, out)
    fresh = lo + draws.reshape(-1).take(flat) * (hi - lo)
    out = np.where((out >= lo) & (out <= hi), out, fresh)  # still outside, or not finite
    y.reshape(-1)[flat] = into_box(out, lo, hi)
    return y


class BoundRows:
    """``low`` and ``high`` repeated to the rows of a batch, from a cache grown to the largest
    batch asked for: NumPy compares and clips arrays of equal shapes several times faster than
    it broadcasts one row against many."""

    def __init__(self, low: np.ndarray, high: np.ndarray):
        self.low, self.high = low, high
        self._low = self._high = np.empty((0, low.size))

    def __call__(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(low, high), each ``(n, dim)`` (views of the cache: read, do not write)."""
        if self._low.shape[0] < n:
            self._low = np.tile(self.low, (n, 1))
            self._high = np.tile(self.high, (n, 1))
        return self._low[:n], self._high[:n]


def into_box(x: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """``np.clip(x, low, high)`` with two ufuncs: the same values, less call overhead (the
    optimizers clip a few times per iteration)."""
    return np.minimum(np.maximum(x, low), high)


def _raw_float(value: Any) -> float:
    """The objective's value as a float: a number, or an array holding one (SciPy allows
    both); anything else raises ShapeError."""
    try:
        return float(value)
    except (TypeError, ValueError):
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ShapeError(f"the objective must return a number, got {value!r}") from None
        if arr.size != 1:
            raise ShapeError(
                f"the objective must return a scalar, got an array of shape {arr.shape}"
            ) from None
        return float(arr.reshape(()))


class Evaluator:
    """Evaluates batches of points under a hard budget and remembers the best point.

    ``evaluate(X)`` evaluates at most ``max_evals - nfev`` rows of ``X`` (the first ones),
    returns costs for all rows (``inf`` for rows left out) and the number evaluated.
    Non-finite values count as ``+inf``. The best point keeps the raw value the objective
    returned, so ``result.fun == fun(result.x)``.
    """

    def __init__(
        self,
        fun: Callable[..., Any],
        low: np.ndarray,
        high: np.ndarray,
        max_evals: int,
        *,
        vectorized: bool,
        executor: Executor | None,
        args: tuple[Any, ...] = (),
    ):
        if not callable(fun):
            raise InvalidParameterError(f"fun must be callable, got {type(fun).__name__}")
        if executor is not None and not callable(getattr(executor, "map", None)):
            raise InvalidParameterError(
                f"executor must have a map(fn, iterable) method, got {type(executor).__name__}"
            )
        if vectorized and executor is not None:
            raise InvalidParameterError("give either vectorized=True or an executor, not both")
        self.fun = fun
        self.args = args
        self.low, self.high = low, high
        self.max_evals = max_evals
        self.vectorized = vectorized
        self.executor = executor
        self.nfev = 0
        self.best_x = (low + high) / 2.0
        self.best_cost = math.inf
        self.best_raw: float = math.inf
        self.has_best = False  # becomes True at the first evaluation
        self._bound_rows = BoundRows(self.low, self.high)  # see _outside

    @property
    def remaining(self) -> int:
        return self.max_evals - self.nfev

    def _values(self, X: np.ndarray) -> np.ndarray:
        """The objective's values at the rows of ``X`` as floats (non-finite ones kept)."""
        if self.vectorized:
            out = np.asarray(self.fun(X, *self.args), dtype=float)
            if out.shape not in ((X.shape[0],), (X.shape[0], 1)):
                raise ShapeError(
                    f"a vectorized objective must return shape ({X.shape[0]},) for "
                    f"{X.shape[0]} points, got {out.shape}"
                )
            return out.reshape(-1)
        rows = [X[i].copy() for i in range(X.shape[0])]
        if self.executor is None:
            raw = [self.fun(r, *self.args) for r in rows]
        elif self.args:
            raw = list(self.executor.map(self.fun, rows, *[[a] * len(rows) for a in self.args]))
        else:
            raw = list(self.executor.map(self.fun, rows))
        return np.array([_raw_float(v) for v in raw], dtype=float)

    def _outside(self, X: np.ndarray) -> bool:
        """Whether a row of ``X`` has a coordinate below ``low`` or above ``high``.

        Against the bounds repeated to the batch's shape (:class:`BoundRows`).
        """
        if X.ndim != 2 or X.shape[1] != self.low.size:
            return bool((X < self.low).any() or (X > self.high).any())
        low, high = self._bound_rows(X.shape[0])
        bad = np.less(X, low)
        bad |= np.greater(X, high)
        return bool(np.logical_or.reduce(bad, axis=None))

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, int]:
        """Costs of the rows of ``X`` (``inf`` for rows beyond the budget) and how many ran."""
        X = np.asarray(X, dtype=float)
        n = min(X.shape[0], max(self.max_evals - self.nfev, 0))
        costs = np.empty(X.shape[0])
        if n == 0:
            costs.fill(math.inf)
            return costs, 0
        Xn = X
        if n < X.shape[0]:
            costs[n:] = math.inf
            Xn = X[:n]
        if self._outside(Xn):  # a bug here, not user input
            raise RuntimeError("internal error: a point outside the bounds was to be evaluated")
        values = self._values(Xn)
        self.nfev += n
        # one array operation instead of a Python step per value: the batch's first lowest
        # cost is the point a value-by-value scan ("c < best") would keep
        costs_n = costs[:n]
        np.copyto(costs_n, values)
        finite = np.isfinite(values)
        # np.logical_and.reduce: ndarray.all's work without its Python wrapper
        if not np.logical_and.reduce(finite):  # the masked write only where it changes a value
            np.copyto(costs_n, math.inf, where=~finite)
        i = int(costs_n.argmin())
        if costs[i] < self.best_cost or not self.has_best:
            self.has_best = True
            self.best_cost = float(costs[i])
            self.best_raw = float(values[i])
            self.best_x = X[i].copy()
        return costs, n


class Tolerance:
    """The callback of a run with ``tol`` (samba, bat, random search): the user's callback,
    then the stall test; ``finish`` marks the result of a run it stopped."""

    def __init__(self, tol: float, window: int,
                 callback: Callable[[OptimizeResult], Any] | None):
        self.tol = check_real("tol", tol, 0.0, math.inf)
        self.window = check_int("tol_window", window, 1)
        self.callback = callback
        self.best: list[float] = []
        self.converged = False

    def __call__(self, intermediate: OptimizeResult) -> bool:
        if self.callback is not None and self.callback(intermediate) is True:
            return True
        self.best.append(float(intermediate.fun))
        if len(self.best) <= self.window:
            return False
        old, new = self.best[-1 - self.window], self.best[-1]
        self.converged = old - new <= self.tol * max(abs(old), 1e-300)
        return self.converged

    def finish(self, result: OptimizeResult) -> OptimizeResult:
        if not self.converged:
            return result
        return replace(result, success=True, message=(
            f"converged: the best cost improved by at most tol={self.tol:g} relative over "
            f"{self.window} iterations ({result.message})"))
