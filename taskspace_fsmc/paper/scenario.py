"""The paper's three simulation steps on its two-link arm, with every open setting in one place.

Step 1: SMC with Table II gains under the constant 5 N disturbance.
Step 2: FSMC with the same gains and disturbance.
Step 3: FSMC with Table III gains (the paper's SAMBA result) under the time-varying
        "challenging" disturbance of :class:`~taskspace_fsmc.disturbances.ChallengingDisturbance`.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from taskspace_fsmc.controllers import (
    FSMCGains,
    FuzzySlidingModeController,
    SlidingGains,
    TaskSpaceController,
)
from taskspace_fsmc.controllers import SlidingModeController as SMC
from taskspace_fsmc.disturbances import ChallengingDisturbance, ConstantDisturbance, Disturbance
from taskspace_fsmc.errors import SimulationError
from taskspace_fsmc.metrics import Metrics, compute_metrics
from taskspace_fsmc.paper import arm as paper
from taskspace_fsmc.references import Circle
from taskspace_fsmc.robots import load_robot
from taskspace_fsmc.simulation import SimulationResult, SimulationSettings, simulate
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
        return SimulationSettings(duration_s=self.duration_s, dt_s=self.dt_s,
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


def table_gains(table: dict, fuzzy: bool) -> Any:
    """The gains of a table: FSMCGains (with the membership widths) or SlidingGains."""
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
        settings = SimulationSettings(duration_s=duration_s, dt_s=scenario.dt_s,
                                      integrator=scenario.integrator, substeps=scenario.substeps)
    return RolloutSpec(robot=scenario.robot, reference=scenario.reference(), disturbance=dist,
                       q0=tuple(q0), qd0=tuple(qd0), settings=settings,
                       settling_window_s=min(scenario.settling_window_s, settings.duration_s / 2),
                       plant_samples=plant_samples, aggregate=aggregate)


@dataclass(frozen=True)
class TuningPlan:
    """How reproduce's Step 3 runs SAMBA (the paper gives no budget or population).

    Attributes:
        budget: rollouts per tuning run; population: bats; seed: the run's seed.
        workers: local worker processes (None: this process with the compiled kernel on
            every core, or one process per core without the kernel).
        effort: also tune with an effort weight on the RMS torque, chosen so that at Table
            II's gains the torque term is ``effort_ratio`` times the MRSE term (default off:
            the default cost's run already keeps the torque smooth and inside its limit).
        effort_ratio: see ``effort`` (default 10: the RMS torque hardly depends on the gains,
            it is mostly gravity and inertia along the path, so a weaker weight leaves it
            unchanged).
        duration_s: rollout length while tuning (None: the scenario's full run).
    """

    budget: int = 400
    population: int = 20
    seed: int = 0
    workers: int | None = None
    effort: bool = False
    effort_ratio: float = 10.0
    duration_s: float | None = None


@dataclass(frozen=True)
class TuningOutcome:
    key: str
    title: str
    result: Any  # tuning.TuningResult (imported when tuning runs)
    weights: dict


def run_paper_steps(scenario: PaperScenario | None = None, progress: bool = False,
                    log=print, tuning: TuningPlan | None = None):
    """Steps 1-3 of Section 8 on ``scenario``.

    Returns (outcomes, tunings). Outcomes are keyed smc, fsmc, ofsmc. Without ``tuning``
    Step 3 uses the paper's Table III gains; with it Step 3 (ofsmc) uses our gains tuned by
    SAMBA on the default cost (chattering-growth and limit penalties), and the outcomes also
    hold ofsmc_paper (ours, tuned on the paper's MRSE-only cost), step3_table_ii and
    step3_table_iii (the same scenario with the paper's gains) and, with ``tuning.effort``,
    ofsmc_effort.
    """
    scenario = scenario or PaperScenario()
    constant = ConstantDisturbance(scenario.constant_disturbance_N)
    challenging = scenario.challenging_disturbance
    fuzzy = FuzzySlidingModeController
    plan: list[tuple[str, str, type[TaskSpaceController], Any, Disturbance]] = [
        ("smc", "Step 1: SMC, Table II, constant disturbance", SMC,
         table_gains(paper.TABLE_II, fuzzy=False), constant),
        ("fsmc", "Step 2: FSMC, Table II, constant disturbance", fuzzy,
         table_gains(paper.TABLE_II, fuzzy=True), constant),
    ]
    tunings: dict[str, TuningOutcome] = {}
    if tuning is None:
        plan.append(("ofsmc", "Step 3: FSMC, Table III (paper's SAMBA gains), challenging "
                     "disturbance", fuzzy, table_gains(paper.TABLE_III, fuzzy=True), challenging))
    else:
        tunings = run_paper_tuning(scenario, tuning, progress, log)
        plan += [
            ("ofsmc", "Step 3: FSMC, our SAMBA gains (default cost), challenging disturbance",
             fuzzy, tunings["ofsmc"].result.gains, challenging),
            ("ofsmc_paper", "Step 3 scenario with our SAMBA gains (the paper's MRSE cost)",
             fuzzy, tunings["ofsmc_paper"].result.gains, challenging),
            ("step3_table_ii", "Step 3 scenario with Table II gains", fuzzy,
             table_gains(paper.TABLE_II, fuzzy=True), challenging),
            ("step3_table_iii", "Step 3 scenario with the paper's Table III gains", fuzzy,
             table_gains(paper.TABLE_III, fuzzy=True), challenging),
        ]
        if "ofsmc_effort" in tunings:
            plan.append(("ofsmc_effort", "Step 3: FSMC, SAMBA-tuned with an effort weight",
                         fuzzy, tunings["ofsmc_effort"].result.gains, challenging))
    outcomes = {}
    for key, title, cls, gains, dist in plan:
        start = time.perf_counter()
        outcomes[key] = run_step(scenario, key, title, cls, gains, dist, progress)
        mrse = outcomes[key].metrics.mrse_m
        assert mrse is not None  # the paper's task is a position task
        log(f"{title}: done in {time.perf_counter() - start:.1f} s, MRSE {mrse * 1e3:.4f} mm")
    return outcomes, tunings


def run_paper_tuning(scenario: PaperScenario, plan: TuningPlan, progress: bool,
                     log) -> dict[str, TuningOutcome]:
    """SAMBA on Step 3's scenario: the default cost (measured against Table II's gains), the
    paper's MRSE alone, then (optionally) MRSE plus an effort weight."""
    from taskspace_fsmc.tuning import (
        CostWeights,
        FSMCParameterization,
        TuningObjective,
        cost_weights,
        stability_bounds,
        tune,
    )
    from taskspace_fsmc.tuning.executors import make_executor

    spec = paper_rollout_spec(scenario, "challenging", plan.duration_s)
    start = table_gains(paper.TABLE_II, fuzzy=True)
    paper_cost = cost_weights("paper")  # the paper's MRSE-only cost, whatever tune defaults to
    objective = TuningObjective(spec, FSMCParameterization(2), paper_cost)
    bounds = stability_bounds(objective, start)
    runs = {"ofsmc": ("SAMBA, default cost", cost_weights("default")),
            "ofsmc_paper": ("SAMBA, paper's MRSE cost", paper_cost)}
    if plan.effort:
        reference = objective.evaluate(FSMCParameterization(2).encode(start))
        if reference.mrse_m is None or not reference.rms_torque_Nm:
            raise SimulationError(f"Table II's gains fail on Step 3's scenario: "
                                  f"{reference.failure}")
        weight = plan.effort_ratio * reference.mrse_m / reference.rms_torque_Nm
        runs["ofsmc_effort"] = ("SAMBA, MRSE + effort", CostWeights(rms_torque=weight))
    import os

    from taskspace_fsmc.simulation import compiled as kernel

    default_workers = 1 if kernel.available() else (os.cpu_count() or 1)
    executor = make_executor(plan.workers or default_workers)
    out = {}
    try:
        for key, (title, weights) in runs.items():
            log(f"tuning ({title}) with SAMBA: {plan.budget} rollouts, population "
                f"{plan.population}, seed {plan.seed}, on {executor.description} ...")
            obj = TuningObjective(spec, objective.parameterization, weights,
                                  reference_gains=start if weights.chattering_growth else None)
            result = tune(obj, bounds, budget=plan.budget, population=plan.population,
                          seed=plan.seed, executor=executor, start=start, progress=progress)
            log(f"  best cost {result.cost:.6g} after {result.nfev} rollouts in "
                f"{result.wall_time_s:.1f} s ({result.failures} failed rollouts)")
            out[key] = TuningOutcome(key, title, result, asdict(weights))
    finally:
        executor.close()
    return out
