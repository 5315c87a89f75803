"""Bookkeeping shared by the generational optimizers (CMA-ES, DE, random search).

Each of them evaluates one batch per generation through the
:class:`~taskspace_fsmc.optimize._problem.Evaluator` (the hard budget, the best point) and
records, as SAMBA and BA do, the best cost after every generation: entry 0 is the first
batch, the callback sees every later one and may stop the run by returning True.
"""

from __future__ import annotations

import warnings

import numpy as np

from taskspace_fsmc.errors import BudgetWarning
from taskspace_fsmc.optimize._bat import Callback
from taskspace_fsmc.optimize._problem import Evaluator, OptimizeResult

#: what a batch's rows beyond the budget (and non-finite costs) are told as, where a
#: library needs finite numbers: worse than any cost, still finite in differences
WORST = 1e300


class Generations:
    """The history of a run, one entry per generation, and its callback."""

    def __init__(self, ev: Evaluator, callback: Callback | None):
        self.ev = ev
        self.callback = callback
        self.best: list[float] = []
        self.nit = 0
        self.stopped = False

    def first(self) -> None:
        """Entry 0: after the first batch (no callback, as for SAMBA's initial swarm)."""
        self.best.append(self.ev.best_cost)

    def step(self) -> bool:
        """One more generation done: record it, call the callback; True if it stops the run."""
        if not self.best:
            self.first()
            return False
        self.nit += 1
        self.best.append(self.ev.best_cost)
        if self.callback is not None and self.callback(self.result("in progress")) is True:
            self.stopped = True
        return self.stopped

    def result(self, message: str, success: bool = True) -> OptimizeResult:
        ev = self.ev
        return OptimizeResult(
            x=ev.best_x.copy(), fun=ev.best_raw, nfev=ev.nfev, nit=self.nit, message=message,
            success=success, best_history=np.array(self.best),
            loudness_history=np.empty(0), pulse_rate_history=np.empty(0))

    def final(self, message: str) -> OptimizeResult:
        """The result once the run ends: stopped by the callback, or ``message``."""
        if self.stopped:
            return self.result("stopped by the callback (it returned True)", False)
        return self.result(message)


def warn_small_budget(name: str, max_evals: int, population: int) -> None:
    """BudgetWarning when the budget cannot pay for one whole first generation."""
    if max_evals < population:
        warnings.warn(BudgetWarning(
            f"{name}: max_evals={max_evals} is below the population ({population}): the run "
            f"ends inside its first generation, i.e. it is a random sample of {max_evals} "
            f"points; give max_evals >= {population} or a smaller population"), stacklevel=3)


def finite_costs(cost: np.ndarray) -> np.ndarray:
    """Costs a library can rank and subtract: non-finite ones become :data:`WORST`."""
    return np.where(np.isfinite(cost), cost, WORST)
