"""Task-space controllers: SMC, FSMC and the baselines, behind one interface."""

from taskspace_fsmc.controllers.base import ControlCommand, TaskSpaceController
from taskspace_fsmc.controllers.baselines import ComputedTorquePD
from taskspace_fsmc.controllers.fsmc import FuzzySlidingModeController
from taskspace_fsmc.controllers.gains import (
    BoundaryLayerGains,
    FSMCGains,
    PDGains,
    PostureGains,
    SlidingGains,
)
from taskspace_fsmc.controllers.smc import BoundaryLayerSMC, SlidingModeController

#: command-line names of the controllers
CONTROLLERS = {
    cls.name: cls
    for cls in (SlidingModeController, FuzzySlidingModeController, BoundaryLayerSMC,
                ComputedTorquePD)
}

__all__ = [
    "CONTROLLERS",
    "BoundaryLayerGains",
    "BoundaryLayerSMC",
    "ComputedTorquePD",
    "ControlCommand",
    "FSMCGains",
    "FuzzySlidingModeController",
    "PDGains",
    "PostureGains",
    "SlidingGains",
    "SlidingModeController",
    "TaskSpaceController",
]
