"""Task-space controllers: SMC, FSMC and the baselines, behind one interface, in one registry.

Every controller class registers itself (:func:`register_controller`) and carries what the rest
of the package needs: ``name``, ``gains_class``, ``kernel_law`` and ``default_gains``.
:data:`CONTROLLERS` is the only list of them.

The names below are imported when first used (PEP 562), so that the command line's --help
can read :data:`BUILT_IN_CONTROLLERS` without importing numpy.
"""

from __future__ import annotations

import importlib
import pkgutil
from typing import TYPE_CHECKING

from taskspace_fsmc.controllers.registry import (  # noqa: F401 (re-exported)
    BUILT_IN_CONTROLLERS,
    DEFAULT_CONTROLLER,
)
from taskspace_fsmc.lazy import lazy_exports

#: the public names and the modules that define them
_EXPORTS: dict[str, str] = {
    "CONTROLLERS": f"{__name__}.registry",
    "BoundaryLayerGains": f"{__name__}.gains",
    "BoundaryLayerSMC": f"{__name__}.smc",
    "ComputedTorquePD": f"{__name__}.baselines",
    "ControlCommand": f"{__name__}.base",
    "FSMCGains": f"{__name__}.gains",
    "FuzzySlidingModeController": f"{__name__}.fsmc",
    "PDGains": f"{__name__}.gains",
    "PostureGains": f"{__name__}.gains",
    "SlidingGains": f"{__name__}.gains",
    "SlidingModeController": f"{__name__}.smc",
    "TaskSpaceController": f"{__name__}.base",
    "controller_class": f"{__name__}.registry",
    "default_gains": f"{__name__}.registry",
    "register_controller": f"{__name__}.registry",
    "unregister_controller": f"{__name__}.registry",
}

__all__ = sorted([*_EXPORTS, "BUILT_IN_CONTROLLERS", "DEFAULT_CONTROLLER"])


_imported = False


def import_controllers() -> None:
    """Import every module of this package (once), so that a new controller's own file is
    all it takes for its @register_controller class to join CONTROLLERS."""
    global _imported
    if _imported:
        return
    for module in pkgutil.iter_modules(__path__):
        importlib.import_module(f"{__name__}.{module.name}")
    _imported = True


__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS, before=import_controllers)


if TYPE_CHECKING:  # what the names are, for type checkers and editors
    from taskspace_fsmc.controllers.base import ControlCommand, TaskSpaceController  # noqa: F401
    from taskspace_fsmc.controllers.baselines import ComputedTorquePD  # noqa: F401
    from taskspace_fsmc.controllers.fsmc import FuzzySlidingModeController  # noqa: F401
    from taskspace_fsmc.controllers.gains import (  # noqa: F401
        BoundaryLayerGains,
        FSMCGains,
        PDGains,
        PostureGains,
        SlidingGains,
    )
    from taskspace_fsmc.controllers.registry import (  # noqa: F401
        CONTROLLERS,
        controller_class,
        default_gains,
        register_controller,
        unregister_controller,
    )
    from taskspace_fsmc.controllers.smc import BoundaryLayerSMC, SlidingModeController  # noqa: F401
