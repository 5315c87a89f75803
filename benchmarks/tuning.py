"""Which optimizer gives the best gains per rollout: every optimizer of ``tune --optimizer`` on
the real tuning problems, at equal budgets, over several seeds.

Problems:

- ``two_link``: reproduce's Step 3 (paper/scenario.py ``run_paper_tuning``): the paper's arm,
  its 0.2 m circle, the challenging disturbance, the MRSE cost, the FSMC's 8 coordinates in
  the stability box, every run started from Table II's gains;
- ``ur5`` (or any arm of the registry): ``tune --robot ARM``'s problem (simulate's default
  experiment, the box around the default gains, A searched in full when it is coupled).

Each (problem, optimizer, seed) is one run of the largest budget, the same population
(20) and start for all; the best cost at a smaller budget is read from the same run's
evaluations (the minimum over the first B), so a budget-aware optimizer (SAMBA reserves a
share for its polish, DE sizes its generations) is measured at B as it behaves inside the
larger run, not as a run of budget B would. Rollouts run as ``tune`` runs them in one
process (the compiled batch, ``safe_evaluations``). Printed: per problem and budget, the
median and the min-max of the best cost over the seeds, and the best median marked.

    nice python -m benchmarks.tuning --robots two_link --duration 1 --seeds 5
    python -m benchmarks.tuning --budgets 200,1000 --seeds 5 --duration 10   # the issue's
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np

from taskspace_fsmc.optimize import OPTIMIZERS
from taskspace_fsmc.tuning import (
    FSMCParameterization,
    GainBounds,
    StabilityBounds,
    TuningObjective,
    safe_evaluations,
    stability_bounds,
)

POPULATION = 20

#: the optimizers a run may name: tune's, plus SAMBA as the paper states it (issue 19 asks
#: whether the default reaches the paper variant's best cost in fewer rollouts)
CHOICES = {**OPTIMIZERS, "samba-paper": partial(OPTIMIZERS["samba"], variant="paper")}


def paper_problem(duration_s: float | None) -> tuple[TuningObjective, StabilityBounds, np.ndarray]:
    """(objective, box, start) of reproduce's Step 3 tuning."""
    from taskspace_fsmc.paper import arm as paper
    from taskspace_fsmc.paper.scenario import PaperScenario, paper_rollout_spec, table_gains

    spec = paper_rollout_spec(PaperScenario(), "challenging", duration_s)
    start = table_gains(paper.TABLE_II, fuzzy=True)
    objective = TuningObjective(spec, FSMCParameterization(2))
    bounds = stability_bounds(objective, start)
    return objective, bounds, objective.parameterization.encode(start)


def arm_problem(robot: str, duration_s: float | None
                ) -> tuple[TuningObjective, StabilityBounds, np.ndarray]:
    """(objective, box, start) of ``tune --robot ROBOT``."""
    from taskspace_fsmc.experiment import ExperimentSpec, tuning_setup

    spec = ExperimentSpec(robot=robot)
    if duration_s is not None:
        spec = replace(spec, duration_s=duration_s, settling_window_s=min(1.0, duration_s / 2))
    rollout, start, limits = tuning_setup(spec)
    coupled = not np.allclose(start.A, np.diag(np.diag(start.A)), rtol=0, atol=1e-12)
    objective = TuningObjective(rollout, FSMCParameterization(len(start.lam), full_A=coupled),
                                torque_limits=limits)
    bounds = stability_bounds(objective, start, user=GainBounds.around(start))
    return objective, bounds, objective.parameterization.encode(start)


def run_costs(objective: TuningObjective, bounds: StabilityBounds, x0: np.ndarray,
              optimizer: str, budget: int, seed: int) -> np.ndarray:
    """Every evaluation's cost, in order, of one run of ``optimizer``."""
    costs: list[float] = []

    def batch(X: np.ndarray) -> np.ndarray:
        out = np.array([e.cost for e in safe_evaluations(objective, X, threads=None)])
        costs.extend(out.tolist())
        return out

    CHOICES[optimizer](batch, list(zip(bounds.low, bounds.high, strict=True)),
                          max_evals=budget, population=POPULATION, seed=seed,
                          vectorized=True, x0=np.clip(x0, bounds.low, bounds.high))
    return np.array(costs)


def table(results: dict, budgets: list[int]) -> str:
    """Per problem and budget: median [min, max] of the best cost over the seeds."""
    lines = []
    for problem, per_opt in results.items():
        lines.append(f"{problem}: best cost (m, MRSE-based) after B rollouts, median "
                     f"[min, max] over {len(next(iter(per_opt.values())))} seeds; * best median")
        head = f"  {'optimizer':<10}" + "".join(f"{'B=' + str(b):>36}" for b in budgets)
        lines.append(head)
        medians = {b: {o: float(np.median([np.min(c[:b]) for c in runs]))
                       for o, runs in per_opt.items()} for b in budgets}
        for opt, runs in per_opt.items():
            cells = []
            for b in budgets:
                best = [float(np.min(c[:b])) for c in runs]
                mark = "*" if medians[b][opt] == min(medians[b].values()) else " "
                cells.append(f"{np.median(best):.5g}{mark} [{min(best):.4g}, {max(best):.4g}]")
            lines.append(f"  {opt:<10}" + "".join(f"{c:>36}" for c in cells))
        if "samba-paper" in per_opt:
            lines.extend(_rollouts_to_reach(per_opt, medians[budgets[-1]]["samba-paper"],
                                            budgets[-1]))
    return "\n".join(lines)


def _rollouts_to_reach(per_opt: dict, target: float, budget: int) -> list[str]:
    """Per optimizer, the median over seeds of the rollouts its best cost needed to reach
    ``target`` (the paper variant's median best at the largest budget); seeds that never
    reach it count as more than the budget."""
    lines = [f"  rollouts to reach samba-paper's median best at B={budget} ({target:.5g}):"]
    for opt, runs in per_opt.items():
        reached = [int(np.argmax(np.minimum.accumulate(c) <= target)) + 1
                   if np.min(c) <= target else budget + 1 for c in runs]
        median = float(np.median(reached))
        text = f"{median:.0f}" if median <= budget else f"> {budget}"
        lines.append(f"    {opt:<12} {text} (seeds that reached it: "
                     f"{sum(r <= budget for r in reached)} of {len(runs)})")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", default="two_link,ur5",
                        help="two_link (the paper's Step 3) and/or registry arms (default "
                             "two_link,ur5)")
    parser.add_argument("--optimizers", default=",".join(OPTIMIZERS),
                        help=f"comma-separated (default {','.join(OPTIMIZERS)}; also "
                             "samba-paper, SAMBA as the paper states it)")
    parser.add_argument("--budgets", default="200,1000",
                        help="comma-separated; one run of the largest per seed (default 200,1000)")
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 (default 5)")
    parser.add_argument("--duration", type=float, default=None,
                        help="rollout length (s); default: each scenario's (two_link 10 s)")
    parser.add_argument("--json", type=Path, default=None,
                        help="also write every run's costs to this file")
    args = parser.parse_args(argv)
    budgets = sorted(int(b) for b in args.budgets.split(","))
    optimizers = args.optimizers.split(",")
    unknown = [o for o in optimizers if o not in CHOICES]
    if unknown:
        parser.error(f"unknown optimizers {unknown}; choose from {list(CHOICES)}")
    results: dict[str, dict[str, list[np.ndarray]]] = {}
    started = time.perf_counter()
    for robot in args.robots.split(","):
        objective, bounds, x0 = (paper_problem(args.duration) if robot == "two_link"
                                 else arm_problem(robot, args.duration))
        name = f"{robot} ({objective.spec.settings.duration_s:g} s rollouts, " \
               f"{len(x0)} coordinates)"
        results[name] = {}
        for opt in optimizers:
            results[name][opt] = []
            for seed in range(args.seeds):
                t0 = time.perf_counter()
                costs = run_costs(objective, bounds, x0, opt, budgets[-1], seed)
                results[name][opt].append(costs)
                print(f"{name} {opt} seed {seed}: best {costs.min():.6g} "
                      f"({len(costs)} rollouts, {time.perf_counter() - t0:.1f} s)", flush=True)
    print(f"\n{table(results, budgets)}\n(total {time.perf_counter() - started:.0f} s)")
    if args.json is not None:
        args.json.write_text(json.dumps({p: {o: [c.tolist() for c in runs]
                                             for o, runs in per.items()}
                                         for p, per in results.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
