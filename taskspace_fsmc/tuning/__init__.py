"""Tuning a controller's gains: the problem, the run, where it runs, and its checkpoint.

- :mod:`.problem`: the decision vector (:class:`Parameterization`), the box from the
  stability conditions, the cost weights, the rollout a cost is measured on and the
  objective;
- :mod:`.parameterizations`: the decision vectors of SMC, boundary-layer SMC and CT-PD;
- :mod:`.run`: :func:`tune`, an optimizer (SAMBA by default, or any of
  :data:`taskspace_fsmc.optimize.OPTIMIZERS` by name) on an objective, journaled;
- :mod:`.executors`: serial, process-pool and Dask executors that survive lost workers;
- :mod:`.checkpoint`: the journal, written atomically, and its replay on resume;
- :mod:`.pareto`: a front of MRSE, RMS torque and chattering from a sweep of scalarisations.

Nothing here draws figures (that is :mod:`taskspace_fsmc.viz`'s job).
"""

from taskspace_fsmc.tuning.checkpoint import Evaluation
from taskspace_fsmc.tuning.parameterizations import (
    BoundaryLayerParameterization,
    PDParameterization,
    SMCParameterization,
    parameterization_for,
    search_bounds,
)
from taskspace_fsmc.tuning.pareto import (
    ParetoResult,
    non_dominated,
    pareto_front,
    write_pareto_outputs,
)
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
    "BoundaryLayerParameterization",
    "PDParameterization",
    "SMCParameterization",
    "parameterization_for",
    "search_bounds",
    "CostReference",
    "CostWeights",
    "Evaluation",
    "FSMCParameterization",
    "FailureRecord",
    "GainBounds",
    "IterationRecord",
    "Optimizer",
    "Parameterization",
    "ParetoResult",
    "RolloutSpec",
    "StabilityBounds",
    "TuningObjective",
    "TuningResult",
    "non_dominated",
    "pareto_front",
    "cost_weights",
    "run_settings",
    "safe_evaluations",
    "stability_bounds",
    "tune",
    "write_pareto_outputs",
    "write_tuning_outputs",
]
