"""The paper as an app: run its three steps and write metrics, figures, report, animations.

This is what ``taskspace-fsmc reproduce`` and ``make reproduce`` run.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from taskspace_fsmc.io import atomic_write_json, atomic_write_text
from taskspace_fsmc.paper.figures import PAPER_CAPTIONS, paper_figures
from taskspace_fsmc.paper.pareto_step import add_step3_pareto
from taskspace_fsmc.paper.report import write_report
from taskspace_fsmc.paper.scenario import PaperScenario, TuningPlan, run_paper_steps
from taskspace_fsmc.robots import Robot, load_robot
from taskspace_fsmc.tuning.problem import FSMCParameterization
from taskspace_fsmc.viz.animation import write_animation
from taskspace_fsmc.viz.figures import save
from taskspace_fsmc.viz.html_report import write_html_report
from taskspace_fsmc.viz.tuning_figures import convergence_figure


def reproduce(out_dir: str | Path, scenario: PaperScenario | None = None,
              progress: bool = False, log=print, tuning: TuningPlan | None = None) -> dict:
    """Run the three steps and write metrics.json, the figures and report.md into out_dir.

    ``tuning`` None keeps the paper's Table III gains for Step 3 (fast); a TuningPlan runs
    SAMBA for real.
    """
    scenario = scenario or PaperScenario()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    outcomes, tunings = run_paper_steps(scenario, progress=progress, log=log, tuning=tuning)
    summary = {
        "paper": "A novel self-adaptive modified bat fuzzy sliding mode control of robot "
                 "manipulator in presence of uncertainties in task space",
        "scenario": scenario.describe(),
        "steps": {k: {"title": o.title, "controller": o.result.controller,
                      "gains": o.result.gains, **o.metrics.to_dict()}
                  for k, o in outcomes.items()},
        "tuning": {k: {"title": t.title, "weights": t.weights, "budget": t.result.nfev,
                       "wall_time_s": t.result.wall_time_s, "executor": t.result.executor,
                       "failed_rollouts": t.result.failures, "message": t.result.message,
                       "binding_bounds": t.result.bounds.binding(
                           t.result.parameter_names, FSMCParameterization(2).encode(
                               t.result.gains)),
                       **t.result.best_gains_json()}
                   for k, t in tunings.items()},
    }
    atomic_write_json(out / "metrics.json", summary)
    log("writing figures ...")
    figures = paper_figures(outcomes, out)
    if tunings:
        save(convergence_figure({t.title: t.result.iterations for t in tunings.values()},
                                relative=True), out / "step3_tuning_convergence.png")
        figures["step3_tuning_convergence"] = "step3_tuning_convergence.png"
    # the misprints and readings, next to the report that links to them
    atomic_write_text(out / "paper-notes.md",
                      resources.files("taskspace_fsmc.paper").joinpath("notes.md").read_text())
    write_report(out / "report.md", summary, figures, outcomes)
    figures.update(add_step3_pareto(out, scenario, tuning, log))  # appends to report.md
    log("writing animations and report.html ...")
    animations = write_step_animations(
        {k: o for k, o in outcomes.items() if k in ("smc", "fsmc", "ofsmc")}, out,
        robot=load_robot(scenario.robot))
    write_html_report(out, summary, figures, animations, captions=PAPER_CAPTIONS)
    log(f"wrote {out / 'metrics.json'}, {out / 'report.md'}, {out / 'report.html'}, "
        f"{len(figures)} figures and {len(animations)} animations")
    return summary


def write_step_animations(outcomes: dict, out_dir: str | Path, robot: Robot | None = None,
                          fps: float = 30.0) -> dict[str, str]:
    """One animation per reproduced step: ``animation_<key>.html`` in ``out_dir``.

    Args:
        outcomes: :func:`~taskspace_fsmc.paper.scenario.run_paper_steps`'s result.
        robot: the arm they ran on (default: the paper's two-link arm).

    Returns:
        {step key: file name}, for the HTML report.
    """
    robot = robot or load_robot("two_link")
    files = {}
    for key, outcome in outcomes.items():
        name = f"animation_{key}.html"
        write_animation(outcome.result, robot, Path(out_dir) / name, fps=fps,
                        title=outcome.title)
        files[key] = name
    return files
