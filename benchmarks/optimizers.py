"""Compare SAMBA with other derivative-free optimizers at one evaluation budget.

Peers: our ``samba`` with its defaults (the swarm on 80 % of the budget, then an L-BFGS-B
polish of the best point on the rest), without the polish (``samba-nopolish``, the swarm
alone on the whole budget), with the other reading of eq. 49 (``samba-acceptance``), with
modification 1's greedy selection (``samba-greedy``) and with the defaults before the
spread-scaled walk (``samba-v1``, see ``SAMBA_V1``, no polish); our ``bat``; niapy's
BatAlgorithm and HybridBatAlgorithm; SciPy's differential_evolution (popsize 5,
polish=False: SciPy runs its polish after the generations, where this budget leaves it
nothing); CMA-ES with IPOP restarts (``cma.fmin2``, incpopsize=2); uniform random search
(the floor).

Cases: sphere, Rosenbrock, Rastrigin, Ackley and Griewank in each of ``--dims``, plain and
with the optimum moved to a fixed seeded point inside the box (2 x 5 x len(dims) cases).
Every run gets the same budget, counted by a wrapper that stops the optimizer (a private
exception) when the budget is spent and keeps the best value seen, so no optimizer can use
more evaluations than the others.

Usage::

    python -m benchmarks.optimizers                 # 10,000 evaluations, 10 seeds, dims 10,30
    python -m benchmarks.optimizers --quick         # smoke test: small budget, 2 seeds, dim 5
    python -m benchmarks.optimizers --json out.json
    python -m benchmarks.optimizers --report out.json  # print a saved run again
    # re-run only samba (5 seeds); every other column comes from the saved peer runs:
    python -m benchmarks.optimizers --reuse benchmarks/peers-10k.json --only samba --seeds 5
    # the same with samba options other than the defaults (a JSON dict of keywords):
    python -m benchmarks.optimizers --reuse benchmarks/peers-10k.json --only samba \
        --samba-kw '{"population": 20}'

``--reuse FILE`` takes the per-(case, optimizer, seed) final values of a file saved with
``--json`` (``benchmarks/peers-10k.json`` holds every peer at the full settings) for every
optimizer not named by ``--only`` (default ``--only``: the optimizers the file lacks, here
the five samba columns); without ``--optimizers`` the table has the ``--only`` ones and
those in the file. It fails if a needed run is not in the file. The peers
are deterministic per seed, so a reused column equals a fresh one.

Needs numpy, scipy, niapy and cma (the ``bench`` extra).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import sys
import time
import warnings
import zlib
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from taskspace_fsmc.optimize import bat, samba

# --------------------------------------------------------------------------- test functions


def sphere(X: np.ndarray) -> np.ndarray:
    return np.sum(X**2, axis=-1)


def rosenbrock(X: np.ndarray) -> np.ndarray:
    return np.sum(100.0 * (X[..., 1:] - X[..., :-1] ** 2) ** 2 + (1.0 - X[..., :-1]) ** 2, axis=-1)


def rastrigin(X: np.ndarray) -> np.ndarray:
    return 10.0 * X.shape[-1] + np.sum(X**2 - 10.0 * np.cos(2.0 * np.pi * X), axis=-1)


def ackley(X: np.ndarray) -> np.ndarray:
    d = X.shape[-1]
    a = -20.0 * np.exp(-0.2 * np.sqrt(np.sum(X**2, axis=-1) / d))
    return a - np.exp(np.sum(np.cos(2.0 * np.pi * X), axis=-1) / d) + 20.0 + math.e


def griewank(X: np.ndarray) -> np.ndarray:
    i = np.sqrt(np.arange(1, X.shape[-1] + 1))
    return 1.0 + np.sum(X**2, axis=-1) / 4000.0 - np.prod(np.cos(X / i), axis=-1)


#: name -> (function, half-open box (low, high) per coordinate, location of the optimum)
FUNCTIONS: dict[str, tuple[Callable[[np.ndarray], np.ndarray], tuple[float, float], float]] = {
    "sphere": (sphere, (-5.12, 5.12), 0.0),
    "rosenbrock": (rosenbrock, (-5.0, 10.0), 1.0),
    "rastrigin": (rastrigin, (-5.12, 5.12), 0.0),
    "ackley": (ackley, (-32.768, 32.768), 0.0),
    "griewank": (griewank, (-600.0, 600.0), 0.0),
}


@dataclass(frozen=True)
class Case:
    """One benchmark problem: a function, a dimension, and an optional shift of its optimum."""

    function: str
    dim: int
    shifted: bool

    @property
    def name(self) -> str:
        return f"{self.function}-{self.dim}{'-shift' if self.shifted else ''}"

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        _, (lo, hi), _ = FUNCTIONS[self.function]
        return np.full(self.dim, lo), np.full(self.dim, hi)

    def offset(self) -> np.ndarray:
        """x - offset is fed to the function; the optimum lies inside the middle 80% of the box."""
        if not self.shifted:
            return np.zeros(self.dim)
        _, (lo, hi), x_opt = FUNCTIONS[self.function]
        rng = np.random.default_rng(zlib.crc32(self.name.encode()))
        width = hi - lo
        new_opt = rng.uniform(lo + 0.1 * width, hi - 0.1 * width, self.dim)
        return new_opt - x_opt


class _BudgetExhausted(Exception):
    """Raised inside an optimizer when the benchmark's budget is spent."""


class Budget:
    """Counts evaluations of one case, stops at ``budget``, keeps the best value seen.

    Accepts one point ``(dim,)`` or a batch ``(n, dim)``; a batch that crosses the budget is
    evaluated up to the budget, then the run is stopped.
    """

    def __init__(self, case: Case, budget: int):
        self.f = FUNCTIONS[case.function][0]
        self.offset = case.offset()
        self.budget = budget
        self.nfev = 0
        self.best = math.inf

    def __call__(self, x: np.ndarray) -> np.ndarray | float:
        x = np.asarray(x, dtype=float)
        batch = x.ndim == 2
        X = x if batch else x[None, :]
        room = self.budget - self.nfev
        if room <= 0:
            raise _BudgetExhausted
        X = X[:room]
        vals = self.f(X - self.offset)
        self.nfev += X.shape[0]
        finite = vals[np.isfinite(vals)]
        if finite.size:
            self.best = min(self.best, float(finite.min()))
        if X.shape[0] < (x.shape[0] if batch else 1):
            raise _BudgetExhausted
        return vals if batch else float(vals[0])


# --------------------------------------------------------------------------- optimizers


#: Extra keywords for the "samba" column (``--samba-kw``); empty: the defaults.
SAMBA_KW: dict[str, object] = {}


def run_samba(f: Budget, lo: np.ndarray, hi: np.ndarray, seed: int, budget: int) -> None:
    samba(f, list(zip(lo, hi, strict=True)), max_evals=budget, seed=seed, vectorized=True,
          **SAMBA_KW)


#: SAMBA's defaults before the spread-scaled walk (commit 6f865ad): the walk (44) scaled by
#: 0.1 of the bound widths, velocities updated whether or not a move is accepted, r0 = 0.5,
#: alpha = 0.9, 40 bats, and (before commit of the polish) no polish.
SAMBA_V1 = {"walk": "width", "velocity": "always", "pulse_rate": 0.5, "alpha": 0.9,
            "population": 40, "polish": 0.0}


def _samba_variant(**options: object) -> Callable[[Budget, np.ndarray, np.ndarray, int, int], None]:
    """A samba column with fixed options other than the defaults."""

    def run(f: Budget, lo: np.ndarray, hi: np.ndarray, seed: int, budget: int) -> None:
        samba(f, list(zip(lo, hi, strict=True)), max_evals=budget, seed=seed, vectorized=True,
              **options)

    return run


def run_bat(f: Budget, lo: np.ndarray, hi: np.ndarray, seed: int, budget: int) -> None:
    bat(f, list(zip(lo, hi, strict=True)), max_evals=budget, seed=seed, vectorized=True)


def _niapy(algorithm_name: str) -> Callable[[Budget, np.ndarray, np.ndarray, int, int], None]:
    def run(f: Budget, lo: np.ndarray, hi: np.ndarray, seed: int, budget: int) -> None:
        import niapy.algorithms.basic as basic
        import niapy.algorithms.modified as modified
        from niapy.problems import Problem
        from niapy.task import Task

        class _P(Problem):
            def _evaluate(self, x: np.ndarray) -> float:
                return f(x)

        cls = getattr(basic, algorithm_name, None) or getattr(modified, algorithm_name)
        task = Task(problem=_P(lo.size, lo, hi), max_evals=budget)
        cls(seed=seed).run(task)

    return run


def run_de(f: Budget, lo: np.ndarray, hi: np.ndarray, seed: int, budget: int) -> None:
    from scipy.optimize import differential_evolution

    maxiter = budget // (5 * lo.size) + 2
    differential_evolution(f, list(zip(lo, hi, strict=True)), popsize=5, polish=False,
                           maxiter=maxiter, tol=0.0, atol=0.0, seed=seed)


def run_cma(f: Budget, lo: np.ndarray, hi: np.ndarray, seed: int, budget: int) -> None:
    import cma

    rng = np.random.default_rng(seed)
    x0 = rng.uniform(lo, hi)
    opts = {"bounds": [list(lo), list(hi)], "seed": seed + 1, "maxfevals": budget,
            "verbose": -9, "verb_log": 0, "verb_disp": 0}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cma.fmin2(f, x0, 0.3 * float(np.mean(hi - lo)), opts, restarts=9, incpopsize=2)


def run_random(f: Budget, lo: np.ndarray, hi: np.ndarray, seed: int, budget: int) -> None:
    rng = np.random.default_rng(seed)
    left = budget
    while left > 0:
        n = min(1000, left)
        f(lo + rng.random((n, lo.size)) * (hi - lo))
        left -= n


OPTIMIZERS: dict[str, Callable[[Budget, np.ndarray, np.ndarray, int, int], None]] = {
    "samba": run_samba,
    "samba-nopolish": _samba_variant(polish=0.0),
    "samba-acceptance": _samba_variant(alpha_schedule="acceptance"),
    "samba-greedy": _samba_variant(mod1_selection="greedy"),
    "samba-v1": _samba_variant(**SAMBA_V1),
    "bat": run_bat,
    "niapy-BA": _niapy("BatAlgorithm"),
    "niapy-HBA": _niapy("HybridBatAlgorithm"),
    "scipy-DE": run_de,
    "cma-IPOP": run_cma,
    "random": run_random,
}


@dataclass(frozen=True)
class Run:
    case: str
    optimizer: str
    seed: int
    best: float
    nfev: int
    seconds: float


def run_one(job: tuple[Case, str, int, int, dict]) -> Run:
    """One optimizer on one case with one seed; never raises for the budget stop."""
    case, name, seed, budget, samba_kw = job
    SAMBA_KW.clear()
    SAMBA_KW.update(samba_kw)
    f = Budget(case, budget)
    lo, hi = case.bounds()
    t0 = time.perf_counter()
    try:
        OPTIMIZERS[name](f, lo, hi, seed, budget)
    except _BudgetExhausted:
        pass
    return Run(case.name, name, seed, f.best, f.nfev, time.perf_counter() - t0)


# --------------------------------------------------------------------------- reporting


def summarise(runs: list[Run], cases: list[Case], names: list[str]) -> dict[str, dict[str, dict]]:
    """case -> optimizer -> median, best, median nfev, total seconds."""
    out: dict[str, dict[str, dict]] = {}
    for case in cases:
        out[case.name] = {}
        for name in names:
            rs = [r for r in runs if r.case == case.name and r.optimizer == name]
            vals = np.array([r.best for r in rs])
            out[case.name][name] = {
                "median": float(np.median(vals)),
                "best": float(np.min(vals)),
                "nfev": int(np.median([r.nfev for r in rs])),
                "seconds": float(sum(r.seconds for r in rs)),
            }
    return out


def _fmt(v: float) -> str:
    return f"{v:.3g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.1e}"


def print_report(table: dict[str, dict[str, dict]], names: list[str], budget: int,
                 seeds: int) -> dict[str, object]:
    print(f"\nMedian final value over {seeds} seeds at {budget} evaluations (best in brackets)\n")
    width = 19
    print(f"{'case':<22}" + "".join(f"{n:>{width}}" for n in names))
    for case, row in table.items():
        cells = "".join(f"{_fmt(row[n]['median']) + ' (' + _fmt(row[n]['best']) + ')':>{width}}"
                        for n in names)
        print(f"{case:<22}{cells}")
    print(f"\n{'evaluations (median)':<22}"
          + "".join(f"{int(np.median([row[n]['nfev'] for row in table.values()])):>{width}}"
                    for n in names))
    print(f"{'wall time, s (total)':<22}"
          + "".join(f"{sum(row[n]['seconds'] for row in table.values()):>{width}.1f}"
                    for n in names))

    def tally(other: str) -> tuple[int, int, int]:
        win = tie = loss = 0
        for row in table.values():
            a, b = row["samba"]["median"], row[other]["median"]
            if math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12):
                tie += 1
            elif a < b:
                win += 1
            else:
                loss += 1
        return win, tie, loss

    n_cases = len(table)
    summary: dict[str, object] = {"cases": n_cases}
    print(f"\nSummary (samba's median vs each peer's median, {n_cases} cases: wins/ties/losses)")
    for other in names:
        if other == "samba":
            continue
        w, t, lo = tally(other)
        summary[f"vs {other}"] = {"wins": w, "ties": t, "losses": lo}
        print(f"  vs {other:<14} {w:>3} wins {t:>3} ties {lo:>3} losses")
    if "random" in names:
        lost = [c for c, row in table.items() if row["samba"]["median"] > row["random"]["median"]]
        summary["loses to random on"] = lost
        print(f"  loses to random search on: {', '.join(lost) if lost else 'no case'}")
    if "cma-IPOP" in names:
        print("\n  gap to CMA-ES (IPOP), by median: samba / cma-IPOP")
        gaps = {}
        for c, row in table.items():
            a, b = row["samba"]["median"], row["cma-IPOP"]["median"]
            gaps[c] = [a, b]
            print(f"    {c:<22} {_fmt(a):>10} vs {_fmt(b):>10}")
        summary["gap to cma"] = gaps
    return summary


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--budget", type=int, default=10_000, help="evaluations per run (10000)")
    p.add_argument("--seeds", type=int, default=10, help="seeds per case (10)")
    p.add_argument("--dims", default="10,30", help="comma-separated dimensions (10,30)")
    p.add_argument("--optimizers", default=None,
                   help="comma-separated subset of: " + ", ".join(OPTIMIZERS)
                   + " (default: all; with --reuse and --only: those named by --only and "
                   "those saved in the --reuse file)")
    p.add_argument("--functions", default=",".join(FUNCTIONS), help="comma-separated subset")
    p.add_argument("--quick", action="store_true",
                   help="smoke test: budget 1000, 2 seeds, dim 5 (unless given)")
    p.add_argument("--workers", type=int, default=2, help="processes (2)")
    p.add_argument("--json", metavar="FILE", help="save every run and the summary as JSON")
    p.add_argument("--report", metavar="FILE",
                   help="print the table and summary of a file saved with --json; run nothing")
    p.add_argument("--reuse", metavar="FILE",
                   help="take the runs of optimizers not named by --only from FILE (--json)")
    p.add_argument("--only", metavar="NAMES",
                   help="with --reuse: comma-separated optimizers to run (default: those "
                   "not in the --reuse file)")
    p.add_argument("--samba-kw", metavar="JSON", default="{}",
                   help="keywords for the samba column, a JSON dict (default: {})")
    args = p.parse_args(argv)
    if args.report:
        with open(args.report) as fh:
            saved = json.load(fh)
        table = saved["table"]
        print_report(table, list(next(iter(table.values()))), saved["budget"], saved["seeds"])
        return 0
    if args.quick:
        defaults = {"budget": 10_000, "seeds": 10, "dims": "10,30"}
        args.budget = 1000 if args.budget == defaults["budget"] else args.budget
        args.seeds = 2 if args.seeds == defaults["seeds"] else args.seeds
        args.dims = "5" if args.dims == defaults["dims"] else args.dims
    only = args.only.split(",") if args.only else None
    saved: dict | None = None
    if args.reuse:
        with open(args.reuse) as fh:
            saved = json.load(fh)
    if args.optimizers is not None:
        names = args.optimizers.split(",")
    elif saved is not None and only is not None:
        have = {r["optimizer"] for r in saved["runs"]} | set(only)
        names = [n for n in OPTIMIZERS if n in have] + [n for n in only if n not in OPTIMIZERS]
    else:
        names = list(OPTIMIZERS)
    unknown = [n for n in names if n not in OPTIMIZERS]
    if unknown:
        p.error(f"unknown optimizers {unknown}; choose from {list(OPTIMIZERS)}")
    if "samba" not in names:
        names.insert(0, "samba")
    functions = args.functions.split(",")
    if any(fn not in FUNCTIONS for fn in functions):
        p.error(f"functions must be among {list(FUNCTIONS)}")
    if args.budget < 1 or args.seeds < 1 or args.workers < 1:
        p.error("--budget, --seeds and --workers must be positive")
    try:
        dims = [int(d) for d in args.dims.split(",")]
    except ValueError:
        p.error(f"--dims must be comma-separated ints, got {args.dims!r}")
    try:
        samba_kw = json.loads(args.samba_kw)
    except json.JSONDecodeError as exc:
        p.error(f"--samba-kw must be a JSON dict: {exc}")
    if not isinstance(samba_kw, dict):
        p.error(f"--samba-kw must be a JSON dict, got {args.samba_kw!r}")
    cases = [Case(fn, d, s) for d in dims for s in (False, True) for fn in functions]
    runs: list[Run] = []
    to_run = names
    if args.only and not args.reuse:
        p.error("--only needs --reuse")
    if saved is not None:
        in_file = {r["optimizer"] for r in saved["runs"]}
        to_run = only if only is not None else [n for n in names if n not in in_file]
        if any(n not in names for n in to_run):
            p.error(f"--only must be a subset of the optimizers {names}")
        if saved["budget"] != args.budget:
            p.error(f"{args.reuse} was run with budget {saved['budget']}, not {args.budget}")
        by_key = {(r["case"], r["optimizer"], r["seed"]): r for r in saved["runs"]}
        missing = []
        for c in cases:
            for n in names:
                if n in to_run:
                    continue
                for seed in range(args.seeds):
                    r = by_key.get((c.name, n, seed))
                    if r is None:
                        missing.append((c.name, n, seed))
                    else:
                        runs.append(Run(**r))
        if missing:
            p.error(f"{args.reuse} lacks {len(missing)} runs, e.g. {missing[:3]}; "
                    "add them to --only or drop them from --optimizers")
    jobs = [(c, n, s, args.budget, samba_kw)
            for c in cases for s in range(args.seeds) for n in names if n in to_run]
    t0 = time.perf_counter()
    ctx = mp.get_context("spawn")
    with ctx.Pool(args.workers) as pool:
        for k, run in enumerate(pool.imap_unordered(run_one, jobs, chunksize=1), 1):
            runs.append(run)
            if k % max(1, len(jobs) // 50) == 0 or k == len(jobs):
                print(f"\r{k}/{len(jobs)} runs, {time.perf_counter() - t0:.0f} s",
                      end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    table = summarise(runs, cases, names)
    summary = print_report(table, names, args.budget, args.seeds)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"budget": args.budget, "seeds": args.seeds, "dims": dims,
                       "samba_kw": samba_kw, "reused_from": args.reuse,
                       "ran": to_run, "table": table, "summary": summary,
                       "runs": [asdict(r) for r in runs]}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
