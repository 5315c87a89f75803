"""General-purpose box-constrained optimizers (no robotics inside), SciPy-style.

- :func:`samba`: the self-adaptive modified bat algorithm of the paper (Section 6).
- :func:`bat`: Yang's original bat algorithm, the baseline.

Both take ``fun, bounds`` and keyword options, count a hard evaluation budget, evaluate
whole batches (serially, vectorized or through any ``executor.map``) and return a frozen
:class:`OptimizeResult`.
"""

from taskspace_fsmc.optimize._bat import bat, loudness_update, pulse_rate
from taskspace_fsmc.optimize._problem import OptimizeResult, reflect_into_bounds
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

__all__ = [
    "ALPHA_SCHEDULES",
    "MOD1_SELECTIONS",
    "OptimizeResult",
    "VELOCITIES",
    "WALKS",
    "alpha_factor",
    "default_population",
    "bat",
    "loudness_update",
    "pulse_rate",
    "rank_weights",
    "reflect_into_bounds",
    "samba",
    "update_modification_probabilities",
]
