"""SAMBA on COCO's ``bbob`` suite against CMA-ES, DE, the bat family and random search.

The suite: COCO's 24 noiseless ``bbob`` functions (``coco-experiment``, imported as
``cocoex``; works offline), in ``--dims`` (5, 10, 20), instances 1-3, 5 seeds per instance
(15 runs per function and dimension), bounds [-5, 5], a budget of ``--budget-factor`` x dim
evaluations (1,000). Every optimizer sees the same budget, counted by a wrapper that stops it
(the private exception of :mod:`benchmarks.optimizers`) when the budget is spent.

Optimizers (the runners of :mod:`benchmarks.optimizers`, same settings): ``samba`` (our
default), ``samba-paper`` (``variant="paper"``, the algorithm before issue 19), CMA-ES with
IPOP restarts (``cma.fmin2``, 9 restarts, incpopsize 2), SciPy's differential evolution
(popsize 5, no polish), niapy's HybridBatAlgorithm, our ``bat`` and uniform random search.

Outputs (in ``--out``, default ``bbob-out``):

- ``exdata/<optimizer>/``: COCO's own data format, written by ``cocoex.Observer("bbob")``;
  post-process it with ``python -m cocopp bbob-out/exdata/samba bbob-out/exdata/cma-IPOP``.
  Runs taken over with ``--reuse`` are not re-logged (their COCO data is where the first
  run wrote it).
- ``bbob.json``: every run (final error ``f - f_opt``, evaluations, seconds, seconds spent
  in the objective, and the evaluation at which each of 51 targets ``10^2 ... 10^-8`` was
  first reached), plus the summary.
- ``ecdf.png``: runtime ECDF per dimension, the fraction of (run, target) pairs reached
  against evaluations / dim (COCO's standard plot, from the targets above).
- The tables printed: mean rank by median final error (errors below 1e-8, COCO's final
  target, count as equal), per function group; wins/ties/losses of samba against each peer;
  the fraction of runs reaching 1e-1, 1e-3, 1e-5, 1e-8; each optimizer's own overhead
  (wall time minus time in the objective) per 10,000 evaluations.

Usage::

    python -m benchmarks.bbob                          # the full run: 5, 10, 20-D
    python -m benchmarks.bbob --quick                  # smoke test: 2-D, f1,f8,f15, 1 seed
    python -m benchmarks.bbob --dims 10 --functions 10-14,7
    python -m benchmarks.bbob --report bbob-out/bbob.json   # print a saved run again
    # re-run only samba; every other optimizer comes from a saved run:
    python -m benchmarks.bbob --reuse benchmarks/bbob-peers.json --only samba
    python -m benchmarks.bbob --reuse benchmarks/bbob-peers.json --only samba \
        --samba-kw '{"restarts": false}'

Needs numpy, scipy, matplotlib, niapy, cma, coco-experiment (the ``bench`` extra).
Runs in one process (no pool: the machines this runs on are shared).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from benchmarks.optimizers import (
    _BudgetExhausted,
    _niapy,
    run_bat,
    run_cma,
    run_de,
    run_random,
)
from taskspace_fsmc.optimize import samba

#: COCO's five groups of bbob functions.
GROUPS: dict[str, tuple[int, ...]] = {
    "separable f1-f5": (1, 2, 3, 4, 5),
    "moderate f6-f9": (6, 7, 8, 9),
    "ill-conditioned f10-f14": (10, 11, 12, 13, 14),
    "multimodal f15-f19": (15, 16, 17, 18, 19),
    "weak structure f20-f24": (20, 21, 22, 23, 24),
}
NAMES = {1: "sphere", 2: "ellipsoid", 3: "Rastrigin", 4: "Bueche-Rastrigin", 5: "linear slope",
         6: "attractive sector", 7: "step ellipsoid", 8: "Rosenbrock", 9: "Rosenbrock rot.",
         10: "ellipsoid rot.", 11: "discus", 12: "bent cigar", 13: "sharp ridge",
         14: "different powers", 15: "Rastrigin rot.", 16: "Weierstrass", 17: "Schaffer F7",
         18: "Schaffer F7 cond.", 19: "Griewank-Rosenbrock", 20: "Schwefel", 21: "Gallagher 101",
         22: "Gallagher 21", 23: "Katsuura", 24: "Lunacek"}
#: COCO's 51 targets on the error f - f_opt: 10^2 down to 10^-8, five per decade.
TARGETS = 10.0 ** np.linspace(2.0, -8.0, 51)
#: errors at or below COCO's final target count as equal when ranking
FLOOR = 1e-8
REPORT_TARGETS = (1e-1, 1e-3, 1e-5, 1e-8)
INSTANCES = (1, 2, 3)

Runner = Callable[..., None]


def _samba_runner(**options: object) -> Runner:
    def run(f, lo, hi, seed, budget) -> None:
        samba(f, list(zip(lo, hi, strict=True)), max_evals=budget, seed=seed, vectorized=True,
              **{**options, **SAMBA_KW})

    return run


#: extra samba keywords from ``--samba-kw`` (the ``samba`` column only)
SAMBA_KW: dict[str, object] = {}


def _paper_runner(f, lo, hi, seed, budget) -> None:
    samba(f, list(zip(lo, hi, strict=True)), max_evals=budget, seed=seed, vectorized=True,
          variant="paper")


OPTIMIZERS: dict[str, Runner] = {
    "samba": _samba_runner(),
    "samba-paper": _paper_runner,
    "cma-IPOP": run_cma,
    "scipy-DE": run_de,
    "niapy-HBA": _niapy("HybridBatAlgorithm"),
    "bat": run_bat,
    "random": run_random,
}


class BBOBBudget:
    """A cocoex problem under a hard budget: ``f(x)`` or ``f(X)`` like benchmarks.optimizers.

    Keeps the best error ``f - f_opt``, the evaluation at which each of :data:`TARGETS` was
    first reached (-1: never) and the time spent inside the objective.
    """

    def __init__(self, problem, budget: int, f_opt: float):
        self.problem = problem
        self.budget = budget
        self.f_opt = f_opt
        self.nfev = 0
        self.best = math.inf
        self.hits = np.full(TARGETS.size, -1, dtype=np.int64)
        self.seconds_in_f = 0.0

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        batch = x.ndim == 2
        X = x if batch else x[None, :]
        room = self.budget - self.nfev
        if room <= 0:
            raise _BudgetExhausted
        X = X[:room]
        t0 = time.perf_counter()
        vals = np.array([self.problem(xi) for xi in X], dtype=float)
        self.seconds_in_f += time.perf_counter() - t0
        err = np.where(np.isfinite(vals), vals - self.f_opt, np.inf)
        run_min = np.minimum.accumulate(np.minimum(err, self.best))
        open_ = self.hits < 0
        if open_.any() and run_min[-1] <= TARGETS[open_].max():
            reached = run_min[None, :] <= TARGETS[open_, None]
            first = np.where(reached.any(axis=1), self.nfev + reached.argmax(axis=1) + 1, -1)
            self.hits[open_] = first
        self.best = float(run_min[-1])
        self.nfev += X.shape[0]
        if X.shape[0] < (x.shape[0] if batch else 1):
            raise _BudgetExhausted
        return vals if batch else float(vals[0])


@dataclass
class Run:
    function: int
    dim: int
    instance: int
    seed: int
    optimizer: str
    error: float
    nfev: int
    seconds: float
    seconds_in_f: float
    hits: list[int] = field(repr=False)


def parse_functions(text: str) -> list[int]:
    """'1-5,7,10-14' -> [1, 2, 3, 4, 5, 7, 10, 11, 12, 13, 14]."""
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b or a) + 1))
    if any(not 1 <= f <= 24 for f in out):
        raise ValueError(f"bbob functions are 1..24, got {text!r}")
    return list(dict.fromkeys(out))  # in the order given (a long run saves as it goes)


def f_opt_of(function: int, dim: int, instance: int) -> float:
    """The optimal value of a bbob problem (from cocoex's BareProblem)."""
    import cocoex

    return float(cocoex.BareProblem("bbob", function, dim, instance).best_value())


def make_observer(name: str, exdata: str | None):
    """A COCO observer writing into ``<exdata>/<name>`` (None: no COCO data).

    cocoex writes below ``exdata/`` of the working directory, so :func:`main` works in
    ``--out``, the parent of ``exdata``; an existing folder of that name gets a suffix
    (``samba_001``).
    """
    if exdata is None:
        return None
    import cocoex

    if os.path.abspath(os.path.dirname(exdata)) != os.getcwd():
        raise RuntimeError(f"cocoex writes into ./exdata; work in {os.path.dirname(exdata)}")
    return cocoex.Observer("bbob", f"result_folder: {name} algorithm_name: {name}")


def run_optimizer(name: str, functions: list[int], dim: int, seeds: int, budget_factor: int,
                  observer=None, progress: bool = True, first_seed: int = 0) -> list[Run]:
    """All runs of one optimizer in one dimension (logged by ``observer`` if given): seeds
    ``first_seed`` ... ``first_seed + seeds - 1`` of each instance."""
    import cocoex

    suite = cocoex.Suite("bbob", "", f"dimensions: {dim} "
                         f"function_indices: {','.join(map(str, functions))} "
                         f"instance_indices: {','.join(map(str, INSTANCES))}")
    runs: list[Run] = []
    t_start = time.perf_counter()
    jobs = [(f, i, s) for f in functions for i in INSTANCES
            for s in range(first_seed, first_seed + seeds)]
    budget = budget_factor * dim
    for k, (f, i, s) in enumerate(jobs, 1):
        problem = suite.get_problem_by_function_dimension_instance(f, dim, i)
        if observer is not None:
            problem.observe_with(observer)
        seed = 100 * i + s
        wrapped = BBOBBudget(problem, budget, f_opt_of(f, dim, i))
        lo, hi = np.asarray(problem.lower_bounds, float), np.asarray(problem.upper_bounds, float)
        t0 = time.perf_counter()
        try:
            OPTIMIZERS[name](wrapped, lo, hi, seed, budget)
        except _BudgetExhausted:
            pass
        seconds = time.perf_counter() - t0
        problem.free()
        runs.append(Run(f, dim, i, seed, name, wrapped.best, wrapped.nfev, seconds,
                        wrapped.seconds_in_f, wrapped.hits.tolist()))
        if progress and (k % 15 == 0 or k == len(jobs)):
            print(f"\r{name} {dim}-D: {k}/{len(jobs)} runs, {time.perf_counter() - t_start:.0f} s",
                  end="", file=sys.stderr, flush=True)
    if progress:
        print(file=sys.stderr)
    return runs


# --------------------------------------------------------------------------- reporting


def _fmt(v: float) -> str:
    return f"{v:.3g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.1e}"


def medians(runs: list[Run], names: list[str]) -> dict[tuple[int, int], dict[str, float]]:
    """(dim, function) -> optimizer -> median final error."""
    groups: dict[tuple[int, int], dict[str, list[float]]] = {}
    for r in runs:
        if r.optimizer in names:
            groups.setdefault((r.dim, r.function), {}).setdefault(r.optimizer, []).append(r.error)
    return {k: {n: float(np.median(v[n])) for n in names if n in v} for k, v in groups.items()}


def _ranks(row: dict[str, float], names: list[str]) -> dict[str, float]:
    """Ranks 1..n by error floored at FLOOR, ties sharing the mean rank."""
    vals = {n: max(row[n], FLOOR) for n in names}
    out = {}
    for n in names:
        better = sum(1 for m in names if vals[m] < vals[n])
        equal = sum(1 for m in names if vals[m] == vals[n])
        out[n] = better + (equal + 1) / 2.0
    return out


def mean_ranks(med, names: list[str], dim: int, functions: list[int]) -> dict[str, float]:
    rows = [med[(dim, f)] for f in functions if (dim, f) in med]
    if not rows:
        return {}
    ranks = [_ranks(row, names) for row in rows]
    return {n: float(np.mean([r[n] for r in ranks])) for n in names}


def tally(med, a: str, b: str, keys) -> tuple[int, int, int]:
    """Wins, ties, losses of a against b by median error floored at FLOOR."""
    w = t = lo = 0
    for k in keys:
        x, y = max(med[k][a], FLOOR), max(med[k][b], FLOOR)
        if math.isclose(x, y, rel_tol=1e-9):
            t += 1
        elif x < y:
            w += 1
        else:
            lo += 1
    return w, t, lo


def fraction_reached(runs: list[Run], name: str, dim: int, target: float) -> float:
    rs = [r for r in runs if r.optimizer == name and r.dim == dim]
    return float(np.mean([r.error <= target for r in rs])) if rs else math.nan


def overhead_per_10k(runs: list[Run], name: str) -> float:
    rs = [r for r in runs if r.optimizer == name]
    n = sum(r.nfev for r in rs)
    return 1e4 * sum(r.seconds - r.seconds_in_f for r in rs) / n if n else math.nan


def _cell(v: float, w: int, spec: str = ".2f") -> str:
    return f"{'-':>{w}}" if v is None or (isinstance(v, float) and math.isnan(v)) \
        else f"{v:>{w}{spec}}"


def geo_mean(values: list[float]) -> float:
    """Geometric mean of errors floored at FLOOR (a group's typical median error)."""
    return float(10.0 ** np.mean(np.log10(np.maximum(values, FLOOR))))


def comparable(runs: list[Run], names: list[str]):
    """Medians, optimizers per dimension and the runs that the tables compare.

    An optimizer is in a dimension's tables if it has runs there; every table of a
    dimension uses only the functions where all of them have runs (a partial run: fewer).
    """
    med = medians(runs, names)
    dims = sorted({d for d, _ in med})
    in_dim = {d: [n for n in names if any(n in row for (dd, _), row in med.items() if dd == d)]
              for d in dims}
    med = {k: row for k, row in med.items() if all(n in row for n in in_dim[k[0]])}
    return med, in_dim, [r for r in runs if (r.dim, r.function) in med]


def report(runs: list[Run], names: list[str], out=sys.stdout) -> dict[str, object]:
    """Print the tables; an optimizer missing in a dimension is left out of that dimension."""
    def say(text: str = "") -> None:
        print(text, file=out)

    med, in_dim, runs = comparable(runs, names)
    dims = sorted(in_dim)
    functions = sorted({f for _, f in med})
    names = [n for n in names if any(n in in_dim[d] for d in dims)]
    w = 12
    summary: dict[str, object] = {}
    say("Mean rank by median final error (errors <= 1e-8 tie), per dimension")
    say(f"{'':<26}" + "".join(f"{n:>{w}}" for n in names))
    for d in dims:
        nd = in_dim[d]
        mr = mean_ranks(med, nd, d, functions)
        summary[f"mean rank {d}-D"] = mr
        fs_d = [f for f in functions if (d, f) in med]
        summary[f"functions {d}-D"] = fs_d
        say(f"{f'{d}-D, {len(fs_d)} functions':<26}"
            + "".join(_cell(mr.get(n, math.nan), w) for n in names))
        for g, fs in GROUPS.items():
            fs = [f for f in fs if f in functions]
            if fs:
                mr = mean_ranks(med, nd, d, fs)
                summary[f"mean rank {d}-D {g}"] = mr
                say(f"{f'  {g}':<26}" + "".join(_cell(mr.get(n, math.nan), w) for n in names))
    keys = sorted(med)
    if "samba" in names:
        say("\nsamba against each peer, median per (function, dim): wins/ties/losses")
        for n in names:
            if n == "samba":
                continue
            both = [k for k in keys if "samba" in med[k] and n in med[k]]
            total = tally(med, "samba", n, both)
            summary[f"samba vs {n}"] = total
            cells = "  ".join(
                f"{d}-D " + "/".join(map(str, tally(med, "samba", n, [k for k in both
                                                                     if k[0] == d])))
                for d in dims if n in in_dim[d])
            say(f"  vs {n:<12} all {total[0]}/{total[1]}/{total[2]}   {cells}")
        peers = [n for n in ("cma-IPOP", "samba-paper", "scipy-DE") if n in names]
        say("\nPer group: geometric mean of the median errors (floored at 1e-8), and samba's "
            "wins/ties/losses")
        say(f"{'':<30}" + "".join(f"{n:>{w}}" for n in ["samba", *peers])
            + "".join(f"{'vs ' + n:>{w + 4}}" for n in peers))
        for d in dims:
            for g, fs in GROUPS.items():
                ks = [(d, f) for f in fs if (d, f) in med and "samba" in med[(d, f)]]
                if not ks:
                    continue
                gm = [geo_mean([med[k][n] for k in ks]) if n in in_dim[d] else math.nan
                      for n in ["samba", *peers]]
                wtl = ["/".join(map(str, tally(med, "samba", n, ks))) if n in in_dim[d] else "-"
                       for n in peers]
                summary[f"group {d}-D {g}"] = {"geo mean": dict(zip(["samba", *peers], gm,
                                                                    strict=True)),
                                                "wtl": dict(zip(peers, wtl, strict=True))}
                say(f"{f'{d}-D {g}':<30}" + "".join(_cell(v, w, ".2g") for v in gm)
                    + "".join(f"{c:>{w + 4}}" for c in wtl))
    say("\nFraction of runs whose final error reaches the target")
    say(f"{'':<16}" + "".join(f"{n:>{w}}" for n in names))
    for d in dims:
        for t in REPORT_TARGETS:
            fr = [fraction_reached(runs, n, d, t) for n in names]
            summary[f"reached {t:g} {d}-D"] = dict(zip(names, fr, strict=True))
            say(f"{f'{d}-D  {t:g}':<16}" + "".join(_cell(v, w) for v in fr))
    say("\nOverhead: the optimizer's own seconds per 10,000 evaluations (wall minus objective)")
    oh = {n: overhead_per_10k(runs, n) for n in names}
    summary["overhead s per 10k"] = oh
    say(f"{'':<16}" + "".join(_cell(oh[n], w, ".3f") for n in names))
    say("\nMedian final error per function")
    say(f"{'':<26}" + "".join(f"{n:>{w}}" for n in names))
    for d in dims:
        for f in functions:
            if (d, f) in med:
                row = med[(d, f)]
                say(f"{f'{d}-D f{f} {NAMES[f]}':<26}"
                    + "".join(f"{_fmt(row[n]) if n in row else '-':>{w}}" for n in names))
    return summary


def markdown(summary: dict[str, object], names: list[str], dims: list[int]) -> str:
    """The summary's main tables as Markdown (for docs/optimizers.md)."""
    def row(cells: list[str]) -> str:
        return "| " + " | ".join(cells) + " |"

    def num(v: object, spec: str = ".2f") -> str:
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)

    lines = ["Mean rank by median final error (1 = best; errors <= 1e-8 tie)", "",
             row(["", *names]), row(["---"] * (len(names) + 1))]
    for d in dims:
        mr = summary.get(f"mean rank {d}-D", {})
        lines.append(row([f"**{d}-D, all**", *[f"**{num(mr.get(n))}**" for n in names]]))
        for g in GROUPS:
            mg = summary.get(f"mean rank {d}-D {g}")
            if mg:
                lines.append(row([f"{d}-D {g}", *[num(mg.get(n)) for n in names]]))
    peers = [n for n in ("cma-IPOP", "samba-paper", "scipy-DE") if n in names]
    lines += ["", "Per group: geometric mean of the median final errors (floored at 1e-8) and "
              "samba's wins/ties/losses by function", "",
              row(["group", "samba", *peers, *[f"samba vs {n}" for n in peers]]),
              row(["---"] * (1 + 2 * len(peers) + 1))]
    for d in dims:
        for g in GROUPS:
            e = summary.get(f"group {d}-D {g}")
            if e:
                gm, wtl = e["geo mean"], e["wtl"]  # type: ignore[index]
                lines.append(row([f"{d}-D {g}", *[num(gm[n], ".2g") for n in ["samba", *peers]],
                                  *[wtl[n] for n in peers]]))
    lines += ["", "Fraction of runs whose final error reaches the target", "",
              row(["", *names]), row(["---"] * (len(names) + 1))]
    for d in dims:
        for t in REPORT_TARGETS:
            fr = summary.get(f"reached {t:g} {d}-D", {})
            lines.append(row([f"{d}-D, {t:g}", *[num(fr.get(n)) for n in names]]))  # type: ignore[union-attr]
    oh = summary.get("overhead s per 10k", {})
    lines += ["", row(["", *names]), row(["---"] * (len(names) + 1)),
              row(["own seconds per 10,000 evaluations",
                   *[num(oh.get(n), ".2f") for n in names]])]  # type: ignore[union-attr]
    return "\n".join(lines)


def ecdf_plot(runs: list[Run], names: list[str], path: str, budget_factor: int) -> None:
    """Runtime ECDF per dimension: fraction of (run, target) pairs reached vs evals / dim."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dims = sorted({r.dim for r in runs})
    fig, axes = plt.subplots(1, len(dims), figsize=(4.2 * len(dims), 3.4), squeeze=False,
                             sharey=True)
    grid = np.logspace(0, math.log10(budget_factor), 120)
    styles = {"samba": ("C3", "-", 2.2), "samba-paper": ("C3", "--", 1.4),
              "cma-IPOP": ("C0", "-", 1.8)}
    for ax, d in zip(axes[0], dims, strict=True):
        for k, n in enumerate(names):
            rs = [r for r in runs if r.optimizer == n and r.dim == d]
            if not rs:
                continue
            hits = np.array([r.hits for r in rs], dtype=float).ravel() / d
            hits = hits[hits > 0]
            total = len(rs) * TARGETS.size
            y = np.searchsorted(np.sort(hits), grid, side="right") / total
            color, ls, lw = styles.get(n, (f"C{k + 1}", "-", 1.0))
            ax.plot(grid, y, color=color, ls=ls, lw=lw, label=n)
        ax.set_xscale("log")
        ax.set_title(f"bbob {d}-D, {len({r.function for r in runs if r.dim == d})} functions")
        ax.set_xlabel("evaluations / dimension")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("fraction of (run, target) pairs")
    handles: dict[str, object] = {}
    for ax in axes[0]:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, h)
    axes[0][0].legend(list(handles.values()), list(handles), fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=72)
    plt.close(fig)


def load(paths: str) -> dict:
    """Merge saved bbob.json files (comma-separated paths): their runs, one per key."""
    merged: dict | None = None
    runs: dict[tuple, dict] = {}
    for path in paths.split(","):
        with open(path) as fh:
            saved = json.load(fh)
        if merged is None:
            merged = {k: v for k, v in saved.items() if k != "runs"}
            merged["optimizers"] = []
        elif saved["budget_factor"] != merged["budget_factor"]:
            raise SystemExit(f"{path}: budget_factor {saved['budget_factor']} differs")
        merged["optimizers"] += [n for n in saved["optimizers"] if n not in merged["optimizers"]]
        for r in saved["runs"]:
            runs[(r["optimizer"], r["dim"], r["function"], r["instance"], r["seed"])] = r
    assert merged is not None
    merged["dims"] = sorted({r["dim"] for r in runs.values()})
    merged["functions"] = sorted({r["function"] for r in runs.values()})
    merged["runs"] = list(runs.values())
    return merged


def save(path: str, meta: dict, runs: list[Run], summary: dict | None = None) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        json.dump({**meta, "summary": summary, "runs": [asdict(r) for r in runs]}, fh)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dims", default="5,10,20", help="comma-separated dimensions (5,10,20)")
    p.add_argument("--functions", default="1-24", help="bbob functions, e.g. 1-5,7 (1-24)")
    p.add_argument("--seeds", type=int, default=5,
                   help="seeds per instance (5); with --report: use only the first ones")
    p.add_argument("--first-seed", type=int, default=0,
                   help="run seeds FIRST_SEED ... FIRST_SEED + SEEDS - 1 of each instance (0): "
                   "more seeds for a saved run, merged with --report")
    p.add_argument("--budget-factor", type=int, default=1000, help="evaluations / dim (1000)")
    p.add_argument("--optimizers", default=",".join(OPTIMIZERS),
                   help="comma-separated subset of: " + ", ".join(OPTIMIZERS))
    p.add_argument("--quick", action="store_true",
                   help="smoke test: 2-D, f1,f8,f15, 1 seed, 100 x dim (unless given)")
    p.add_argument("--out", default="bbob-out", help="output folder (bbob-out)")
    p.add_argument("--no-coco", action="store_true", help="do not write COCO data")
    p.add_argument("--report", metavar="FILES",
                   help="print saved bbob.json files (comma-separated, merged); run nothing")
    p.add_argument("--write", action="store_true",
                   help="with --report: also write the merged bbob.json and ecdf.png to --out")
    p.add_argument("--markdown", action="store_true",
                   help="with --report: also print the main tables as Markdown")
    p.add_argument("--reuse", metavar="FILES",
                   help="take the runs of optimizers not named by --only from FILES "
                   "(comma-separated bbob.json files, merged)")
    p.add_argument("--only", metavar="NAMES", help="with --reuse: optimizers to run (samba)")
    p.add_argument("--samba-kw", metavar="JSON", default="{}",
                   help="extra keywords for the samba column, a JSON dict")
    args = p.parse_args(argv)
    if args.report:
        saved = load(args.report)
        # --seeds: the first seeds of each instance only (files may hold more than others)
        runs = [Run(**r) for r in saved["runs"] if r["seed"] - 100 * r["instance"] < args.seeds]
        names = [n for n in OPTIMIZERS if n in saved["optimizers"]]
        summary = report(runs, names)
        if args.markdown:
            print("\n" + markdown(summary, names, sorted({r.dim for r in runs})))
        if args.write:
            out = os.path.abspath(args.out)
            os.makedirs(out, exist_ok=True)
            ecdf_plot(comparable(runs, names)[2], names, os.path.join(out, "ecdf.png"),
                      saved["budget_factor"])
            save(os.path.join(out, "bbob.json"), {k: v for k, v in saved.items()
                                                  if k not in ("runs", "summary")},
                 runs, summary)
        return 0
    if args.quick:
        args.dims = "2" if args.dims == "5,10,20" else args.dims
        args.functions = "1,8,15" if args.functions == "1-24" else args.functions
        args.seeds = 1 if args.seeds == 5 else args.seeds
        args.budget_factor = 100 if args.budget_factor == 1000 else args.budget_factor
    dims = [int(d) for d in args.dims.split(",")]
    try:
        functions = parse_functions(args.functions)
    except ValueError as exc:
        p.error(str(exc))
    names = args.optimizers.split(",")
    unknown = [n for n in names if n not in OPTIMIZERS]
    if unknown:
        p.error(f"unknown optimizers {unknown}; choose from {list(OPTIMIZERS)}")
    samba_kw = json.loads(args.samba_kw)
    if not isinstance(samba_kw, dict):
        p.error("--samba-kw must be a JSON dict")
    SAMBA_KW.clear()
    SAMBA_KW.update(samba_kw)
    runs: list[Run] = []
    to_run = names
    if args.only and not args.reuse:
        p.error("--only needs --reuse")
    if args.reuse:
        saved = load(args.reuse)
        if saved["budget_factor"] != args.budget_factor:
            p.error(f"{args.reuse} was run at {saved['budget_factor']} x dim evaluations")
        to_run = args.only.split(",") if args.only else ["samba"]
        by_key = {(r["optimizer"], r["dim"], r["function"], r["instance"], r["seed"]): r
                  for r in saved["runs"]}
        missing = 0
        for n in names:
            if n in to_run:
                continue
            for d in dims:
                for f in functions:
                    for i in INSTANCES:
                        for s in range(args.first_seed, args.first_seed + args.seeds):
                            r = by_key.get((n, d, f, i, 100 * i + s))
                            if r is None:
                                missing += 1
                            else:
                                runs.append(Run(**r))
        if missing:
            p.error(f"{args.reuse} lacks {missing} runs; name their optimizers in --only")
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    os.chdir(out)  # cocoex's observer writes into ./exdata
    exdata = None if args.no_coco else os.path.join(out, "exdata")
    observers = {n: make_observer(n, exdata) for n in to_run}
    meta = {"budget_factor": args.budget_factor, "dims": dims, "functions": functions,
            "seeds": args.seeds, "first_seed": args.first_seed, "instances": list(INSTANCES),
            "optimizers": names,
            "ran": to_run, "reused_from": args.reuse, "samba_kw": samba_kw}
    json_path = os.path.join(out, "bbob.json")
    for d in dims:  # saved after every function: a long run keeps what it has done
        for n in to_run:
            for f in functions:
                runs.extend(run_optimizer(n, [f], d, args.seeds, args.budget_factor,
                                          observers[n], progress=False,
                                          first_seed=args.first_seed))
                save(json_path, meta, runs)
                print(f"{n} {d}-D f{f} done", file=sys.stderr, flush=True)
    summary = report(runs, names)
    ecdf_plot(comparable(runs, names)[2], names, os.path.join(out, "ecdf.png"),
              args.budget_factor)
    save(json_path, meta, runs, summary)
    print(f"\nwrote {out}/bbob.json, {out}/ecdf.png"
          + ("" if exdata is None else f", COCO data in {exdata}"), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
