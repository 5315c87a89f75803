"""Step 3's Pareto front: tracking error against effort and chattering, beside the paper's gains.

A small sweep (:data:`RUNS` scalarisations sharing :data:`SHARE` of the tuning plan's budget:
240 rollouts at reproduce's default of 400) on Step 3's tuning
problem (challenging disturbance, the full run, Table II's gains as the start and the box from
eqs 32-33), with the paper's Table II and Table III gains evaluated through the same objective.
Reproduce calls :func:`add_step3_pareto` once, after report.md is written; it writes
``step3_pareto/pareto.json`` (the front), ``step3_pareto/pareto_points.json`` (every evaluated
point), ``step3_pareto.png`` and appends its section to report.md.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from taskspace_fsmc.io import atomic_write_text
from taskspace_fsmc.paper import arm as paper
from taskspace_fsmc.paper.scenario import PaperScenario, TuningPlan, paper_rollout_spec, table_gains

#: the sweep's size: small, so that reproduce stays within a few minutes: RUNS scalarisations
#: share SHARE times the plan's budget, with populations of at most POPULATION bats
RUNS, SHARE, POPULATION = 4, 0.6, 10
FIGURE = "step3_pareto.png"
CAPTION = ("Every gain set the sweep evaluated on Step 3's scenario: MRSE against the RMS "
           "torque, coloured by the chattering index (log scale); the non-dominated ones "
           "outlined, the dominated faint. Table II, Table III and the default cost's choice are "
           "marked: a mark off the outlined set is beaten on all three objectives at once.")


def add_step3_pareto(out_dir: str | Path, scenario: PaperScenario, plan: TuningPlan | None,
                     log=print) -> dict[str, str]:
    """Compute Step 3's front and append its section to ``out_dir/report.md``.

    Nothing is done without a tuning ``plan`` (reproduce's fast path, ``--budget 0``); the
    plan gives the seed and workers. Returns {figure key: file name}.
    """
    if plan is None:
        return {}
    from taskspace_fsmc.simulation import compiled as kernel
    from taskspace_fsmc.tuning import (
        FSMCParameterization,
        TuningObjective,
        cost_weights,
        pareto_front,
        stability_bounds,
        write_pareto_outputs,
    )
    from taskspace_fsmc.tuning.executors import make_executor
    from taskspace_fsmc.tuning.pareto import minimum_budget
    from taskspace_fsmc.viz.figures import save
    from taskspace_fsmc.viz.tuning_figures import pareto_figure

    out = Path(out_dir)
    spec = paper_rollout_spec(scenario, "challenging", plan.duration_s)
    start = table_gains(paper.TABLE_II, fuzzy=True)
    # scalarisation 0 is the default cost, as Step 3's headline run is tuned on (its chattering
    # measured against Table II's gains)
    objective = TuningObjective(spec, FSMCParameterization(2), cost_weights("default"),
                                reference_gains=start)
    bounds = stability_bounds(objective, start)
    marks = {"Table II": start, "Table III": table_gains(paper.TABLE_III, fuzzy=True)}
    executor = make_executor(plan.workers or (1 if kernel.available() else os.cpu_count() or 1))
    share = round(SHARE * plan.budget)
    population = max(4, min(POPULATION, share // (2 * RUNS)))
    budget = max(share, minimum_budget(RUNS, population))
    log(f"Pareto front of Step 3: {RUNS} scalarisations sharing {budget} rollouts "
        f"(population {population}) ...")
    began = time.perf_counter()
    try:
        front = pareto_front(objective, bounds, runs=RUNS, budget=budget, population=population,
                             seed=plan.seed, start=start, marks=marks, executor=executor,
                             log=log)
    finally:
        executor.close()
    seconds = time.perf_counter() - began
    write_pareto_outputs(front, out / "step3_pareto")
    save(pareto_figure(front, title="Step 3: Pareto front of error, effort and chattering"),
         out / FIGURE)
    report = out / "report.md"
    atomic_write_text(report, report.read_text(encoding="utf-8")
                      + pareto_section(front.document(), seconds))
    return {"step3_pareto": FIGURE}


def pareto_section(document: dict, seconds: float) -> str:
    """The report's section on the front (``document``: pareto.json's content)."""
    F = np.array([[p["mrse_m"], p["rms_torque_Nm"], p["chattering_Nm"]]
                  for p in document["front"]], dtype=float).reshape(-1, 3)

    def where(name: str, p: dict) -> str:
        place = ("beaten on all three objectives by a front point" if p.get("dominated_by_front")
                 else "not dominated by any evaluated point")
        if "on_front" in p:
            place = "on the front" if p["on_front"] else "dominated"
        return (f"| {name} | {p['mrse_m'] * 1e3:.4f} | {p['rms_torque_Nm']:.2f} | "
                f"{p['chattering_Nm']:.3g} | {place} |")

    rows = [where(k, v) for k, v in document["marks"].items()]
    if document["default_choice"] is not None:
        rows.append(where("default cost's choice (scalarisation 0's best)",
                          document["default_choice"]))
    ranges = (f"MRSE {F[:, 0].min() * 1e3:.4f}-{F[:, 0].max() * 1e3:.4f} mm, RMS torque "
              f"{F[:, 1].min():.2f}-{F[:, 1].max():.2f} N m, chattering index "
              f"{F[:, 2].min():.3g}-{F[:, 2].max():.3g} N m") if len(F) else "empty"
    return (
        "\n## Step 3: the Pareto front of error, effort and chattering\n\n"
        f"{len(document['scalarisations'])} SAMBA runs share {document['budget']} rollouts on "
        "Step 3's scenario: the first on the default cost, the others add a torque and a "
        "chattering term (relative weights log-spaced over 1e-3 to 10 times the MRSE term at "
        f"Table II's gains). Of the {document['evaluated']} evaluated gain sets "
        f"({document['failed']} failed), {document['front_size']} are non-dominated in (MRSE, "
        f"RMS torque, chattering index; both means over the two joints): {ranges}. The "
        f"sweep took {seconds:.1f} s; "
        "`step3_pareto/pareto.json` holds the front with its gains, "
        "`step3_pareto/pareto_points.json` every evaluated point.\n\n"
        "| gains | MRSE (mm) | RMS torque (N m) | chattering index (N m) | against the front |\n"
        "|---|---|---|---|---|\n" + "\n".join(rows) + "\n\n"
        f"![Step 3 Pareto front]({FIGURE})\n*{CAPTION}*\n")
