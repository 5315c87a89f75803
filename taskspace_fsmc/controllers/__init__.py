"""Task-space controllers: SMC, FSMC and the baselines, behind one interface, in one registry.

Every controller class registers itself (:func:`register_controller`) and carries what the rest
of the package needs: ``name``, ``gains_class``, ``kernel_law`` and ``default_gains``.
:data:`CONTROLLERS` is the only list of them.
"""

import importlib
import pkgutil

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
from taskspace_fsmc.controllers.registry import (
    CONTROLLERS,
    controller_class,
    default_gains,
    register_controller,
    unregister_controller,
)
from taskspace_fsmc.controllers.smc import BoundaryLayerSMC, SlidingModeController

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
    "controller_class",
    "default_gains",
    "register_controller",
    "unregister_controller",
]

# Every module of this package is imported, so that a new controller's own file is all it
# takes for its @register_controller class to join CONTROLLERS.
for _module in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_module.name}")
