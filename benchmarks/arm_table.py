"""Every arm with all defaults, against its limits: the table of issues 12 and 13.

Rows: the registered arms and the 7-DOF iiwa-like fixture in the limit acceptance experiment
of tests/test_limits.py (4 s, estimate 10 % heavy, 5 N push, the plant's limits on), then
every fixed-base arm of example-robot-data in the generated experiment of
tests/test_any_urdf.py (2.5 s, every default, start chosen). Columns: the frame and axes
chosen, the position error after the 1 s settling window and the MRSE (mm), the smallest
margin to a position limit (rad; m for prismatic joints), the peak of |tau| / effort limit
over the joints (tau: the torque that reached them), the peak torque rate (N m/s), the time
on a stop (s) and whether every limit was kept (LimitMetrics.within_limits).

Usage::

    python -m benchmarks.arm_table            # all rows, about two minutes
    python -m benchmarks.arm_table --only panda,xarm7
"""

from __future__ import annotations

import argparse
from pathlib import Path

import taskspace_fsmc as tf
from taskspace_fsmc.experiment import ExperimentSpec, run_experiment
from taskspace_fsmc.robots import example_robot_data_share

TESTS = Path(__file__).resolve().parent.parent / "tests"
IIWA_Q0 = (0.0, 0.6, 0.0, -1.4, 0.0, 0.9, 0.0)
#: name -> the spec of tests/test_limits.py's acceptance experiment
ACCEPTANCE = {
    "two_link": {}, "panda": {}, "ur5": {}, "ur3": {}, "ur10": {}, "xarm7": {},
    "iiwa14 (fixture)": {"robot": str(TESTS / "fixtures" / "iiwa14.urdf"), "q0": IIWA_Q0},
}


def acceptance_spec(name: str, extra: dict) -> ExperimentSpec:
    """The acceptance experiment on ``name`` (``extra`` may name another robot path)."""
    return ExperimentSpec(**{"robot": name, "duration_s": 4.0,
                             "perturbation": tf.ModelPerturbation(mass_scale=1.1), **extra})


def generated_specs() -> dict[str, ExperimentSpec]:
    """The generated test's arms (tests/test_any_urdf.py ARMS) and its experiment."""
    import sys

    sys.path.insert(0, str(TESTS))
    from test_any_urdf import ARMS  # the list the generated test runs, with its reasons

    root = example_robot_data_share() / "example-robot-data" / "robots"
    return {f"erd: {rel}": ExperimentSpec(robot=str(root / rel), duration_s=2.5)
            for rel in ARMS}


def row(name: str, spec: ExperimentSpec) -> str:
    try:
        outcome = run_experiment(spec)
    except tf.errors.TaskspaceFsmcError as error:
        return f"| {name} | failed: {type(error).__name__}: {error} |"
    m, lim = outcome.metrics, outcome.metrics.limits
    margins = [v for v in lim.min_margin if v is not None]
    ratios = [v for v in lim.peak_torque_over_limit if v is not None]
    cells = [name, outcome.plant.frame, ",".join(m.axes),
             f"{max(m.max_abs_error_after_settling_m) * 1e3:.3f}",
             f"{m.mrse_m * 1e3:.3f}" if m.mrse_m is not None else "-",
             f"{min(margins):.3f}" if margins else "-",
             f"{max(ratios):.3f}" if ratios else "-",
             f"{max(lim.peak_torque_rate_Nm_s):.0f}",
             f"{sum(lim.time_at_position_limit_s):.3f}", str(lim.within_limits)]
    return "| " + " | ".join(cells) + " |"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="comma-separated row names (substrings)")
    args = parser.parse_args(argv)
    specs = {n: acceptance_spec(n, extra) for n, extra in ACCEPTANCE.items()}
    specs.update(generated_specs())
    if args.only:
        keep = args.only.split(",")
        specs = {n: s for n, s in specs.items() if any(k in n for k in keep)}
    print("| arm | frame | axes | error after settling (mm) | MRSE (mm) | smallest limit "
          "margin | peak abs(tau)/effort limit | peak torque rate (N m/s) | time on stops (s) "
          "| within limits |")
    print("|" + "---|" * 10)
    for name, spec in specs.items():
        print(row(name, spec), flush=True)


if __name__ == "__main__":
    main()
