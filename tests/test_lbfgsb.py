"""The direct L-BFGS-B driver (taskspace_fsmc.optimize._lbfgsb) against scipy's minimize."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import Bounds, minimize

from taskspace_fsmc.optimize import _lbfgsb
from taskspace_fsmc.optimize._lbfgsb import lbfgsb

WEIGHTS = {n: 10.0 ** (6.0 * np.arange(n) / max(n - 1, 1)) for n in (3, 10, 20)}


def objective(n: int, rough: bool):
    w = WEIGHTS[n]

    def fg(x: np.ndarray) -> tuple[float, np.ndarray]:
        z = x - 0.3
        f = float(np.sum(w * z * z))
        if rough:  # gradients that do not fit: line-search failures and restarts
            f += 1e-9 * float(np.sum(np.cos(1e4 * x)))
        return f, 2.0 * w * z

    return fg


class _Enough(Exception):
    pass


def trace(run, fg, stop_after: int | None = None):
    """Every point ``run`` evaluated, and its iterations (the callback's calls)."""
    points: list[np.ndarray] = []
    iterations = [0]

    def f(x: np.ndarray):
        points.append(x.copy())
        return fg(x)

    def callback(_xk: np.ndarray) -> None:
        iterations[0] += 1
        if stop_after is not None and iterations[0] >= stop_after:
            raise _Enough

    try:
        run(f, callback)
    except _Enough:
        pass
    return points, iterations[0]


@pytest.mark.parametrize("n", [3, 10, 20])
@pytest.mark.parametrize("rough", [False, True])
@pytest.mark.parametrize("bounded", [False, True])
@pytest.mark.parametrize("maxcor", [10, 40])
@pytest.mark.parametrize("maxiter", [None, 7])
@pytest.mark.parametrize("stop_after", [None, 5])
def test_the_points_evaluated_are_minimizes(n, rough, bounded, maxcor, maxiter, stop_after):
    fg = objective(n, rough)
    x0 = np.full(n, 0.9) if bounded else np.zeros(n)
    box = (np.zeros(n), np.ones(n)) if bounded else None
    options = {"maxiter": 10**9 if maxiter is None else maxiter, "maxfun": 10**9, "ftol": 0.0,
               "gtol": 0.0, "maxcor": maxcor}
    ref = trace(lambda f, cb: minimize(f, x0, jac=True, method="L-BFGS-B", callback=cb,
                                       bounds=None if box is None else Bounds(*box),
                                       options=options), fg, stop_after)
    got = trace(lambda f, cb: lbfgsb(f, x0, maxcor=maxcor, bounds=box, maxiter=maxiter,
                                     callback=cb), fg, stop_after)
    assert got[1] == ref[1]
    assert len(got[0]) == len(ref[0]) > 2
    for p, q in zip(got[0], ref[0], strict=True):
        np.testing.assert_array_equal(p, q)


def test_the_compiled_routine_is_used():
    # a SciPy whose setulb changed its signature falls back to minimize (the test above
    # still holds then); on the SciPy this project pins, the direct path must be the one run
    assert _lbfgsb._SETULB is not None


def test_the_fallback_evaluates_the_same_points(monkeypatch):
    fg = objective(10, True)
    x0 = np.full(10, 0.9)
    box = (np.zeros(10), np.ones(10))
    direct = trace(lambda f, cb: lbfgsb(f, x0, maxcor=10, bounds=box, callback=cb), fg)
    monkeypatch.setattr(_lbfgsb, "_SETULB", None)
    fallback = trace(lambda f, cb: lbfgsb(f, x0, maxcor=10, bounds=box, callback=cb), fg)
    assert direct[1] == fallback[1]
    for p, q in zip(direct[0], fallback[0], strict=True):
        np.testing.assert_array_equal(p, q)
