"""The whitened end-game of the polish (taskspace_fsmc.optimize._whitened)."""

from __future__ import annotations

import numpy as np
import pytest
from box_evaluator import box_evaluator

from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.optimize import samba
from taskspace_fsmc.optimize._polish import polish_lbfgsb
from taskspace_fsmc.optimize._problem import Evaluator
from taskspace_fsmc.optimize._whitened import (
    hessian_from_values,
    hessian_points,
    newton_length,
    polish_whitened,
    whitening,
)

DIM = 10
ROTATION = np.linalg.qr(np.random.default_rng(3).standard_normal((DIM, DIM)))[0]
WEIGHTS = 10.0 ** (6.0 * np.arange(DIM) / (DIM - 1))  # condition 1e6
X_OPT = np.linspace(-2.0, 3.0, DIM)
F_OPT = 37.5  # an offset, as bbob's f_opt: rounding error grows with |f|


def t_osz(z: np.ndarray) -> np.ndarray:
    """bbob's oscillation of the coordinates (Hansen et al. 2009)."""
    with np.errstate(divide="ignore"):
        zh = np.where(z != 0.0, np.log(np.abs(z)), 0.0)
    c1 = np.where(z > 0.0, 10.0, 5.5)
    c2 = np.where(z > 0.0, 7.9, 3.1)
    return np.sign(z) * np.exp(zh + 0.049 * (np.sin(c1 * zh) + np.sin(c2 * zh)))


def distorted_ellipsoid(X: np.ndarray) -> np.ndarray:
    """bbob's rotated ellipsoid f10: a T_osz-distorted quadratic of condition 1e6."""
    z = t_osz((np.atleast_2d(X) - X_OPT) @ ROTATION.T)
    return F_OPT + np.sum(WEIGHTS * z * z, axis=-1)


def evaluator(fun, budget: int, calls: list | None = None) -> Evaluator:
    return box_evaluator(fun, budget, DIM, calls)


def near_optimum(gap: float) -> np.ndarray:
    """A point where the undistorted ellipsoid is ``gap`` above its minimum (flat side)."""
    step = ROTATION.T @ (np.ones(DIM) / np.sqrt(WEIGHTS))
    step *= np.sqrt(gap / float(np.sum(WEIGHTS * (ROTATION @ step) ** 2)))
    return X_OPT + step


def test_hessian_stencil_is_exact_on_a_quadratic_in_any_coordinates():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((4, 4))
    H = A @ A.T + np.eye(4)
    b = rng.standard_normal(4)

    def quadratic(X):
        return 0.5 * np.einsum("ni,ij,nj->n", X, H, X) + X @ b

    x = rng.standard_normal(4)
    L = rng.standard_normal((4, 4))
    h = 1e-3
    P = hessian_points(x, L, h)
    assert P.shape == (1 + 2 * 4 + 6, 4)
    g, Hy = hessian_from_values(quadratic(P), 4, h)
    np.testing.assert_allclose(Hy, L.T @ H @ L, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(g, L.T @ (H @ x + b), rtol=1e-6, atol=1e-6)


def test_whitening_turns_the_hessian_into_the_identity():
    rng = np.random.default_rng(1)
    V = np.linalg.qr(rng.standard_normal((5, 5)))[0]
    H = V @ np.diag([1e-4, 1.0, 3.0, 1e2, 1e6]) @ V.T
    L = np.diag([2.0, 1.0, 0.5, 1.0, 3.0])
    W = whitening(L, L.T @ H @ L)  # the Hessian in y, for x = x_s + L y
    np.testing.assert_allclose(W.T @ H @ W, np.eye(5), atol=1e-5)  # condition 1e10: rounding
    # a saddle is whitened by the absolute curvature; no curvature keeps the coordinates
    S = whitening(np.eye(2), np.diag([4.0, -1.0]))
    np.testing.assert_allclose(S @ S.T, np.diag([0.25, 1.0]), atol=1e-15)
    assert whitening(L, np.zeros((5, 5))) is L


def test_newton_length_is_the_whitened_distance_to_a_quadratic_minimum():
    rng = np.random.default_rng(2)
    V = np.linalg.qr(rng.standard_normal((4, 4)))[0]
    H = V @ np.diag([1e-2, 1.0, 1e2, 1e4]) @ V.T
    c = rng.standard_normal(4)

    def quadratic(X):
        D = X - c
        return 0.5 * np.einsum("ni,ij,nj->n", D, H, D)

    x, L, h = c + rng.standard_normal(4), np.diag([3.0, 1.0, 2.0, 0.5]), 1e-2
    g, Hy = hessian_from_values(quadratic(hessian_points(x, L, h)), 4, h)
    W = whitening(L, Hy)
    distance = np.linalg.norm(np.linalg.solve(W, x - c))
    assert newton_length(L, W, g) == pytest.approx(distance, rel=1e-5)


def test_end_game_reaches_the_minimum_of_a_distorted_ill_conditioned_quadratic():
    # where the L-BFGS-B polish in box units stops: 2,500 evaluations from f - f* = 1e-4
    x0 = near_optimum(1e-4)
    ev = evaluator(distorted_ellipsoid, 2_500)
    polish_whitened(ev, x0, maxcor=40)
    assert ev.best_cost - F_OPT < 1e-10
    plain = evaluator(distorted_ellipsoid, 2_500)
    polish_lbfgsb(plain, x0, maxcor=40, refine=3)
    assert plain.best_cost - F_OPT > 1e-8  # the problem the end-game solves


def test_every_batch_is_one_whole_stencil_inside_the_box():
    calls: list = []
    ev = evaluator(distorted_ellipsoid, 3_000, calls)
    iterations = polish_whitened(ev, near_optimum(1e-3), maxcor=40)
    assert iterations > 0
    sizes = {c.shape[0] for c in calls}
    assert sizes <= {1 + 2 * DIM + DIM * (DIM - 1) // 2, 2 * DIM + 1}
    assert all(np.all((c >= -5.0) & (c <= 5.0)) for c in calls)
    assert sum(c.shape[0] for c in calls) == ev.nfev <= 3_000


def test_a_plateau_ends_the_end_game_at_once_and_the_callback_stops_it():
    calls: list = []
    ev = evaluator(lambda X: np.full(len(X), 2.0), 5_000, calls)
    assert polish_whitened(ev, np.zeros(DIM)) == 0
    assert len(calls) == 1  # the Hessian stencil only
    ev = evaluator(distorted_ellipsoid, 5_000)
    seen = []
    polish_whitened(ev, near_optimum(1e-3), lambda: seen.append(1) or len(seen) >= 2)
    assert len(seen) == 2


def test_samba_default_reaches_the_target_on_the_distorted_ellipsoid():
    box = [(-5.0, 5.0)] * DIM
    errors = {}
    for whiten in (True, False):
        r = samba(distorted_ellipsoid, box, max_evals=10_000, seed=2, vectorized=True,
                  whiten=whiten)
        errors[whiten] = r.fun - F_OPT
    assert errors[True] < 1e-8
    assert errors[False] > 1e-8  # without the end-game it stops short (the near miss)


def test_whiten_is_validated():
    with pytest.raises(InvalidParameterError, match="whiten"):
        samba(distorted_ellipsoid, [(-5.0, 5.0)] * DIM, max_evals=500, vectorized=True,
              whiten="yes")  # type: ignore[arg-type]


def test_cycles_that_crawl_at_a_kink_hand_the_budget_back(monkeypatch):
    # an attractive sector (bbob f6 without T_osz): curvature 1e4 times larger on one side
    # of every axis through the minimum; the quadratic model fails at the kinks
    rotation = np.linalg.qr(np.random.default_rng(5).standard_normal((DIM, DIM)))[0]
    x_opt = np.linspace(-1.0, 1.0, DIM)

    def sector(X):
        z = (np.atleast_2d(X) - x_opt) @ rotation.T
        s = np.where(z * x_opt > 0.0, 100.0, 1.0)
        return np.sum((s * z) ** 2, axis=-1) ** 0.9

    x0 = x_opt + np.random.default_rng(1).standard_normal(DIM)
    used = {}
    for crawl in (0.1, 0.0):  # the default, and the rule off
        monkeypatch.setattr("taskspace_fsmc.optimize._whitened.CRAWL", crawl)
        ev = evaluator(sector, 20_000)
        polish_whitened(ev, x0, maxcor=40)
        assert ev.best_cost < sector(x0)[0]
        used[crawl] = ev.nfev
    assert used[0.1] < 5_000 < 10_000 < used[0.0]
