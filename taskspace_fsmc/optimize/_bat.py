"""Yang's bat algorithm (BA, 2010): the baseline that SAMBA improves on.

One iteration, for every bat i (all N candidates form one batch, evaluated together):

1. Frequency and velocity, eq. (43) of the paper:
   ``f_i = f_min + phi (f_max - f_min)``, ``v_i <- v_i + f_i (gbest - x_i)``,
   candidate ``x_i + v_i``. This is the paper's sign (a pull toward the best bat). Yang's
   text writes ``v_i <- v_i + (x_i - gbest) f_i`` with ``x_i + v_i``, a push away from the
   best that is linearly unstable (an eigenvalue above 1); with v flipped and ``x_i - v_i``
   it is the paper's form.
2. Local random walk, eq. (44), taken when ``rand > r_i``: ``gbest + eps * A_mean * s *
   (high - low)`` with ``eps`` uniform in [-1, 1] per coordinate, ``A_mean`` the mean
   loudness and ``s = walk_scale``. Scaling by the bound widths keeps one step size
   meaningful on any box. (SAMBA can scale by the swarm's spread instead and keep the
   velocity of a rejected bat; :func:`bat` keeps Yang's choices.)
3. Bounds: :func:`~taskspace_fsmc.optimize._problem.reflect_into_bounds` (mirror at the
   face; resample uniformly if the mirror image is still outside). Nothing is evaluated
   outside the box and bats do not pile up on its faces. Velocities are left as they are.
4. Acceptance, eq. (45) as every implementation reads it: bat i moves to its candidate
   when ``rand < A_i`` and ``f(candidate) <= f(x_i)``; then, eq. (46),
   ``A_i <- alpha A_i`` and ``r_i = r0 (1 - exp(-gamma t))`` (t: iteration, from 1).
5. The global best is updated from every evaluation, accepted or not.

Initial state: positions uniform in the box, ``v = 0``, ``A_i = A0``, ``r_i = r0``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import Bounds

from taskspace_fsmc.errors import InvalidParameterError, ShapeError
from taskspace_fsmc.optimize._problem import (
    BoundRows,
    Evaluator,
    Executor,
    OptimizeResult,
    Tolerance,
    as_bounds,
    as_generator,
    check_int,
    check_real,
    reflect_with_draws,
)

__all__ = ["bat", "loudness_update", "pulse_rate"]

Callback = Callable[[OptimizeResult], Any]


def loudness_update(loudness: np.ndarray | float, alpha: np.ndarray | float) -> np.ndarray:
    """Eq. (46), first half: ``A_i <- alpha A_i`` (applied when bat i accepts a move)."""
    return np.asarray(alpha, dtype=float) * np.asarray(loudness, dtype=float)


def pulse_rate(r0: np.ndarray | float, gamma: float, t: int) -> np.ndarray:
    """Eq. (46), second half: ``r_i(t+1) = r_i(0) (1 - exp(-gamma t))``."""
    return np.asarray(r0, dtype=float) * (1.0 - math.exp(-gamma * t))


@dataclass(frozen=True)
class BatParameters:
    """The bat algorithm's own parameters, validated on construction (see :func:`bat`)."""

    f_min: float = 0.0
    f_max: float = 2.0
    loudness: float = 1.0
    pulse_rate: float = 0.5
    alpha: float = 0.9
    gamma: float = 0.9
    walk_scale: float = 0.1

    def __post_init__(self) -> None:
        f_min = check_real("f_min", self.f_min)
        f_max = check_real("f_max", self.f_max)
        if f_max < f_min:
            raise InvalidParameterError(f"need f_min <= f_max, got f_min={f_min}, f_max={f_max}")
        check_real("loudness", self.loudness, 0.0, low_open=True)
        check_real("pulse_rate", self.pulse_rate, 0.0, 1.0)
        check_real("alpha", self.alpha, 0.0, 1.0, low_open=True)
        check_real("gamma", self.gamma, 0.0, low_open=True)
        check_real("walk_scale", self.walk_scale, 0.0, low_open=True)


class _Swarm:
    """State and moves common to BA and SAMBA; every draw comes from ``rng`` in order."""

    def __init__(
        self,
        ev: Evaluator,
        rng: np.random.Generator,
        population: int,
        params: BatParameters,
        x0: np.ndarray | None,
    ):
        self.ev, self.rng = ev, rng
        self.low, self.high = ev.low, ev.high
        self.width = ev.high - ev.low
        # walk_matrix works in box units, so a box 1e265 wide does not overflow the
        # covariance to inf
        self.box_scale = np.where(self.width > 0.0, self.width, 1.0)
        # the bounds repeated for a whole batch (N moves, up to 2 N children)
        self.bound_rows = BoundRows(self.low, self.high)
        self.n = population
        self.dim = self.low.size
        self.f_min, self.f_max = params.f_min, params.f_max
        self.r0, self.alpha, self.gamma = params.pulse_rate, params.alpha, params.gamma
        self.walk_scale = params.walk_scale
        self.walk = "width"  # SAMBA may set "spread" or "distance" (see samba's docstring)
        self.velocity = "always"  # SAMBA may set "accepted" (see samba's docstring)
        self.X = self.low + rng.random((population, self.dim)) * self.width
        if x0 is not None:
            self.X[0] = x0
        self.V = np.zeros_like(self.X)
        self.A = np.full(population, params.loudness)
        self.r = np.full(population, params.pulse_rate)
        self.cost, _ = ev.evaluate(self.X)
        self.t = 0

    def accept(self, idx: np.ndarray, cand: np.ndarray, cand_cost: np.ndarray,
               evaluated: np.ndarray | None, alpha: np.ndarray,
               draws: np.ndarray | None = None) -> np.ndarray:
        """Eqs. (45)-(46) for bats ``idx`` with candidates ``cand``; returns the accept mask.
        ``draws``: the test's uniform numbers, if the caller took them already."""
        ok = (self.rng.random(idx.size) if draws is None else draws) < self.A.take(idx)
        ok &= cand_cost <= self.cost.take(idx)
        if evaluated is not None:  # None: every candidate was evaluated
            ok &= evaluated
        acc = idx[ok]
        self.X[acc] = cand[ok]
        self.cost[acc] = cand_cost[ok]
        self.A[acc] = loudness_update(self.A[acc], alpha[ok])
        self.r[acc] = pulse_rate(self.r0, self.gamma, self.t)
        return ok

    def accept_all(self, cand: np.ndarray, cand_cost: np.ndarray, n_done: int,
                   alpha: np.ndarray, draws: np.ndarray | None = None) -> np.ndarray:
        """:meth:`accept` for every bat (``cand[i]`` is bat i's), the first ``n_done``
        evaluated: the same draws and updates, as masked in-place writes instead of
        gathers and scatters. ``draws``: the acceptance test's N uniform numbers, if the
        caller took them already (:meth:`bat_move`)."""
        ok = (self.rng.random(self.n) if draws is None else draws) < self.A
        ok &= cand_cost <= self.cost
        if n_done < self.n:
            ok[n_done:] = False
        np.copyto(self.X, cand, where=ok[:, None])
        np.copyto(self.cost, cand_cost, where=ok)
        np.multiply(alpha, self.A, out=self.A, where=ok)  # loudness_update, in place
        # pulse_rate's product, as a scalar (the same double)
        np.copyto(self.r, self.r0 * (1.0 - math.exp(-self.gamma * self.t)), where=ok)
        return ok

    def walk_extent(self) -> np.ndarray:
        """Per-coordinate extent of the walk (44), before ``A_mean * walk_scale``.

        ``"width"``: the bound widths, shape ``(dim,)``. ``"spread"``: the population's
        standard deviation per coordinate, shape ``(dim,)``. ``"distance"``: each bat's
        ``|x_i - gbest|`` per coordinate, shape ``(N, dim)``.
        """
        if self.walk == "spread":
            return _column_std(self.X)
        if self.walk == "distance":
            return np.abs(self.X - self.ev.best_x)
        return self.width

    def walk_matrix(self) -> np.ndarray:
        """``walk="covariance"``: a square root ``L`` of the population's covariance.

        ``L = V sqrt(Lambda)`` from the eigendecomposition of ``cov(X)`` (divided by N, as
        the spread's standard deviation), so ``L eps`` has, per coordinate, the spread of
        the "spread" walk and, across coordinates, the swarm's own correlations: the walk
        follows a rotated or ill-conditioned valley instead of the coordinate axes.
        """
        scale = self.box_scale
        # np.cov(X / scale, rowvar=False, bias=True)'s steps, bit for bit, without its checks
        # (Zt.mean(axis=1) is its sum divided by the count, as here)
        Zt = (self.X / scale).T
        Zt = Zt - (np.add.reduce(Zt, axis=1) / self.n)[:, None]
        C = np.dot(Zt, Zt.T) * (1 / self.n)  # np.true_divide(1, n): the same double
        # a degenerate swarm: fall back to the box's axes (ndarray.all without its wrapper)
        if not np.logical_and.reduce(np.isfinite(C), axis=None):
            return np.diag(self.width)
        lam, V = np.linalg.eigh(C)
        return scale[:, None] * (V * np.sqrt(np.maximum(lam, 0.0)))

    def bat_move(self, alpha: np.ndarray) -> None:
        """Eqs. (43)-(46) for every bat: one batch of N evaluations."""
        gbest, n, nd = self.ev.best_x, self.n, self.n * self.dim
        # the iteration's draws in one call, in the order of the calls they replace:
        # frequencies, walk choices, eps, reflect_into_bounds' draws, the acceptance test's
        u = self.rng.random(3 * n + 2 * nd)
        f = self.f_min + (self.f_max - self.f_min) * u[:n]
        v_new = gbest - self.X
        v_new *= f[:, None]
        v_new += self.V  # V + f (gbest - X), each product and sum as written
        if self.velocity == "always":
            self.V = v_new
        walk = u[n:2 * n] > self.r
        # rng.uniform(-1, 1) is -1 + 2 u: the doubling is exact, so 2 u - 1 is the same double
        eps = u[2 * n:2 * n + nd].reshape(n, self.dim) * 2.0
        eps -= 1.0
        # np.mean's arithmetic (sum / count) without its Python wrapper
        size = float(np.add.reduce(self.A) / self.n) * self.walk_scale
        if self.walk == "covariance":  # SAMBA's rotation-invariant walk (samba's docstring)
            step = eps @ (size * self.walk_matrix()).T
        else:
            step = eps * (size * self.walk_extent())
        step += gbest
        cand = self.X + v_new  # the flight, then the walkers' rows replaced
        np.copyto(cand, step, where=walk[:, None])
        cand = reflect_with_draws(cand, *self.bound_rows(n),
                                  u[2 * n + nd:2 * n + 2 * nd].reshape(n, self.dim))
        cost, n_done = self.ev.evaluate(cand)
        ok = self.accept_all(cand, cost, n_done, alpha, u[2 * n + 2 * nd:])
        if self.velocity == "accepted":
            np.copyto(self.V, v_new, where=ok[:, None])


def _column_std(X: np.ndarray) -> np.ndarray:
    """``np.std(X, axis=0)`` with its own ufunc steps (sum / count for the mean, squared
    deviations, sum / count, square root), bit for bit, without its Python wrapper."""
    n = X.shape[0]
    dev = X - np.add.reduce(X, axis=0, keepdims=True) / n
    np.square(dev, out=dev)
    var = np.add.reduce(dev, axis=0) / n
    return np.sqrt(var, out=var)


def prepare(
    fun: Callable[..., Any],
    bounds: Bounds | Sequence[Sequence[float]],
    *,
    max_evals: int,
    population: int,
    max_iter: int | None,
    seed: int | np.random.Generator | None,
    callback: Callback | None,
    vectorized: bool,
    executor: Executor | None,
    x0: Any,
    args: tuple[Any, ...],
) -> tuple[Evaluator, np.random.Generator, np.ndarray | None]:
    """Validate what BA and SAMBA share; return the evaluator, the generator and ``x0``."""
    low, high = as_bounds(bounds)
    check_int("max_evals", max_evals, 1)
    check_int("population", population, 4)
    if max_iter is not None:
        check_int("max_iter", max_iter, 1)
    if callback is not None and not callable(callback):
        raise InvalidParameterError(f"callback must be callable, got {type(callback).__name__}")
    if x0 is not None:
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != low.shape:
            raise ShapeError(f"x0 must have shape {low.shape} to match bounds, got {x0.shape}")
        if not np.all((x0 >= low) & (x0 <= high)):
            raise InvalidParameterError(f"x0 must lie inside the bounds, got {x0}")
    if not isinstance(vectorized, bool):
        raise InvalidParameterError(f"vectorized must be True or False, got {vectorized!r}")
    ev = Evaluator(fun, low, high, max_evals, vectorized=vectorized, executor=executor,
                   args=tuple(args))
    return ev, as_generator(seed), x0


class History:
    """Per-iteration records, turned into arrays for the result."""

    def __init__(self) -> None:
        self.rows: dict[str, list[float]] = {"best": [], "A": [], "r": [], "pr1": [], "pr2": []}

    def record(self, sw: _Swarm, pr: np.ndarray | None = None) -> None:
        self.rows["best"].append(sw.ev.best_cost)
        # sum / size is np.mean's arithmetic, without its Python wrapper
        self.rows["A"].append(float(np.add.reduce(sw.A) / sw.n))
        self.rows["r"].append(float(np.add.reduce(sw.r) / sw.n))
        if pr is not None:
            self.rows["pr1"].append(float(pr[0]))
            self.rows["pr2"].append(float(pr[1]))

    def result(self, sw: _Swarm, message: str, success: bool) -> OptimizeResult:
        ev = sw.ev
        return OptimizeResult(
            x=ev.best_x.copy(), fun=ev.best_raw, nfev=ev.nfev, nit=sw.t, message=message,
            success=success,
            best_history=np.array(self.rows["best"]),
            loudness_history=np.array(self.rows["A"]),
            pulse_rate_history=np.array(self.rows["r"]),
            pr1_history=np.array(self.rows["pr1"]),
            pr2_history=np.array(self.rows["pr2"]),
        )


def run_loop(sw: _Swarm, hist: History, step: Callable[[], np.ndarray | None],
             max_iter: int | None, callback: Callback | None) -> OptimizeResult:
    """Iterate ``step`` until the budget, ``max_iter`` or the callback stops the run."""
    while True:
        if sw.ev.remaining <= 0:
            return hist.result(sw, "maximum number of function evaluations reached", True)
        if max_iter is not None and sw.t >= max_iter:
            return hist.result(sw, "maximum number of iterations reached", True)
        sw.t += 1
        pr = step()
        hist.record(sw, pr)
        if callback is not None and callback(hist.result(sw, "in progress", True)) is True:
            return hist.result(sw, "stopped by the callback (it returned True)", False)


def bat(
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
    f_min: float = 0.0,
    f_max: float = 2.0,
    loudness: float = 1.0,
    pulse_rate: float = 0.5,
    alpha: float = 0.9,
    gamma: float = 0.9,
    walk_scale: float = 0.1,
    tol: float | None = None,
    tol_window: int = 20,
) -> OptimizeResult:
    """Minimise ``fun`` over a box with Yang's bat algorithm (see the module docstring).

    Args:
        fun: Objective ``fun(x, *args) -> float`` for ``x`` of shape ``(dim,)``; with
            ``vectorized=True``, ``fun(X, *args) -> (n,)`` for ``X`` of shape ``(n, dim)``.
            NaN and infinite values are treated as ``+inf``.
        bounds: ``(low, high)`` pairs, one per dimension, or ``scipy.optimize.Bounds``;
            finite with ``low < high``.
        max_evals: Hard cap on evaluations, initial population included; the last batch is
            truncated to fit.
        population: Number of bats N (>= 4).
        max_iter: Optional cap on iterations (None: only the budget counts).
        seed: int, None or a ``numpy.random.Generator`` (used as is, not copied).
        callback: ``callback(intermediate_result)`` after every iteration; returning True
            stops the run.
        vectorized: Evaluate each batch with one call on an ``(n, dim)`` array.
        executor: An object with ``map(fn, iterable)`` (e.g. a concurrent.futures executor)
            to evaluate each batch; results do not depend on it.
        x0: Optional starting point (inside the bounds) that replaces the first bat.
        args: Extra positional arguments for ``fun``.
        f_min, f_max: Frequency range of eq. (43). Default 0 and 2 (Yang's code).
        loudness: Initial loudness A0 (> 0). Default 1 (Yang 2010).
        pulse_rate: Initial and limit pulse rate r0 in [0, 1]. Default 0.5.
        alpha: Loudness decay of eq. (46) in (0, 1]. Default 0.9 (Yang 2010).
        gamma: Pulse-rate growth of eq. (46) (> 0). Default 0.9 (Yang 2010).
        walk_scale: Step of the local walk (44) as a fraction of the bound widths, before
            the factor ``A_mean``. Default 0.1.
        tol, tol_window: an early stop, as :func:`~taskspace_fsmc.optimize.samba`'s: the run
            ends once the best cost improved by at most ``tol`` (relative) over the last
            ``tol_window`` iterations; None (default): only the budget ends it.

    Returns:
        :class:`OptimizeResult`; ``pr1_history`` and ``pr2_history`` are empty.

    Raises:
        InvalidParameterError: bad bounds, budget, population or algorithm parameter.
        ShapeError: bounds, ``x0`` or a vectorized objective's output of the wrong shape.
    """
    params = BatParameters(f_min, f_max, loudness, pulse_rate, alpha, gamma, walk_scale)
    ev, rng, x0 = prepare(fun, bounds, max_evals=max_evals, population=population,
                          max_iter=max_iter, seed=seed, callback=callback, vectorized=vectorized,
                          executor=executor, x0=x0, args=args)
    stop = None if tol is None else Tolerance(tol, tol_window, callback)
    sw = _Swarm(ev, rng, population, params, x0)
    hist = History()
    hist.record(sw)
    alphas = np.full(population, sw.alpha)

    def step() -> None:
        sw.bat_move(alphas)

    result = run_loop(sw, hist, step, max_iter, callback if stop is None else stop)
    return result if stop is None else stop.finish(result)
