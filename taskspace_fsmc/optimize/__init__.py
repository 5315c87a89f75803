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

from typing import TYPE_CHECKING

from taskspace_fsmc.lazy import lazy_exports

#: the optimizers' names, the ones ``tune --optimizer`` takes, in the order of OPTIMIZERS
OPTIMIZER_NAMES = ("samba", "bat", "cmaes", "de", "random")

#: the public names and the modules that define them
_EXPORTS: dict[str, str] = {
    "OPTIMIZERS": f"{__name__}._registry",
    "ALPHA_SCHEDULES": f"{__name__}._samba",
    "MOD1_SELECTIONS": f"{__name__}._samba",
    "OptimizeResult": f"{__name__}._problem",
    "VELOCITIES": f"{__name__}._samba",
    "WALKS": f"{__name__}._samba",
    "alpha_factor": f"{__name__}._samba",
    "default_population": f"{__name__}._samba",
    "bat": f"{__name__}._bat",
    "cmaes": f"{__name__}._cmaes",
    "de": f"{__name__}._de",
    "loudness_update": f"{__name__}._bat",
    "pulse_rate": f"{__name__}._bat",
    "random_search": f"{__name__}._random_search",
    "rank_weights": f"{__name__}._samba",
    "reflect_into_bounds": f"{__name__}._problem",
    "samba": f"{__name__}._samba",
    "update_modification_probabilities": f"{__name__}._samba",
}

__all__ = sorted([*_EXPORTS, "OPTIMIZER_NAMES"])


__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)


if TYPE_CHECKING:  # what the names are, for type checkers and editors
    from taskspace_fsmc.optimize._bat import bat, loudness_update, pulse_rate  # noqa: F401
    from taskspace_fsmc.optimize._cmaes import cmaes  # noqa: F401
    from taskspace_fsmc.optimize._de import de  # noqa: F401
    from taskspace_fsmc.optimize._problem import OptimizeResult, reflect_into_bounds  # noqa: F401
    from taskspace_fsmc.optimize._random_search import random_search  # noqa: F401
    from taskspace_fsmc.optimize._registry import OPTIMIZERS  # noqa: F401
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
