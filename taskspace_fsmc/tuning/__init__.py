"""Tuning a controller's gains: the problem, the run, where it runs, and its checkpoint.

- :mod:`.problem`: the decision vector (:class:`Parameterization`), the box from the
  stability conditions, the cost weights, the rollout a cost is measured on and the
  objective;
- :mod:`.run`: :func:`tune`, an optimizer (SAMBA by default) on an objective, journaled;
- :mod:`.executors`: serial, process-pool and Dask executors that survive lost workers;
- :mod:`.checkpoint`: the journal, written atomically, and its replay on resume.

Nothing here draws figures (that is :mod:`taskspace_fsmc.viz`'s job).
"""

from taskspace_fsmc.tuning.checkpoint import Evaluation
from taskspace_fsmc.tuning.problem import (
    COSTS,
    PENALTY,
    CostReference,
    CostWeights,
    FSMCParameterization,
    GainBounds,
    Parameterization,
    RolloutSpec,
    StabilityBounds,
    TuningObjective,
    cost_weights,
    safe_evaluations,
    stability_bounds,
)
from taskspace_fsmc.tuning.run import (
    FailureRecord,
    IterationRecord,
    Optimizer,
    TuningResult,
    run_settings,
    tune,
    write_tuning_outputs,
)

__all__ = [
    "COSTS",
    "PENALTY",
    "CostReference",
    "CostWeights",
    "Evaluation",
    "FSMCParameterization",
    "FailureRecord",
    "GainBounds",
    "IterationRecord",
    "Optimizer",
    "Parameterization",
    "RolloutSpec",
    "StabilityBounds",
    "TuningObjective",
    "TuningResult",
    "cost_weights",
    "run_settings",
    "safe_evaluations",
    "stability_bounds",
    "tune",
    "write_tuning_outputs",
]
