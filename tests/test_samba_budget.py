"""Issue 15 point 6: the optimizers warn about budgets too small, and stop early at a tolerance."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from taskspace_fsmc.errors import BudgetWarning, InvalidParameterError
from taskspace_fsmc.optimize import bat, random_search, samba

BOX = [(-5.0, 5.0)] * 3


def sphere(x):
    return float(np.sum(np.asarray(x) ** 2))


def test_a_budget_below_the_population_warns():
    with pytest.warns(BudgetWarning, match="below the population of 20 bats"):
        samba(sphere, BOX, max_evals=10, population=20, seed=0)


@pytest.mark.parametrize("variant, budget", [("default", 20), ("paper", 30)])
def test_a_budget_too_small_for_the_polish_warns(variant, budget):
    # default: the polish's share 0.6 * 20 = 12 pays for 3 (dim + 1) = 12 evaluations but
    # leaves the swarm 8 < 10 bats; paper: 0.2 * 30 = 6 < 12
    with pytest.warns(BudgetWarning, match="too small for the polish"):
        samba(sphere, BOX, max_evals=budget, population=10, seed=0, variant=variant)


def test_a_budget_that_pays_for_everything_or_no_polish_does_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error", BudgetWarning)
        samba(sphere, BOX, max_evals=400, population=10, seed=0)
        samba(sphere, BOX, max_evals=30, population=10, seed=0, polish=0)


def test_tolerance_stops_a_converged_run_early():
    budget = 20_000
    full = samba(sphere, BOX, max_evals=budget, population=10, seed=1, polish=0,
                 restarts=False)
    early = samba(sphere, BOX, max_evals=budget, population=10, seed=1, polish=0,
                  restarts=False, tol=1e-3, tol_window=10)
    assert full.nfev == budget
    assert early.success and early.message.startswith("converged")
    assert early.nfev < budget
    # the stop rule as documented: over the last 10 iterations the best improved <= tol rel
    best = early.best_history
    assert best[-11] - best[-1] <= 1e-3 * abs(best[-11])


@pytest.mark.parametrize("restarts", [False, True])
def test_tolerance_on_a_flat_objective_stops_after_the_window(restarts):
    res = samba(lambda x: 1.0, BOX, max_evals=10_000, population=10, seed=0, polish=0,
                restarts=restarts, tol=0.0, tol_window=5)
    assert res.success and res.message.startswith("converged") and res.nit == 6
    assert res.nfev < 10_000


def test_tolerance_keeps_the_users_callback():
    calls = []
    samba(sphere, BOX, max_evals=500, population=10, seed=0, polish=0, tol=1e-12,
          callback=lambda r: calls.append(r.nit))
    assert calls  # the user's callback still runs every iteration


@pytest.mark.parametrize("tol, window", [(-1.0, 5), (float("nan"), 5), (1e-3, 0)])
def test_bad_tolerance_is_refused(tol, window):
    with pytest.raises(InvalidParameterError):
        samba(sphere, BOX, max_evals=100, population=10, seed=0, tol=tol, tol_window=window)


@pytest.mark.parametrize("optimizer", [bat, random_search])
def test_bat_and_random_search_take_the_same_tolerance(optimizer):
    flat = optimizer(lambda x: 1.0, BOX, max_evals=10_000, population=10, seed=0, tol=0.0,
                     tol_window=5)
    assert flat.success and flat.message.startswith("converged") and flat.nfev < 10_000
    assert optimizer(sphere, BOX, max_evals=3_000, population=10, seed=0).nfev == 3_000
    with pytest.raises(InvalidParameterError):
        optimizer(sphere, BOX, max_evals=100, population=10, seed=0, tol=-1.0)
