"""A package's public names, imported when first used (PEP 562).

The package inits use it so that ``import taskspace_fsmc`` and ``taskspace-fsmc --help`` do
not wait for numpy, Pinocchio, SciPy or matplotlib.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_exports(namespace: dict[str, Any], exports: dict[str, str],
                 before: Callable[[], None] | None = None):
    """``(__getattr__, __dir__)`` for the module whose globals are ``namespace``.

    ``exports`` maps each public name to the module that defines it; ``before`` runs ahead of
    the first import (the controllers import every controller file, for the registry).
    """
    package = namespace["__name__"]

    def __getattr__(name: str):
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        if before is not None:
            before()
        value = getattr(importlib.import_module(module), name)
        namespace[name] = value  # the next access skips this function
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__
