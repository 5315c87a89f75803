"""General-purpose box-constrained optimizers (no robotics inside), SciPy-style.

- :func:`samba`: the self-adaptive modified bat algorithm of the paper (Section 6).
- :func:`bat`: Yang's original bat algorithm, the baseline.
- :func:`cmaes`: CMA-ES from the ``cma`` package, with IPOP restarts.
- :func:`de`: SciPy's differential evolution, one batch per generation.
- :func:`random_search`: uniform samples of the box, the floor to beat.

All take ``fun, bounds`` and keyword options, count a hard evaluation budget, evaluate
whole batches (serially, vectorized or through any ``executor.map``) and return a frozen
:class:`OptimizeResult`.
"""

from taskspace_fsmc.optimize._bat import bat, loudness_update, pulse_rate
from taskspace_fsmc.optimize._cmaes import cmaes
from taskspace_fsmc.optimize._de import de
from taskspace_fsmc.optimize._problem import OptimizeResult, reflect_into_bounds
from taskspace_fsmc.optimize._random_search import random_search
from taskspace_fsmc.optimize._samba import (
    ALPHA_SCHEDULES,
    MOD1_SELECTIONS,
    VELOCITIES,
    WALKS,
    alpha_factor,
    default_population,
    rank_weights,
    samba,
    update_modification_probabilities,
)

#: the optimizers by the names ``tune --optimizer`` takes
OPTIMIZERS = {"samba": samba, "bat": bat, "cmaes": cmaes, "de": de, "random": random_search}

__all__ = [
    "ALPHA_SCHEDULES",
    "MOD1_SELECTIONS",
    "OPTIMIZERS",
    "OptimizeResult",
    "VELOCITIES",
    "WALKS",
    "alpha_factor",
    "default_population",
    "bat",
    "cmaes",
    "de",
    "loudness_update",
    "pulse_rate",
    "random_search",
    "rank_weights",
    "reflect_into_bounds",
    "samba",
    "update_modification_probabilities",
]
