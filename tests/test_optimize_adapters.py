"""CMA-ES, differential evolution and random search behind samba's interface (issue 15.4, 15.6).

Each is held to what samba promises: the budget exactly, the same result for the same seed
on any executor, x0 evaluated, the callback able to stop the run, the best point inside the
box with ``fun(x) == result.fun``, a BudgetWarning below the population.
"""

from __future__ import annotations

import re
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from taskspace_fsmc.errors import BudgetWarning, InvalidParameterError
from taskspace_fsmc.optimize import OPTIMIZERS, cmaes, de, random_search

ADAPTERS = {"cmaes": cmaes, "de": de, "random": random_search}
BOX = [(-5.0, 5.0)] * 4
CENTRE = np.array([1.0, -2.0, 0.5, 3.0])


def sphere(x):
    return float(np.sum((np.asarray(x) - CENTRE) ** 2))


def sphere_rows(X):
    return np.sum((np.asarray(X) - CENTRE) ** 2, axis=1)


def test_every_tune_optimizer_is_listed_by_its_cli_name():
    assert list(OPTIMIZERS) == ["samba", "bat", "cmaes", "de", "random"]
    assert all(OPTIMIZERS[name] is fn for name, fn in ADAPTERS.items())


@pytest.mark.parametrize("name", ADAPTERS)
@pytest.mark.parametrize("budget", [37, 400])
def test_the_budget_is_spent_exactly_and_the_best_point_is_its_own(name, budget):
    calls = []

    def counted(X):
        calls.append(len(X))
        return sphere_rows(X)

    res = ADAPTERS[name](counted, BOX, max_evals=budget, population=10, seed=3,
                         vectorized=True)
    assert res.nfev == sum(calls) == budget
    assert all(lo <= v <= hi for v, (lo, hi) in zip(res.x, BOX, strict=True))
    assert res.fun == sphere(res.x)
    assert np.all(np.diff(res.best_history) <= 0) and res.best_history[-1] == res.fun
    assert len(res.best_history) == res.nit + 1


@pytest.mark.parametrize("name", ADAPTERS)
def test_same_seed_same_result_serial_vectorized_or_threads(name):
    opt = ADAPTERS[name]
    kw = {"max_evals": 300, "population": 12, "seed": 11}
    serial = opt(sphere, BOX, **kw)
    vectorized = opt(sphere_rows, BOX, vectorized=True, **kw)
    with ThreadPoolExecutor(2) as pool:
        threaded = opt(sphere, BOX, executor=pool, **kw)
    for other in (vectorized, threaded):
        assert np.array_equal(other.x, serial.x) and other.fun == serial.fun
        assert np.array_equal(other.best_history, serial.best_history)
    assert opt(sphere, BOX, **{**kw, "seed": 12}).fun != serial.fun


@pytest.mark.parametrize("name", ADAPTERS)
def test_x0_is_the_first_point_evaluated(name):
    seen = []

    def rows(X):
        seen.append(np.array(X))
        return sphere_rows(X)

    x0 = np.array([0.25, 0.5, -0.75, 1.0])
    ADAPTERS[name](rows, BOX, max_evals=30, population=10, seed=0, vectorized=True, x0=x0)
    assert np.array_equal(seen[0][0], x0)


@pytest.mark.parametrize("name", ADAPTERS)
def test_a_callback_returning_true_stops_the_run(name):
    res = ADAPTERS[name](sphere_rows, BOX, max_evals=1000, population=10, seed=0,
                         vectorized=True, callback=lambda r: r.nit >= 3)
    assert not res.success and "callback" in res.message
    assert res.nit == 3 and res.nfev < 1000


@pytest.mark.parametrize("name", ADAPTERS)
def test_a_budget_below_the_population_warns(name):
    with pytest.warns(BudgetWarning, match="below the population"):
        res = ADAPTERS[name](sphere_rows, BOX, max_evals=6, population=10, seed=0,
                             vectorized=True)
    assert res.nfev == 6


@pytest.mark.parametrize("name", ADAPTERS)
def test_an_objective_returning_a_size_one_array_works(name):
    res = ADAPTERS[name](lambda x: np.array([sphere(x)]), BOX, max_evals=40, population=10,
                         seed=0)
    assert res.nfev == 40 and res.fun == pytest.approx(sphere(res.x), rel=0, abs=0)


def test_cmaes_and_de_beat_random_search_on_a_smooth_bowl():
    # 1,000 evaluations in 4-D: the model-based searches get within 1e-4 of the optimum
    # (measured ~1e-9 and ~1e-6); random search stays above 1e-2 (measured ~0.4)
    kw = {"max_evals": 1000, "population": 20, "seed": 1, "vectorized": True}
    assert cmaes(sphere_rows, BOX, **kw).fun < 1e-4
    assert de(sphere_rows, BOX, **kw).fun < 1e-4
    assert random_search(sphere_rows, BOX, **kw).fun > 1e-2


def test_cmaes_restarts_doubling_its_population_and_a_tolerance_stops_it_early():
    res = cmaes(sphere_rows, BOX, max_evals=6_000, population=8, seed=0, vectorized=True)
    assert res.nfev == 6_000
    rounds = int(re.search(r"(\d+) CMA-ES round", res.message).group(1))
    assert rounds >= 2  # each round converged (tolfun) well before the budget ended
    early = cmaes(sphere_rows, BOX, max_evals=20_000, population=8, seed=0, vectorized=True,
                  tol=1e-6)
    assert early.success and early.nfev < 20_000 and early.message.startswith("converged")


def test_de_tolerance_stops_early_and_bad_options_are_refused():
    early = de(sphere_rows, BOX, max_evals=6_000, population=20, seed=0, vectorized=True,
               tol=1e-3)
    assert early.nfev < 6_000 and early.message.startswith("converged")
    with pytest.raises(InvalidParameterError, match="population >= 5"):
        de(sphere_rows, BOX, max_evals=100, population=4, seed=0, vectorized=True)
    with pytest.raises(InvalidParameterError, match="sigma0"):
        cmaes(sphere_rows, BOX, max_evals=100, sigma0=2.0)
