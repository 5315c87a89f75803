"""Imports when they cost nothing: a package's public names when first used (PEP 562), and
modules a command will need imported while its compiled code runs.

The package inits use :func:`lazy_exports` so that ``import taskspace_fsmc`` and
``taskspace-fsmc --help`` do not wait for numpy, Pinocchio, SciPy or matplotlib.
"""

from __future__ import annotations

import importlib
import threading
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


def import_in_background(*modules: str) -> threading.Thread:
    """Import ``modules``, in order, on a daemon thread; returns the thread.

    For a command about to run the compiled kernel, which releases the GIL: the imports
    (SciPy's LAPACK wrappers 0.3 s, matplotlib and the figure module 0.7-1 s on this
    project's machines) then run on the second core during the run instead of after it. A
    module this thread is still importing makes an importer elsewhere wait for it (Python's
    per-module import lock), so nothing is used half-loaded; a module that fails here is
    imported again, and fails with its own error, where it is used.
    """

    def load() -> None:
        for name in modules:
            try:
                importlib.import_module(name)
            except Exception:  # left to the importer that needs it, which reports it
                return

    thread = threading.Thread(target=load, name="import-in-background", daemon=True)
    thread.start()
    return thread
