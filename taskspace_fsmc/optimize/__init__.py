"""General-purpose box-constrained optimizers (no robotics inside), SciPy-style.

- :func:`samba`: the self-adaptive modified bat algorithm of the paper (Section 6).
- :func:`bat`: Yang's original bat algorithm, the baseline.
- :func:`cmaes`: CMA-ES from the ``cma`` package, with IPOP restarts.
- :func:`de`: SciPy's differential evolution, one batch per generation.
- :func:`random_search`: uniform samples of the box, the floor to beat.

All take ``fun, bounds`` and keyword options, count a hard evaluation budget, evaluate
whole batches (serially, vectorized or through any ``executor.map``) and return a frozen
:class:`OptimizeResult`.

The names below are imported when first used (PEP 562): the command line's --help reads
:data:`OPTIMIZER_NAMES` without importing SciPy.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

#: the optimizers' names, the ones ``tune --optimizer`` takes, in the order of OPTIMIZERS
OPTIMIZER_NAMES = ("samba", "bat", "cmaes", "de", "random")

#: the public names and the modules that define them
_EXPORTS: dict[str, str] = {
    "ALPHA_SCHEDULES": "_samba",
    "MOD1_SELECTIONS": "_samba",
    "OptimizeResult": "_problem",
    "VELOCITIES": "_samba",
    "WALKS": "_samba",
    "alpha_factor": "_samba",
    "default_population": "_samba",
    "bat": "_bat",
    "cmaes": "_cmaes",
    "de": "_de",
    "loudness_update": "_bat",
    "pulse_rate": "_bat",
    "random_search": "_random_search",
    "rank_weights": "_samba",
    "reflect_into_bounds": "_problem",
    "samba": "_samba",
    "update_modification_probabilities": "_samba",
}

__all__ = sorted([*_EXPORTS, "OPTIMIZERS", "OPTIMIZER_NAMES"])


def _optimizers() -> dict:
    """The optimizers by the names ``tune --optimizer`` takes."""
    functions = (__getattr__("samba"), __getattr__("bat"), __getattr__("cmaes"),
                 __getattr__("de"), __getattr__("random_search"))
    return dict(zip(OPTIMIZER_NAMES, functions, strict=True))


def __getattr__(name: str):
    if name == "OPTIMIZERS":
        value = _optimizers()
    elif name in _EXPORTS:
        value = getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value  # the next access skips this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS) | {"OPTIMIZERS"})


if TYPE_CHECKING:  # what the names are, for type checkers and editors
    from collections.abc import Callable
    from typing import Any

    from taskspace_fsmc.optimize._bat import bat, loudness_update, pulse_rate  # noqa: F401
    from taskspace_fsmc.optimize._cmaes import cmaes  # noqa: F401
    from taskspace_fsmc.optimize._de import de  # noqa: F401
    from taskspace_fsmc.optimize._problem import OptimizeResult, reflect_into_bounds  # noqa: F401
    from taskspace_fsmc.optimize._random_search import random_search  # noqa: F401
    from taskspace_fsmc.optimize._samba import (  # noqa: F401
        ALPHA_SCHEDULES,
        MOD1_SELECTIONS,
        VELOCITIES,
        WALKS,
        alpha_factor,
        default_population,
        rank_weights,
        samba,
        update_modification_probabilities,
    )

    OPTIMIZERS: dict[str, Callable[..., Any]]
