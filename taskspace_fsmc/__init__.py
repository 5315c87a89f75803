"""taskspace_fsmc: robust task-space control (SMC, fuzzy SMC, SAMBA-tuned FSMC) on any URDF.

The data flows one way: URDF -> :func:`load_robot` -> :class:`TaskSpaceModel` -> a controller
and the plant in :func:`simulate` -> :class:`SimulationResult` -> :func:`compute_metrics`.
"""

from taskspace_fsmc.controllers import (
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
from taskspace_fsmc.disturbances import (
    CallableDisturbance,
    ChallengingDisturbance,
    ConstantDisturbance,
    NoDisturbance,
)
from taskspace_fsmc.errors import (
    FrameNotFoundError,
    InvalidParameterError,
    JointLimitError,
    RobotNotFoundError,
    ShapeError,
    SimulationDivergedError,
    SimulationError,
    SingularConfigurationError,
    TaskspaceFsmcError,
    TrajectoryError,
    TrajectorySingularError,
    UrdfError,
    WorkspaceError,
)
from taskspace_fsmc.limits import JointLimits
from taskspace_fsmc.metrics import LimitMetrics, Metrics, compute_metrics
from taskspace_fsmc.model import TaskSpaceModel, TaskSpaceTerms
from taskspace_fsmc.references import (
    CallableReference,
    Circle,
    PointToPoint,
    PoseReference,
    Reference,
    TabulatedReference,
)
from taskspace_fsmc.robots import Robot, available_robots, load_robot
from taskspace_fsmc.simulation import SimulationResult, SimulationSettings, simulate
from taskspace_fsmc.stability import stability_margins, stability_trace
from taskspace_fsmc.uncertainty import ModelPerturbation, PlantEffects

__version__ = "0.1.0"

__all__ = [
    "CONTROLLERS",
    "BoundaryLayerGains",
    "BoundaryLayerSMC",
    "CallableDisturbance",
    "CallableReference",
    "ChallengingDisturbance",
    "Circle",
    "ComputedTorquePD",
    "ConstantDisturbance",
    "FSMCGains",
    "FrameNotFoundError",
    "FuzzySlidingModeController",
    "InvalidParameterError",
    "JointLimitError",
    "JointLimits",
    "LimitMetrics",
    "Metrics",
    "ModelPerturbation",
    "PlantEffects",
    "NoDisturbance",
    "PDGains",
    "PostureGains",
    "PoseReference",
    "PointToPoint",
    "Reference",
    "Robot",
    "RobotNotFoundError",
    "ShapeError",
    "SimulationDivergedError",
    "SimulationError",
    "SimulationResult",
    "SimulationSettings",
    "SingularConfigurationError",
    "SlidingGains",
    "SlidingModeController",
    "TabulatedReference",
    "TaskSpaceController",
    "TaskSpaceModel",
    "TaskSpaceTerms",
    "TaskspaceFsmcError",
    "TrajectoryError",
    "TrajectorySingularError",
    "UrdfError",
    "WorkspaceError",
    "available_robots",
    "compute_metrics",
    "load_robot",
    "simulate",
    "stability_margins",
    "stability_trace",
    "register_controller",
    "write_animation",
]


def __getattr__(name: str):
    # write_animation lives in viz/ (meshcat's viewer, umsgpack): imported when first used,
    # so that importing the package stays light and the core never imports viz/
    if name == "write_animation":
        from taskspace_fsmc.viz.animation import write_animation

        return write_animation
    raise AttributeError(f"module 'taskspace_fsmc' has no attribute {name!r}")
