"""An optimizer's Evaluator on the box [-5, 5]^dim (bbob's), shared by the end-game tests."""

from __future__ import annotations

import numpy as np

from taskspace_fsmc.optimize._problem import Evaluator


def box_evaluator(fun, budget: int, dim: int, calls: list | None = None) -> Evaluator:
    """A vectorized, counted Evaluator of ``fun`` with ``budget`` evaluations; ``calls``
    collects a copy of every batch asked for."""
    def counted(X):
        if calls is not None:
            calls.append(np.array(X))
        return fun(X)

    low, high = np.full(dim, -5.0), np.full(dim, 5.0)
    return Evaluator(counted, low, high, budget, vectorized=True, executor=None)
