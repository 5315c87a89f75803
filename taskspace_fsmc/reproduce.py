"""The paper's three simulation steps on its two-link arm, with every open setting in one place.

Step 1: SMC with Table II gains under the constant 5 N disturbance.
Step 2: FSMC with the same gains and disturbance.
Step 3: FSMC with Table III gains (the paper's SAMBA result) under the time-varying
        "challenging" disturbance of :class:`~taskspace_fsmc.disturbances.ChallengingDisturbance`.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from taskspace_fsmc import paper
from taskspace_fsmc.controllers import FSMCGains, FuzzySlidingModeController, SlidingGains
from taskspace_fsmc.controllers import SlidingModeController as SMC
from taskspace_fsmc.disturbances import ChallengingDisturbance, ConstantDisturbance
from taskspace_fsmc.io import atomic_write_json
from taskspace_fsmc.metrics import Metrics, compute_metrics
from taskspace_fsmc.references import Circle
from taskspace_fsmc.robots import load_robot
from taskspace_fsmc.simulate import SimulationResult, SimulationSettings, simulate
from taskspace_fsmc.stability import StabilityTrace, stability_margins, stability_trace


@dataclass(frozen=True)
class PaperScenario:
    """Everything the paper leaves open, chosen here (units: m, s, rad).

    The circle lies in the vertical x-z plane, 1.27 m from the shoulder; along it
    |sin q2| stays above 0.94, far from the stretched/folded singularity. The arm starts at
    rest, 2 cm off the start of the circle on each axis, so the convergence is visible.
    """

    robot: str = "two_link"
    circle_center_m: tuple[float, float] = (0.9, 0.9)
    circle_radius_m: float = 0.2
    circle_period_s: float = 4.0
    initial_offset_m: tuple[float, float] = (0.02, -0.02)
    elbow: int = 1
    duration_s: float = 10.0
    dt_s: float = 1e-3
    integrator: str = "rk4"
    substeps: int = 1
    settling_window_s: float = 1.0
    convergence_tol_m: float = 1e-3
    constant_disturbance_N: tuple[float, float] = paper.CONSTANT_DISTURBANCE_N
    challenging_disturbance: ChallengingDisturbance = field(default_factory=ChallengingDisturbance)
    stability_stride: int = 5

    def reference(self) -> Circle:
        return Circle(self.circle_center_m, self.circle_radius_m, self.circle_period_s)

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        x0 = self.reference().sample(0.0).x + np.asarray(self.initial_offset_m)
        return paper.inverse_kinematics(paper.TRUE_PARAMETERS, x0, self.elbow), np.zeros(2)

    def settings(self) -> SimulationSettings:
        return SimulationSettings(duration=self.duration_s, dt=self.dt_s,
                                  integrator=self.integrator, substeps=self.substeps)

    def describe(self) -> dict:
        out = asdict(self)
        out["challenging_disturbance"] = self.challenging_disturbance.describe()
        q0, qd0 = self.initial_state()
        out["initial_q_rad"], out["initial_qd_rad_s"] = q0.tolist(), qd0.tolist()
        out["trajectory"] = self.reference().describe()
        out["controller_rate_Hz"] = 1.0 / self.dt_s
        out["measurement"] = "true end-effector position and velocity (task-space sensing)"
        out["model_uncertainty"] = {"true": asdict(paper.TRUE_PARAMETERS),
                                    "estimated": asdict(paper.ESTIMATED_PARAMETERS)}
        return out


@dataclass(frozen=True)
class StepOutcome:
    """One reproduced step: its run, its metrics and its gains."""

    key: str
    title: str
    result: SimulationResult
    metrics: Metrics
    trace: StabilityTrace


def table_gains(table: dict, fuzzy: bool) -> SlidingGains:
    if fuzzy:
        return FSMCGains(**table)
    return SlidingGains(lam=table["lam"], K=table["K"], A=table["A"])


def run_step(scenario: PaperScenario, key: str, title: str, controller_cls, gains,
             disturbance, progress: bool = False) -> StepOutcome:
    """Simulate one step on the true arm with the controller on the estimated arm."""
    plant = load_robot(scenario.robot).task_model()
    estimated = load_robot(scenario.robot, estimated=True).task_model()
    controller = controller_cls(estimated, gains)
    q0, qd0 = scenario.initial_state()
    result = simulate(plant, controller, scenario.reference(), disturbance, q0=q0, qd0=qd0,
                      settings=scenario.settings(), progress=progress)
    trace = stability_trace(result, plant, gains.lam, stride=scenario.stability_stride)
    metrics = compute_metrics(result, settling_window=scenario.settling_window_s,
                              convergence_tol=scenario.convergence_tol_m,
                              stability=stability_margins(trace, gains))
    return StepOutcome(key, title, result, metrics, trace)


def paper_rollout_spec(scenario: PaperScenario, disturbance: str = "challenging",
                       duration_s: float | None = None, plant_samples: int = 0,
                       aggregate: str = "mean"):
    """The tuning rollout on the paper's scenario: Step 3's disturbance by default."""
    from taskspace_fsmc.tuning import RolloutSpec

    dist = (scenario.challenging_disturbance if disturbance == "challenging"
            else ConstantDisturbance(scenario.constant_disturbance_N))
    q0, qd0 = scenario.initial_state()
    settings = scenario.settings()
    if duration_s is not None:
        settings = SimulationSettings(duration=duration_s, dt=scenario.dt_s,
                                      integrator=scenario.integrator, substeps=scenario.substeps)
    return RolloutSpec(robot=scenario.robot, reference=scenario.reference(), disturbance=dist,
                       q0=tuple(q0), qd0=tuple(qd0), settings=settings,
                       settling_window_s=min(scenario.settling_window_s, settings.duration / 2),
                       plant_samples=plant_samples, aggregate=aggregate)


def run_paper_steps(scenario: PaperScenario | None = None, progress: bool = False,
                    log=print) -> dict[str, StepOutcome]:
    """Steps 1-3 of Section 8 on ``scenario``; returns outcomes keyed smc, fsmc, ofsmc."""
    scenario = scenario or PaperScenario()
    constant = ConstantDisturbance(scenario.constant_disturbance_N)
    plan = [
        ("smc", "Step 1: SMC, Table II, constant disturbance", SMC,
         table_gains(paper.TABLE_II, fuzzy=False), constant),
        ("fsmc", "Step 2: FSMC, Table II, constant disturbance", FuzzySlidingModeController,
         table_gains(paper.TABLE_II, fuzzy=True), constant),
        ("ofsmc", "Step 3: FSMC, Table III (paper's SAMBA gains), challenging disturbance",
         FuzzySlidingModeController, table_gains(paper.TABLE_III, fuzzy=True),
         scenario.challenging_disturbance),
    ]
    outcomes = {}
    for key, title, cls, gains, dist in plan:
        start = time.perf_counter()
        outcomes[key] = run_step(scenario, key, title, cls, gains, dist, progress)
        log(f"{title}: done in {time.perf_counter() - start:.1f} s, "
            f"MRSE {outcomes[key].metrics.mrse_m * 1e3:.4f} mm")
    return outcomes


def reproduce(out_dir: str | Path, scenario: PaperScenario | None = None,
              progress: bool = False, log=print) -> dict:
    """Run the three steps and write metrics.json, the figures and report.md into out_dir."""
    from taskspace_fsmc.viz.figures import paper_figures
    from taskspace_fsmc.viz.report import write_report

    scenario = scenario or PaperScenario()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    outcomes = run_paper_steps(scenario, progress=progress, log=log)
    summary = {
        "paper": "A novel self-adaptive modified bat fuzzy sliding mode control of robot "
                 "manipulator in presence of uncertainties in task space",
        "scenario": scenario.describe(),
        "steps": {k: {"title": o.title, "controller": o.result.controller,
                      "gains": o.result.gains, **o.metrics.to_dict()}
                  for k, o in outcomes.items()},
    }
    atomic_write_json(out / "metrics.json", summary)
    log("writing figures ...")
    figures = paper_figures(outcomes, out)
    write_report(out / "report.md", summary, figures, outcomes)
    log(f"wrote {out / 'metrics.json'}, {out / 'report.md'} and {len(figures)} figures")
    return summary
