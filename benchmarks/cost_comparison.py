"""Tuned gains under the default and the paper cost against the start gains (issue 15, point 2).

Reads the best_gains.json of ``tune`` runs, rebuilds each run's scenario and reruns it with
the tuned gains and with the start gains tune began from (Table II on two_link's paper
scenario, the task-inertia defaults elsewhere), printing MRSE, the chattering index per
joint, the share of ticks at the effort limit and the time on a position limit.

    python benchmarks/cost_comparison.py RUN_DIR [RUN_DIR ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from taskspace_fsmc.controllers import FSMCGains
from taskspace_fsmc.tuning import FSMCParameterization, RolloutSpec, TuningObjective


def start_gains(doc: dict) -> FSMCGains:
    """The gains ``tune`` started from on this run's robot."""
    scenario = doc["scenario"]
    if scenario["robot"] == "two_link" and scenario["frame"] in (None, "ee"):
        from taskspace_fsmc.paper import arm as paper
        from taskspace_fsmc.paper.scenario import table_gains

        return table_gains(paper.TABLE_II, fuzzy=True)
    from taskspace_fsmc.experiment import ExperimentSpec, tuning_setup

    spec = ExperimentSpec(robot=scenario["robot"], disturbance="constant",
                          duration_s=scenario["settings"]["duration_s"],
                          settling_window_s=scenario["settling_window_s"])
    return tuning_setup(spec)[1]


def row(objective: TuningObjective, gains: FSMCGains) -> str:
    m = objective._plans()[0].run([gains])[0]
    if not m["ok"]:
        return f"failed: {m['error']}"
    lim = m["limits"]
    chat = ", ".join(f"{c:.3g}" for c in m["chattering_index"])
    sat = ", ".join(f"{100 * f:.3g}" for f in lim["effort_limit_fraction"])
    stop = ", ".join(f"{t:.3g}" for t in lim["time_at_position_limit_s"])
    peak = ", ".join(f"{p:.4g}" for p in lim["peak_applied_torque_Nm"])
    return (f"MRSE {m['mrse_m'] * 1e3:.4g} mm | chattering [{chat}] N m | at effort limit "
            f"[{sat}] % ticks | on a position limit [{stop}] s | peak torque [{peak}] N m "
            f"| within limits {lim['within_limits']}")


def main(dirs: list[str]) -> None:
    for d in dirs:
        doc = json.loads((Path(d) / "best_gains.json").read_text())
        spec = RolloutSpec.from_document(doc["scenario"])
        tuned = FSMCGains.from_dict(doc["gains"])
        objective = TuningObjective(spec, FSMCParameterization(len(tuned.lam), full_A=True))
        print(f"{d} (cost {doc.get('cost_name')}, {doc['nfev']} rollouts)")
        print(f"  start gains: {row(objective, start_gains(doc))}")
        print(f"  tuned gains: {row(objective, tuned)}")


if __name__ == "__main__":
    main(sys.argv[1:])
