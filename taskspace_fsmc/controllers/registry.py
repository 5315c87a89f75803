"""The controller registry: the one list of controllers every other part reads.

A controller class registers itself with :func:`register_controller`; the command line's
choices, the experiment's gains classes, the compiled kernel's laws and the default gains are
all read from the class (``name``, ``gains_class``, ``kernel_law``, ``default_gains``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, TypeVar

from taskspace_fsmc.errors import InvalidParameterError

if TYPE_CHECKING:
    from taskspace_fsmc.controllers.base import TaskSpaceController

#: registry name -> controller class, in registration order
CONTROLLERS: dict[str, type[TaskSpaceController]] = {}

#: the names of the controllers this package ships, in their registration order: what the
#: command line's --help lists without importing numpy (tests/test_cli_startup.py holds it
#: equal to CONTROLLERS; a new controller file adds its name here)
BUILT_IN_CONTROLLERS = ("ct-pd", "smc", "bl-smc", "fsmc")
#: the controller simulate and tune run unless told otherwise (FuzzySlidingModeController)
DEFAULT_CONTROLLER = "fsmc"

C = TypeVar("C", bound="type[Any]")


def known_names() -> tuple[str, ...]:
    """The built-in controllers' names, then those registered since, without importing
    the controllers (numpy)."""
    return tuple(dict.fromkeys([*BUILT_IN_CONTROLLERS, *CONTROLLERS]))


def register_controller(cls: C) -> C:
    """Add ``cls`` to :data:`CONTROLLERS` under ``cls.name`` (a class decorator)."""
    from taskspace_fsmc.controllers.base import TaskSpaceController

    name = cls.__dict__.get("name")
    if not isinstance(name, str) or not name:
        raise InvalidParameterError(f"{cls.__name__} must set a class attribute name (a str)")
    if name in CONTROLLERS and CONTROLLERS[name] is not cls:
        raise InvalidParameterError(
            f"controller name {name!r} is taken by {CONTROLLERS[name].__name__}")
    if not isinstance(cls.__dict__.get("gains_class"), type):
        raise InvalidParameterError(f"{cls.__name__} must set gains_class (a dataclass)")
    if cls.default_gains.__func__ is TaskSpaceController.default_gains.__func__:  # type: ignore[attr-defined]
        raise InvalidParameterError(
            f"{cls.__name__} must define default_gains(model, q0, dt): the command line and "
            "the experiments build a registered controller's gains with it")
    CONTROLLERS[name] = cls
    return cls


def unregister_controller(name: str) -> None:
    """Remove a controller from the registry (for controllers added at run time)."""
    CONTROLLERS.pop(name, None)


def controller_class(name: str) -> type[TaskSpaceController]:
    """The registered class called ``name``, or InvalidParameterError listing the names."""
    import taskspace_fsmc.controllers as package

    package.import_controllers()  # the registry is full once every controller file ran
    try:
        return CONTROLLERS[name]
    except (KeyError, TypeError):
        raise InvalidParameterError(
            f"controller {name!r} is not known; choose one of {', '.join(CONTROLLERS)}"
        ) from None


def default_gains(name: str, model, q0, dt: float = 1e-3, path=None, effort_limits=None):
    """The default gains of controller ``name`` for ``model`` around ``q0`` (see defaults.py).

    ``path`` and ``effort_limits`` go to the classes whose ``default_gains`` takes them; a
    class written for ``default_gains(model, q0, dt)`` gets those three only.
    """
    import inspect

    method = controller_class(name).default_gains
    params = inspect.signature(method).parameters
    context = {k: v for k, v in (("path", path), ("effort_limits", effort_limits))
               if k in params or any(p.kind is p.VAR_KEYWORD for p in params.values())}
    return method(model, q0, dt, **context)
