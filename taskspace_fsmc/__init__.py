"""taskspace_fsmc: robust task-space control (SMC, fuzzy SMC, SAMBA-tuned FSMC) on any URDF.

The data flows one way: URDF -> :func:`load_robot` -> :class:`TaskSpaceModel` -> a controller
and the plant in :func:`simulate` -> :class:`SimulationResult` -> :func:`compute_metrics`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from taskspace_fsmc.lazy import lazy_exports

__version__ = "0.1.0"

# The public names and the modules that define them. They are imported when first used
# (PEP 562), so that `import taskspace_fsmc` and `taskspace-fsmc --help` stay light: the
# command line's help does not wait for Pinocchio, SciPy or matplotlib.
_EXPORTS: dict[str, str] = {
    "available_robots": "taskspace_fsmc.robots",
    "BoundaryLayerGains": "taskspace_fsmc.controllers",
    "BoundaryLayerSMC": "taskspace_fsmc.controllers",
    "CallableDisturbance": "taskspace_fsmc.disturbances",
    "CallableReference": "taskspace_fsmc.references",
    "ChallengingDisturbance": "taskspace_fsmc.disturbances",
    "Circle": "taskspace_fsmc.references",
    "compute_metrics": "taskspace_fsmc.metrics",
    "ComputedTorquePD": "taskspace_fsmc.controllers",
    "ConstantDisturbance": "taskspace_fsmc.disturbances",
    "CONTROLLERS": "taskspace_fsmc.controllers",
    "ControlLoop": "taskspace_fsmc.control_loop",
    "EngineUnavailableError": "taskspace_fsmc.errors",
    "ControlLoopInputError": "taskspace_fsmc.errors",
    "FrameNotFoundError": "taskspace_fsmc.errors",
    "FSMCGains": "taskspace_fsmc.controllers",
    "FuzzySlidingModeController": "taskspace_fsmc.controllers",
    "InvalidParameterError": "taskspace_fsmc.errors",
    "load_robot": "taskspace_fsmc.robots",
    "load_run": "taskspace_fsmc.saved_run",
    "JointLimitError": "taskspace_fsmc.errors",
    "JointLimits": "taskspace_fsmc.limits",
    "LimitMetrics": "taskspace_fsmc.metrics",
    "Metrics": "taskspace_fsmc.metrics",
    "ModelPerturbation": "taskspace_fsmc.uncertainty",
    "NoDisturbance": "taskspace_fsmc.disturbances",
    "NonPhysicalInertiaError": "taskspace_fsmc.errors",
    "PDGains": "taskspace_fsmc.controllers",
    "PlantEffects": "taskspace_fsmc.uncertainty",
    "PointToPoint": "taskspace_fsmc.references",
    "PoseReference": "taskspace_fsmc.references",
    "PostureGains": "taskspace_fsmc.controllers",
    "Reference": "taskspace_fsmc.references",
    "register_controller": "taskspace_fsmc.controllers",
    "Robot": "taskspace_fsmc.robots",
    "RobotNotFoundError": "taskspace_fsmc.errors",
    "SavedRun": "taskspace_fsmc.saved_run",
    "SavedRunError": "taskspace_fsmc.errors",
    "ShapeError": "taskspace_fsmc.errors",
    "simulate": "taskspace_fsmc.simulation",
    "SimulationDivergedError": "taskspace_fsmc.errors",
    "SimulationError": "taskspace_fsmc.errors",
    "SimulationResult": "taskspace_fsmc.simulation",
    "SimulationSettings": "taskspace_fsmc.simulation",
    "SingularConfigurationError": "taskspace_fsmc.errors",
    "SlidingGains": "taskspace_fsmc.controllers",
    "SlidingModeController": "taskspace_fsmc.controllers",
    "stability_margins": "taskspace_fsmc.stability",
    "stability_trace": "taskspace_fsmc.stability",
    "TabulatedReference": "taskspace_fsmc.references",
    "TaskAxesError": "taskspace_fsmc.errors",
    "StartChoice": "taskspace_fsmc.start",
    "choose_start": "taskspace_fsmc.start",
    "task_measurement": "taskspace_fsmc.control_loop",
    "TaskMeasurement": "taskspace_fsmc.model",
    "TaskSpaceController": "taskspace_fsmc.controllers",
    "TaskspaceFsmcError": "taskspace_fsmc.errors",
    "TaskSpaceModel": "taskspace_fsmc.model",
    "TaskSpaceTerms": "taskspace_fsmc.model",
    "TickTimingError": "taskspace_fsmc.errors",
    "TrajectoryError": "taskspace_fsmc.errors",
    "TrajectorySingularError": "taskspace_fsmc.errors",
    "UrdfError": "taskspace_fsmc.errors",
    "WorkspaceError": "taskspace_fsmc.errors",
    "write_animation": "taskspace_fsmc.viz.animation",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)


if TYPE_CHECKING:  # what the names are, for type checkers and editors
    from taskspace_fsmc.control_loop import (  # noqa: F401
        ControlLoop,
        task_measurement,
    )
    from taskspace_fsmc.controllers import (  # noqa: F401
        CONTROLLERS,
        BoundaryLayerGains,
        BoundaryLayerSMC,
        ComputedTorquePD,
        FSMCGains,
        FuzzySlidingModeController,
        PDGains,
        PostureGains,
        SlidingGains,
        SlidingModeController,
        TaskSpaceController,
        register_controller,
    )
    from taskspace_fsmc.disturbances import (  # noqa: F401
        CallableDisturbance,
        ChallengingDisturbance,
        ConstantDisturbance,
        NoDisturbance,
    )
    from taskspace_fsmc.errors import (  # noqa: F401
        ControlLoopInputError,
        EngineUnavailableError,
        FrameNotFoundError,
        InvalidParameterError,
        NonPhysicalInertiaError,
        RobotNotFoundError,
        SavedRunError,
        ShapeError,
        SimulationDivergedError,
        SimulationError,
        SingularConfigurationError,
        TaskAxesError,
        TaskspaceFsmcError,
        TickTimingError,
        TrajectoryError,
        TrajectorySingularError,
        UrdfError,
        WorkspaceError,
    )
    from taskspace_fsmc.metrics import (  # noqa: F401
        Metrics,
        compute_metrics,
    )
    from taskspace_fsmc.model import (  # noqa: F401
        TaskMeasurement,
        TaskSpaceModel,
        TaskSpaceTerms,
    )
    from taskspace_fsmc.references import (  # noqa: F401
        CallableReference,
        Circle,
        PointToPoint,
        PoseReference,
        Reference,
        TabulatedReference,
    )
    from taskspace_fsmc.robots import (  # noqa: F401
        Robot,
        available_robots,
        load_robot,
    )
    from taskspace_fsmc.saved_run import SavedRun, load_run  # noqa: F401
    from taskspace_fsmc.simulation import (  # noqa: F401
        SimulationResult,
        SimulationSettings,
        simulate,
    )
    from taskspace_fsmc.stability import (  # noqa: F401
        stability_margins,
        stability_trace,
    )
    from taskspace_fsmc.start import StartChoice, choose_start  # noqa: F401
    from taskspace_fsmc.uncertainty import (  # noqa: F401
        ModelPerturbation,
        PlantEffects,
    )
    from taskspace_fsmc.viz.animation import (  # noqa: F401
        write_animation,
    )
