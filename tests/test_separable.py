"""The separability test and the coordinate-wise search (taskspace_fsmc.optimize._separable)."""

from __future__ import annotations

import numpy as np
import pytest
from box_evaluator import box_evaluator

from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.optimize import samba
from taskspace_fsmc.optimize._separable import (
    coordinate_search,
    coordinate_search_cost,
    is_separable,
    separability_test_cost,
)

DIM = 8
X_OPT = np.linspace(-3.7, 2.9, DIM)
#: bbob f3's conditioning (Lambda^10) and an asymmetric scale as in Bueche-Rastrigin f4
#: (whose steep side reaches 31.6): basins from 0.01 to 1 wide in x. With 20 or more, the
#: lowest grid sample of a steep coordinate is not in the optimum's basin, and a search
#: that refines only it ends one local minimum off (0.995)
SCALE = 10.0 ** (0.5 * np.arange(DIM) / (DIM - 1))
STEEP = np.where(np.arange(DIM) % 2 == 0, 30.0, 1.0)
ROTATION = np.linalg.qr(np.random.default_rng(3).standard_normal((DIM, DIM)))[0]


def rastrigin(z: np.ndarray) -> np.ndarray:
    return np.sum(10.0 * (1.0 - np.cos(2.0 * np.pi * z)) + z * z, axis=1)


def separable_rastrigin(X: np.ndarray) -> np.ndarray:
    """Separable, 100 at X_OPT, local minima about 1 apart in value; the positive side of
    every other coordinate 30 times steeper."""
    d = np.atleast_2d(X) - X_OPT
    return rastrigin(d * SCALE * np.where(d > 0.0, STEEP, 1.0)) + 100.0


def rotated_rastrigin(X: np.ndarray) -> np.ndarray:
    return rastrigin(((np.atleast_2d(X) - X_OPT) @ ROTATION.T) * SCALE) + 100.0


def test_the_test_tells_a_separable_function_from_a_rotated_one_at_four_evaluations():
    rng = np.random.default_rng(0)
    for x in rng.uniform(-5.0, 5.0, (5, DIM)):
        ev = box_evaluator(separable_rastrigin, 10_000, DIM)
        assert is_separable(ev, x)
        assert ev.nfev == separability_test_cost(DIM)  # every pair checked
        ev = box_evaluator(rotated_rastrigin, 10_000, DIM)
        assert not is_separable(ev, x)
        assert ev.nfev == 4  # the first pair fails it
    # coupled in one pair only (not the first one checked): the full check finds it
    def one_pair(X):
        X = np.atleast_2d(X)
        return separable_rastrigin(X) + 0.01 * X[:, 2] * X[:, 3]

    assert not is_separable(box_evaluator(one_pair, 10_000, DIM), X_OPT + 0.5)
    # a flat function says nothing, a non-finite value neither, nor a budget that
    # cannot pay for the whole test
    assert not is_separable(box_evaluator(lambda X: np.ones(len(X)), 10_000, DIM), X_OPT)
    assert not is_separable(box_evaluator(lambda X: np.full(len(X), np.inf), 10_000, DIM),
                            X_OPT)
    ev = box_evaluator(separable_rastrigin, separability_test_cost(DIM) - 1, DIM)
    assert not is_separable(ev, X_OPT) and ev.nfev == 0


def test_the_coordinate_search_finds_the_global_basin_of_a_separable_rastrigin():
    rng = np.random.default_rng(1)
    for x in rng.uniform(-5.0, 5.0, (5, DIM)):
        calls: list = []
        ev = box_evaluator(separable_rastrigin, 100_000, DIM, calls)
        point = coordinate_search(ev, x)
        assert point is not None
        assert ev.nfev == coordinate_search_cost(DIM) + 1
        # the nearest other local minimum is about 1 above the global one
        assert separable_rastrigin(point)[0] - 100.0 < 1e-3
        assert ev.best_cost - 100.0 < 1e-3
    assert coordinate_search(box_evaluator(separable_rastrigin, coordinate_search_cost(DIM),
                                           DIM), X_OPT) is None
    # the callback is asked after each batch and can stop the search
    ev = box_evaluator(separable_rastrigin, 100_000, DIM)
    assert coordinate_search(ev, X_OPT + 1.0, lambda: True) is None


def test_samba_solves_a_separable_rastrigin_with_the_search_and_not_without_it():
    bounds = [(-5.0, 5.0)] * DIM
    on, off = [], []
    for seed in range(3):
        kw = {"max_evals": 1_000 * DIM, "seed": seed, "vectorized": True}
        on.append(samba(separable_rastrigin, bounds, **kw).fun - 100.0)
        off.append(samba(separable_rastrigin, bounds, separable=False, **kw).fun - 100.0)
    assert max(on) < 1e-8
    assert min(off) > 0.5  # without it: a local minimum
    with pytest.raises(InvalidParameterError, match="separable must be True or False"):
        samba(separable_rastrigin, bounds, separable=1, max_evals=1_000, vectorized=True)


def test_the_search_costs_a_rotated_function_four_evaluations_and_a_short_run_nothing():
    bounds = [(-5.0, 5.0)] * DIM
    kw = {"max_evals": 1_000 * DIM, "seed": 0, "vectorized": True, "max_iter": None}
    seen: dict[bool, list[int]] = {True: [], False: []}
    for flag in (True, False):
        def counted(X, flag=flag):
            seen[flag].append(len(X))
            return rotated_rastrigin(X)

        samba(counted, bounds, separable=flag, **kw)
    # the same run up to the round's local phase, where the test adds one batch of four
    diff = next(i for i, (a, b) in enumerate(zip(seen[True], seen[False], strict=False)) if a != b)
    assert seen[True][diff] == 4 and seen[True][:diff] == seen[False][:diff]
    # a budget that cannot pay for the search pays for no test: the runs are the same
    short = {"max_evals": 400, "population": 20, "seed": 0, "vectorized": True}
    a = samba(separable_rastrigin, bounds, **short)
    b = samba(separable_rastrigin, bounds, separable=False, **short)
    assert a.fun == b.fun and np.array_equal(a.x, b.x)
    # the paper variant never runs it
    p1 = samba(separable_rastrigin, bounds, variant="paper", max_evals=8_000, seed=0,
               vectorized=True)
    p2 = samba(separable_rastrigin, bounds, variant="paper", separable=False,
               max_evals=8_000, seed=0, vectorized=True)
    assert p1.fun == p2.fun and np.array_equal(p1.x, p2.x)
