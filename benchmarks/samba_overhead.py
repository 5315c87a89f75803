"""The optimizers' own CPU time per 10,000 evaluations, the objective's time subtracted.

Issue 19's target (c) is SAMBA's overhead: the CPU seconds the optimizer spends between
calls of the objective. This script runs each optimizer on cheap vectorized objectives
(sphere, ellipsoid with condition 1e6, Rastrigin, and the last two rotated) in 10-D and
20-D, times the objective's calls separately with ``time.process_time`` and prints

    own CPU seconds per 10,000 evaluations = (CPU of the run - CPU in the objective) / nfev * 1e4

for samba (``variant="default"``), samba-paper (``variant="paper"``), and, as the same-run
baseline, random search and CMA-ES (:func:`taskspace_fsmc.optimize.cmaes`, only if the
``cma`` package is installed). Each cell is the median over ``--repeats`` seeds. CPU time, not
wall time, so a loaded machine inflates it less; still, pin the process to one core
(``taskset -c 1 python -m benchmarks.samba_overhead``) and compare figures of one run only.

Usage::

    python -m benchmarks.samba_overhead                     # 20,000 evaluations, 3 seeds
    python -m benchmarks.samba_overhead --evals 10000 --repeats 5 --dims 10
    python -m benchmarks.samba_overhead --optimizers samba,samba-paper --profile samba
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import time
from collections.abc import Callable

import numpy as np

from taskspace_fsmc.optimize import cmaes, random_search, samba

Objective = Callable[[np.ndarray], np.ndarray]


def sphere(X: np.ndarray) -> np.ndarray:
    return np.sum((X - 0.3) ** 2, axis=-1)


def ellipsoid(X: np.ndarray) -> np.ndarray:
    d = X.shape[-1]
    w = 10.0 ** (6.0 * np.arange(d) / (d - 1))
    return np.sum(w * (X - 0.3) ** 2, axis=-1)


def rastrigin(X: np.ndarray) -> np.ndarray:
    Z = X - 0.3
    return 10.0 * X.shape[-1] + np.sum(Z**2 - 10.0 * np.cos(2.0 * np.pi * Z), axis=-1)


@functools.cache
def _rotation(dim: int) -> np.ndarray:
    """A fixed random rotation per dimension (QR of a Gaussian matrix, seed = dim)."""
    return np.linalg.qr(np.random.default_rng(dim).standard_normal((dim, dim)))[0]


def rotated(fun: Objective) -> Objective:
    """``fun`` in rotated coordinates about 0.3: not separable, so SAMBA's coordinate search
    (``separable``, which solves the three above in a few batches) does not run and the
    swarm, polish and strategies carry the run."""
    def rot(X: np.ndarray) -> np.ndarray:
        R = _rotation(X.shape[-1])
        return fun((X - 0.3) @ R.T + 0.3)

    return rot


OBJECTIVES: dict[str, Objective] = {"sphere": sphere, "ellipsoid": ellipsoid,
                                    "rastrigin": rastrigin,
                                    "rot-ellipsoid": rotated(ellipsoid),
                                    "rot-rastrigin": rotated(rastrigin)}


class TimedObjective:
    """A vectorized objective that adds up the CPU time spent inside it."""

    def __init__(self, fun: Objective):
        self.fun = fun
        self.seconds = 0.0
        self.nfev = 0

    def __call__(self, X: np.ndarray) -> np.ndarray:
        t0 = time.process_time()
        out = self.fun(X)
        self.seconds += time.process_time() - t0
        self.nfev += X.shape[0]
        return out


def _samba(variant: str) -> Callable[..., object]:
    def run(f: TimedObjective, dim: int, evals: int, seed: int) -> object:
        return samba(f, [(-5.0, 5.0)] * dim, max_evals=evals, seed=seed, vectorized=True,
                     variant=variant)  # type: ignore[arg-type]

    return run


def _random(f: TimedObjective, dim: int, evals: int, seed: int) -> object:
    return random_search(f, [(-5.0, 5.0)] * dim, max_evals=evals, seed=seed, vectorized=True)


def _cma(f: TimedObjective, dim: int, evals: int, seed: int) -> object:
    return cmaes(f, [(-5.0, 5.0)] * dim, max_evals=evals, seed=seed, vectorized=True)


RUNNERS: dict[str, Callable[..., object]] = {"samba": _samba("default"),
                                             "samba-paper": _samba("paper"),
                                             "random": _random}
if importlib.util.find_spec("cma") is not None:
    RUNNERS["cma"] = _cma


def own_seconds_per_10k(name: str, objective: str, dim: int, evals: int, seed: int) -> float:
    """One run: the optimizer's own CPU seconds per 10,000 evaluations."""
    f = TimedObjective(OBJECTIVES[objective])
    t0 = time.process_time()
    RUNNERS[name](f, dim, evals, seed)
    total = time.process_time() - t0
    return 1e4 * (total - f.seconds) / max(f.nfev, 1)


def table(names: list[str], dims: list[int], evals: int, repeats: int) -> list[str]:
    cases = [(o, d) for d in dims for o in OBJECTIVES]
    head = f"{'optimizer':<12}" + "".join(f"{f'{o} {d}-D':>19}" for o, d in cases)
    lines = [f"own CPU seconds per 10,000 evaluations ({evals} evaluations, median of "
             f"{repeats} seeds)", head]
    for name in names:
        cells = [float(np.median([own_seconds_per_10k(name, o, d, evals, s)
                                  for s in range(repeats)])) for o, d in cases]
        lines.append(f"{name:<12}" + "".join(f"{c:>19.3f}" for c in cells))
    return lines


def profile(name: str, dim: int, evals: int) -> None:
    """cProfile of one run on the rotated ellipsoid, the 25 functions with the most own
    time."""
    import cProfile
    import pstats

    f = TimedObjective(OBJECTIVES["rot-ellipsoid"])
    prof = cProfile.Profile()
    prof.runcall(RUNNERS[name], f, dim, evals, 0)
    pstats.Stats(prof).sort_stats("tottime").print_stats(25)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--optimizers", default=",".join(RUNNERS),
                    help=f"comma-separated, of {', '.join(RUNNERS)}")
    ap.add_argument("--dims", default="10,20")
    ap.add_argument("--evals", type=int, default=20_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--profile", metavar="OPTIMIZER",
                    help="instead of the table: cProfile one run on the ellipsoid")
    args = ap.parse_args(argv)
    names = [n for n in args.optimizers.split(",") if n]
    unknown = [n for n in names if n not in RUNNERS]
    if unknown:
        ap.error(f"unknown optimizer(s) {unknown}; known: {list(RUNNERS)}")
    dims = [int(d) for d in args.dims.split(",")]
    if args.profile:
        profile(args.profile, dims[0], args.evals)
        return
    print("\n".join(table(names, dims, args.evals, args.repeats)))


if __name__ == "__main__":
    main()
