"""taskspace_fsmc: robust task-space control (SMC, fuzzy SMC, SAMBA-tuned FSMC) on any URDF."""

from taskspace_fsmc.errors import (
    FrameNotFoundError,
    InvalidParameterError,
    RobotNotFoundError,
    ShapeError,
    SimulationDivergedError,
    SimulationError,
    SingularConfigurationError,
    TaskspaceFsmcError,
    UrdfError,
)

__version__ = "0.1.0"

__all__ = [
    "FrameNotFoundError",
    "InvalidParameterError",
    "RobotNotFoundError",
    "ShapeError",
    "SimulationDivergedError",
    "SimulationError",
    "SingularConfigurationError",
    "TaskspaceFsmcError",
    "UrdfError",
]
