"""One closed-loop experiment on any arm, with defaults that work everywhere.

This is what ``taskspace-fsmc simulate`` runs: load the arm, build the controller's estimated
model (the robot's shipped estimate, an uncertainty file, or by default link masses 10 % too
heavy), pick a reference around the end-effector's start, derive gains from the task-space
inertia and the effort limits (controllers/defaults.py), simulate, measure and write the
outputs. Without a start configuration (``q0``, robot.json's ``home_q`` or the registry's),
one is chosen for the arm and the task (:mod:`taskspace_fsmc.start`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from taskspace_fsmc.controllers import (
    FuzzySlidingModeController,
    SlidingGains,
    controller_class,
    default_gains,
)
from taskspace_fsmc.controllers.defaults import effort_notes
from taskspace_fsmc.disturbances import ChallengingDisturbance, ConstantDisturbance, NoDisturbance
from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.io import atomic_write_json
from taskspace_fsmc.metrics import Metrics, compute_metrics
from taskspace_fsmc.model import TaskSpaceModel, parse_axes
from taskspace_fsmc.preview import preview_configurations
from taskspace_fsmc.references import (
    Circle,
    PointToPoint,
    PoseReference,
    Reference,
    TabulatedReference,
)
from taskspace_fsmc.robots import Robot, check_task, load_robot
from taskspace_fsmc.simulation import SimulationResult, SimulationSettings, simulate
from taskspace_fsmc.stability import StabilityTrace, stability_margins, stability_trace
from taskspace_fsmc.start import StartChoice, choose_start
from taskspace_fsmc.uncertainty import ModelPerturbation, PlantEffects
from taskspace_fsmc.validation import choice, finite, flag, number, positive
from taskspace_fsmc.workspace import follow_reference

#: the estimate used when the robot ships none and no uncertainty file is given
DEFAULT_PERTURBATION = ModelPerturbation(mass_scale=1.1)
TRAJECTORIES = ("circle", "point-to-point")
DISTURBANCES = ("constant", "challenging", "none", "tuned")
PLANTS = ("pinocchio", "mujoco")


@dataclass(frozen=True)
class ExperimentSpec:
    """Everything one experiment needs; defaults work on any arm.

    Attributes:
        robot: robots/ name, URDF path or example-robot-data arm.
        frame: end-effector frame (default: the robot's).
        task: "position", "pose", or axis names (e.g. "x,z,ry", "x,y,z,rz"); default: the
            axes the arm can move (robots.default_axes). A task the arm cannot do is refused
            before the run (TaskAxesError).
        trajectory: "circle", "point-to-point", or a CSV file (columns t, then one per
            position axis of the task: x, y, z as the task selects them).
        controller: a name of taskspace_fsmc.controllers.CONTROLLERS.
        gains: a gains dict; None derives them from the task inertia.
        perturbation: the estimate's error; None uses the robot's shipped estimate when it
            has one, else DEFAULT_PERTURBATION.
        plant_effects: friction, sensor noise and delay in the plant (default none).
        radius_m, period_s: the circle's size and lap time; the circle starts at the
            end-effector's start position and ramps its speed up over the first second.
        duration_s, dt_s: simulated time and control period.
        disturbance: "constant" (disturbance_N on every translational axis), "challenging"
            or "none".
        q0: start configuration, one value per joint (rad; m for prismatic joints; one angle
            per continuous joint); default: the robot's home, else one chosen for the arm.
        locked_joints: joint name -> value (rad or m) held fixed (the model is reduced).
        allow_nonphysical_inertia: accept link inertias no rigid body has.
        settling_window_s: metrics after this time are the "after settling" ones.
        check_reference: check the reference against the arm's reach and singularities
            before the run (SimulationSettings.check_reference).
        plant: what integrates the true arm: "pinocchio" (ours) or "mujoco" (the same URDF
            compiled by MuJoCo; simulation/mujoco_plant.py).
        mujoco_limits: with the MuJoCo plant, carry the URDF's joint ranges, damping and
            effort saturation over (False: the ideal arm ours integrates).
        tuned_scenario: a tuning run's scenario (best_gains.json's "scenario"): the arm,
            task, start, estimate, reference and disturbance come from it instead of the
            fields above (duration_s, dt_s and disturbance may still override it, see
            :func:`with_tuned_scenario`).
        fit_radius: when the start is chosen and no start keeps the circle within the arm's
            reach and limits, halve the radius (twice at most) and say so.
        ideal_plant: a plant without the URDF's limits (SimulationSettings.ideal_plant).
            With the limits (default) the controller also clips its command to the URDF's
            effort limits, with saturation-aware switching.
        torque_rate_limit: the controller's torque-rate limit on every joint (N m/s), or
            None.
    """

    robot: str = "two_link"
    frame: str | None = None
    task: str | None = None
    trajectory: str = "circle"
    controller: str = FuzzySlidingModeController.name
    gains: dict | None = None
    perturbation: ModelPerturbation | None = None
    plant_effects: PlantEffects | None = None
    radius_m: float = 0.1
    period_s: float = 4.0
    duration_s: float = 6.0
    dt_s: float = 1e-3
    disturbance: str = "constant"
    disturbance_N: float = 5.0
    q0: tuple[float, ...] | None = None
    settling_window_s: float = 1.0
    integrator: str = "rk4"
    extra: dict = field(default_factory=dict)
    check_reference: bool = True
    plant: str = "pinocchio"
    mujoco_limits: bool = True
    locked_joints: dict[str, float] = field(default_factory=dict)
    allow_nonphysical_inertia: bool = False
    fit_radius: bool = True
    tuned_scenario: dict | None = None
    ideal_plant: bool = False
    torque_rate_limit: float | None = None

    def __post_init__(self):
        controller_class(self.controller)  # raises, listing the names, if unknown
        choice("plant", self.plant, PLANTS)
        flag("mujoco_limits", self.mujoco_limits)
        choice("disturbance", self.disturbance, DISTURBANCES)
        if self.disturbance == "tuned" and self.tuned_scenario is None:
            raise InvalidParameterError(
                "disturbance 'tuned' is the one of a tuned scenario; give tuned_scenario")
        for name in ("radius_m", "period_s", "duration_s", "dt_s"):
            positive(name, getattr(self, name))
        finite("disturbance_N", self.disturbance_N)
        number("settling_window_s", self.settling_window_s)
        flag("check_reference", self.check_reference)
        flag("ideal_plant", self.ideal_plant)
        if self.torque_rate_limit is not None:
            positive("torque_rate_limit", self.torque_rate_limit)
        if not 0 <= self.settling_window_s < self.duration_s:
            raise InvalidParameterError(
                f"settling_window_s must be in [0, duration_s = {self.duration_s}), got "
                f"{self.settling_window_s}")


@dataclass(frozen=True)
class ExperimentOutcome:
    spec: ExperimentSpec
    robot: Robot
    plant: TaskSpaceModel
    result: SimulationResult
    metrics: Metrics
    #: with the MuJoCo plant, what it carried over from the URDF (MujocoPlant.mapped)
    plant_mapping: dict | None = None
    start: StartChoice | None = None
    notes: tuple[str, ...] = ()
    #: the stability trace of a sliding-mode run (every 10th tick) its margins come from
    stability_trace: StabilityTrace | None = None


def _load(spec: ExperimentSpec, estimated: bool = False) -> Robot:
    return load_robot(spec.robot, frame=spec.frame, estimated=estimated,
                      locked_joints=spec.locked_joints,
                      allow_nonphysical_inertia=spec.allow_nonphysical_inertia)


def build_models(spec: ExperimentSpec) -> tuple[Robot, TaskSpaceModel, TaskSpaceModel]:
    """(robot, plant task model, the controller's estimated task model).

    Raises TaskAxesError before anything runs when the arm cannot do the task.
    """
    robot = _load(spec)
    axes = parse_axes(spec.task) if spec.task else robot.task_axes
    check_task(robot.model, robot.frame, axes)
    perturbation = spec.perturbation
    plant_model = robot.model
    if perturbation is None:
        try:
            estimate = _load(spec, estimated=True)
            est_model = estimate.model
        except InvalidParameterError:  # no shipped estimate
            est_model = DEFAULT_PERTURBATION.estimated_model(robot.model)
    else:
        est_model = perturbation.estimated_model(robot.model)
        plant_model = perturbation.true_model(robot.model, robot.frame)
    plant = TaskSpaceModel(plant_model, robot.frame, axes)
    return robot, plant, plant.with_model(est_model)


def build_reference(spec: ExperimentSpec, plant: TaskSpaceModel, q0: np.ndarray) -> Reference:
    """The circle or the point-to-point move starts where the end-effector starts."""
    start = plant.measure(q0, np.zeros(plant.nv))
    lin_axes = [a for a in plant.axes if a in "xyz"]
    if not lin_axes:
        raise InvalidParameterError("the task has no position axis; a trajectory needs one")
    p0 = start.position[["xyz".index(a) for a in lin_axes]]
    if Path(spec.trajectory).suffix == ".csv" or Path(spec.trajectory).is_file():
        position: Reference = TabulatedReference.from_csv(spec.trajectory, len(lin_axes),
                                               hint=f" or one of {', '.join(TRAJECTORIES)}")
    elif spec.trajectory == "circle":
        # the circle's plane: the last two position axes (y-z for 3-D, x-z for the planar
        # arm); a 1-axis task follows the circle edge-on (a cosine along its one axis)
        plane = (len(lin_axes) - 2, len(lin_axes) - 1) if len(lin_axes) >= 2 else (0,)
        center = p0.copy()
        center[plane[0]] -= spec.radius_m
        position = Circle(center, spec.radius_m, spec.period_s, plane=plane, ramp=1.0)
    elif spec.trajectory == "point-to-point":
        goal = p0.copy()
        goal[0] += spec.radius_m
        goal[-1] -= spec.radius_m / 2
        position = PointToPoint(p0, goal, duration=max(spec.duration_s / 2, 0.5), t0=0.2)
    else:
        raise InvalidParameterError(
            f"trajectory {spec.trajectory!r} is neither {' nor '.join(TRAJECTORIES)} nor a CSV "
            "file that exists")
    if not plant.has_orientation:
        return position
    return PoseReference(position, start.rotation, plant.axes)


def build_disturbance(spec: ExperimentSpec, plant: TaskSpaceModel):
    if spec.tuned_scenario is not None and spec.disturbance == "tuned":
        from taskspace_fsmc.descriptions import disturbance_from

        return disturbance_from(spec.tuned_scenario["disturbance"], plant.n_axes)
    if spec.disturbance == "none":
        return NoDisturbance(plant.n_axes)
    if spec.disturbance == "challenging":
        return ChallengingDisturbance(dim=plant.n_axes)
    value = np.array([spec.disturbance_N if a in "xyz" else 0.0 for a in plant.axes])
    return ConstantDisturbance(value)


def build_gains(spec: ExperimentSpec, estimate: TaskSpaceModel, q0: np.ndarray,
                path=None, effort_limits=None):
    cls = controller_class(spec.controller)
    if spec.gains is None:
        try:
            return default_gains(spec.controller, estimate, q0, spec.dt_s, path,
                                 effort_limits)
        except np.linalg.LinAlgError:  # one line, not a traceback (issue 16)
            raise InvalidParameterError(
                f"default gains cannot be derived at q0 = {np.round(q0, 4).tolist()}: the "
                f"task inertia is singular there (sigma_min(J) = "
                f"{estimate.smallest_singular_value(estimate.jacobian(q0)):.3g}); start away "
                f"from the singularity (--q0) or pass --gains") from None
    gains_class: Any = cls.gains_class  # a gains dataclass (controllers/gains.py)
    return gains_class.from_dict(spec.gains)


def push_N(spec: ExperimentSpec) -> float:
    """The steady push on every position axis the run applies (N): the constant one, the
    challenging profile's base, or none."""
    if spec.disturbance == "constant":
        return abs(spec.disturbance_N)
    return ChallengingDisturbance.base if spec.disturbance == "challenging" else 0.0


def resolve_start(spec: ExperimentSpec, robot: Robot, plant: TaskSpaceModel) -> StartChoice:
    """The run's start: spec.q0 (one value per joint), the robot's home, or one chosen."""
    if spec.q0 is not None:
        q0 = robot.configuration(spec.q0)
        return StartChoice(q0, "given", "given (q0 / --q0)")
    if robot.home_q is not None:
        source = robot.home_source or "robot"
        return StartChoice(np.asarray(robot.home_q, dtype=float), source,
                           f"the robot's home_q ({source})")
    return choose_start(plant, robot.effort_limits,
                        reference_for=lambda q: build_reference(spec, plant, q),
                        duration_s=spec.duration_s, push_N=push_N(spec), dt=spec.dt_s)


def _better(a: StartChoice, b: StartChoice) -> bool:
    """a follows the reference where b does not, or leaves a smaller push error."""
    if bool(a.path_ok) != bool(b.path_ok):
        return bool(a.path_ok)
    return (a.push_error_m or 0.0) < (b.push_error_m or 0.0)


@dataclass(frozen=True)
class Setup:
    """Everything a run needs, built before it starts (:func:`prepare`).

    Attributes:
        spec: the spec as run (its radius may be smaller than asked: ``fit_radius``).
        robot, plant, estimate: the arm, the true task model, the controller's model.
        start: the start configuration and how it was found.
        reference, gains: the trajectory from the start, and the gains.
        notes: what the limits do not allow, to say before the run.
    """

    spec: ExperimentSpec
    robot: Robot
    plant: TaskSpaceModel
    estimate: TaskSpaceModel
    start: StartChoice
    reference: Reference
    gains: object
    notes: tuple[str, ...]


def with_tuned_scenario(spec: ExperimentSpec, scenario: dict) -> ExperimentSpec:
    """``spec`` set to rerun a tuning run's scenario: its arm, task, start, estimate, reference
    and, unless ``spec.disturbance`` names another, its disturbance; duration, control period
    and settling window are the scenario's unless changed afterwards."""
    from taskspace_fsmc.tuning import RolloutSpec

    rollout = RolloutSpec.from_document(scenario)  # checks the whole document once
    return replace(spec, robot=rollout.robot, frame=rollout.frame,
                   task=",".join(rollout.axes) if rollout.axes else None,
                   duration_s=rollout.settings.duration_s, dt_s=rollout.settings.dt_s,
                   integrator=rollout.settings.integrator,
                   settling_window_s=rollout.settling_window_s, perturbation=rollout.estimate,
                   locked_joints=dict(rollout.locked_joints),
                   allow_nonphysical_inertia=rollout.allow_nonphysical_inertia,
                   q0=None, disturbance="tuned", tuned_scenario=scenario)


def _prepare_tuned(spec: ExperimentSpec):
    """prepare() for a tuned scenario: the rollout the tuner measured, rebuilt."""
    from taskspace_fsmc.descriptions import reference_from
    from taskspace_fsmc.start import StartChoice

    robot, plant, estimate = build_models(spec)
    doc = spec.tuned_scenario
    assert doc is not None
    q0 = np.asarray(doc["q0_rad"], dtype=float)  # Pinocchio's q, as the tuner ran it
    plant.check_state(q0)
    start = StartChoice(q0, "tuning scenario", "the tuned scenario's start (best_gains.json)")
    reference = reference_from(doc["reference"], plant.n_axes)
    gains = build_gains(spec, estimate, start.q)
    return Setup(spec, robot, plant, estimate, start, reference, gains, ())


def prepare(spec: ExperimentSpec) -> Setup:
    """Everything before the run: the models, the start, the reference, the gains."""
    if spec.tuned_scenario is not None:
        return _prepare_tuned(spec)
    robot, plant, estimate = build_models(spec)
    start = resolve_start(spec, robot, plant)
    notes = []
    if start.how == "chosen" and not start.fits and spec.fit_radius and (
            spec.trajectory == "circle"):
        first, original = spec, start
        for shrink in (0.5, 0.25):
            smaller = replace(first, radius_m=first.radius_m * shrink)
            retry = resolve_start(smaller, robot, plant)
            if _better(retry, start):
                spec, start = smaller, retry
            if retry.fits:
                break
        if spec is not first:
            why = ("leaves the reach or the limits from every start tried" if not
                   original.path_ok else "leaves more than 1.5 mm under the push at this "
                   "arm's inertia and control period")
            notes.append(f"the {first.radius_m * 100:g} cm circle {why}; using "
                         f"{spec.radius_m * 100:g} cm")
    q0 = start.q
    plant.check_state(q0)
    reference = build_reference(spec, plant, q0)
    path = follow_reference(plant, reference, q0, spec.duration_s) if spec.gains is None \
        else None
    path = path[1::3] if path else None  # ten configurations along the motion
    if path is not None:  # and, on a redundant arm, where its self-motion takes it
        path += preview_configurations(estimate, reference, q0, spec.duration_s)
    gains = build_gains(spec, estimate, q0, path, robot.effort_limits)
    notes += effort_notes(plant, [q0, *(path or [])], robot.effort_limits, push_N(spec))
    if start.path_ok is False:
        notes.append(f"start configuration: {start.detail}")
    return Setup(spec, robot, plant, estimate, start, reference, gains, tuple(notes))


def run_experiment(spec: ExperimentSpec, progress: bool = False,
                   notify=None) -> ExperimentOutcome:
    """Run ``spec``; ``notify(text)`` hears, before the run, what the limits do not allow."""
    setup = prepare(spec)
    spec, robot, plant, start, gains = (setup.spec, setup.robot, setup.plant, setup.start,
                                        setup.gains)
    for note in setup.notes:
        if notify is not None:
            notify(note)
    q0, reference = start.q, setup.reference
    controller = controller_class(spec.controller)(setup.estimate, gains,
                                                   **controller_limits(spec, robot))
    settings = simulation_settings(spec)
    disturbance = build_disturbance(spec, plant)
    integrator = None
    if spec.plant == "mujoco":
        from taskspace_fsmc.simulation.mujoco_plant import MujocoPlant

        integrator = MujocoPlant(robot.urdf_path, plant, disturbance, limits=spec.mujoco_limits)
    result = simulate(plant, controller, reference, disturbance, q0=q0, settings=settings,
                      plant_effects=spec.plant_effects, progress=progress, plant=integrator)
    stability = trace = None
    if isinstance(gains, SlidingGains):
        trace = stability_trace(result, plant, gains.lam, stride=10)
        stability = stability_margins(trace, gains)
    metrics = compute_metrics(result, settling_window=spec.settling_window_s, stability=stability)
    return ExperimentOutcome(spec, robot, plant, result, metrics,
                             integrator.mapped if integrator is not None else None, start,
                             setup.notes, trace)


def simulation_settings(spec: ExperimentSpec) -> SimulationSettings:
    """The SimulationSettings of ``spec``'s run."""
    return SimulationSettings(duration_s=spec.duration_s, dt_s=spec.dt_s,
                              integrator=spec.integrator, check_reference=spec.check_reference,
                              ideal_plant=spec.ideal_plant)


def controller_limits(spec: ExperimentSpec, robot: Robot) -> dict:
    """The controller's torque and torque-rate limits for ``spec``: the URDF's effort limits
    when the plant enforces them (the controller knows its actuators), none otherwise."""
    effort = robot.effort_limits
    use = not spec.ideal_plant and np.any(np.isfinite(effort))
    return {"torque_limit": effort if use else None,
            "torque_rate_limit": spec.torque_rate_limit}


def tuning_setup(spec: ExperimentSpec, plant_samples: int = 0, aggregate: str = "mean"):
    """(RolloutSpec, start gains) for tuning an FSMC on ``spec``'s experiment.

    The rollout uses the same arm, estimate, reference, disturbance and start as
    :func:`run_experiment`; the start gains are the defaults from the task inertia.
    """
    from taskspace_fsmc.tuning import RolloutSpec

    setup = prepare(replace(spec, controller=FuzzySlidingModeController.name, gains=None))
    spec, robot, plant, reference = setup.spec, setup.robot, setup.plant, setup.reference
    q0, start = setup.start.q, setup.gains
    rollout = RolloutSpec(
        robot=spec.robot, frame=robot.frame, axes=plant.axes, estimate=spec.perturbation,
        locked_joints=tuple(sorted(spec.locked_joints.items())),
        allow_nonphysical_inertia=spec.allow_nonphysical_inertia,
        reference=reference, disturbance=build_disturbance(spec, plant),
        q0=tuple(q0), settings=SimulationSettings(duration_s=spec.duration_s, dt_s=spec.dt_s,
                                                  integrator=spec.integrator,
                                                  ideal_plant=spec.ideal_plant),
        settling_window_s=spec.settling_window_s, plant_samples=plant_samples,
        aggregate=aggregate)
    return rollout, start, robot.effort_limits


def effort_report(outcome: ExperimentOutcome) -> dict:
    """Peak commanded torque per joint against the URDF's effort limits (N m).

    What reached the joints, and every other limit, is in ``metrics.limits``
    (:class:`~taskspace_fsmc.metrics.LimitMetrics`).
    """
    limits = outcome.robot.effort_limits
    peak = np.array(outcome.metrics.peak_torque_Nm)
    return {
        "effort_limit_Nm": [float(v) if np.isfinite(v) else None for v in limits],
        "peak_over_limit": (peak / limits).tolist(),
        "within_limits": bool(np.all(peak <= limits)),
        "joints_over_limit": [int(j) for j in np.nonzero(peak > limits)[0]],
    }


def what_ran(outcome: ExperimentOutcome) -> dict:
    """Which estimate, gains, start configuration and plant the run used, in words.

    ``spec.extra["gains_source"]`` (set by the CLI to the --gains file) overrides the
    generic "given" for gains passed in the spec.
    """
    spec = outcome.spec
    if spec.perturbation is not None:
        estimate = (f"the nominal model perturbed by {spec.perturbation.to_dict()} (the plant "
                    "is the URDF's model with the perturbation's true-model part)")
    else:
        try:
            shipped = load_robot(spec.robot, frame=spec.frame, estimated=True)
            estimate = f"the robot's shipped estimate ({shipped.urdf_path.name})"
        except InvalidParameterError:  # what build_models falls back to
            estimate = (f"the URDF's model with link masses scaled by "
                        f"{DEFAULT_PERTURBATION.mass_scale:g} (no shipped estimate)")
    if spec.gains is None:
        gains = ("derived from the estimate's task-space inertia at the start "
                 "(controllers/defaults.py)")
    else:
        gains = str(spec.extra.get("gains_source", "given in the experiment spec"))
    start = (outcome.start.detail if outcome.start is not None
             else "the robot's home configuration" if spec.q0 is None
             else "given (--q0 / ExperimentSpec.q0)")
    plant = {"pinocchio": "taskspace_fsmc's Pinocchio integrator" + (
                 ", ideal (no limits)" if spec.ideal_plant else
                 " with the URDF's limits (stops, effort saturation)"),
             "mujoco": "MuJoCo compiling the same URDF" + (
                 " with its joint ranges, damping and effort saturation"
                 if spec.mujoco_limits else ", ideal (no limits)")}[spec.plant]
    return {"estimate": estimate, "gains": gains, "start_configuration": start,
            "initial_q_rad": outcome.result.q[0].tolist(), "plant": plant}


def summary(outcome: ExperimentOutcome) -> dict:
    """The metrics.json document of one experiment: the scenario, the metrics, the limits."""
    r, spec = outcome.result, outcome.spec
    metrics = outcome.metrics.to_dict()
    metrics["units"].update(SUMMARY_UNITS)
    start = outcome.start.to_dict() if outcome.start is not None else None
    if start is not None:
        start["q_rad"] = outcome.robot.angles(r.q[0]).tolist()
        start["joints"] = outcome.robot.joint_names
    ran = what_ran(outcome)
    return {
        "robot": outcome.robot.name, "frame": outcome.plant.frame, "axes": list(r.axes),
        "nq": outcome.robot.nq, "controller": r.controller, "gains": r.gains,
        "start": start, "locked_joints": outcome.robot.locked_joints,
        "notes": list(outcome.notes),
        "scenario": {"trajectory": r.reference, "disturbance": r.disturbance_info,
                     "duration_s": spec.duration_s, "dt_s": spec.dt_s,
                     "integrator": spec.integrator, "initial_q_rad": r.q[0].tolist(),
                     "perturbation": (spec.perturbation.to_dict() if spec.perturbation
                                      else ran["estimate"]),
                     "plant_effects": r.plant_effects},
        "ran": ran,
        "plant_limits": ("ideal: no limits enforced" if spec.ideal_plant else
                         "the URDF's limits enforced: effort saturation, rigid position stops "
                         "(no penetration), velocity reported"),
        **metrics,
        "within_limits": (outcome.metrics.limits.within_limits
                          if outcome.metrics.limits is not None else None),
        "effort": effort_report(outcome),
        "singularity": {"min_sigma_min": float(r.sigma_min.min()),
                        "max_lambda_condition": float(np.nanmax(r.lambda_condition)),
                        "damped_steps": r.damped_steps},
        "plant": {"integrator": spec.plant, **(outcome.plant_mapping or {})},
        "wall_time_s": r.wall_time_s,
        "wall_time_per_simulated_s": r.wall_time_s / spec.duration_s,
    }


#: units of the summary's keys that carry none in their name
SUMMARY_UNITS = {
    "gains": "lam 1/s, K N (N m on orientation axes), A N s/m, gamma m/s; kp 1/s^2, kd 1/s",
    "scenario.trajectory": "m, s (the keys say which)",
    "effort.peak_over_limit": "ratio of the peak torque to the URDF's effort limit, per joint",
    "singularity.min_sigma_min": "smallest singular value of the task Jacobian (m/rad)",
    "singularity.max_lambda_condition": "condition number of J M^-1 J^T (1)",
    "singularity.damped_steps": "count of control ticks",
    "nq": "count of joint coordinates",
    "ran": "words; initial_q_rad in rad",
}


def write_metrics(outcome: ExperimentOutcome, out_dir: str | Path) -> dict:
    """metrics.json of one experiment in ``out_dir``; returns its document.

    The figures are drawn by :func:`taskspace_fsmc.viz.figures.write_run_figures`.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    document = summary(outcome)
    atomic_write_json(out / "metrics.json", document)
    return document


#: the SimulationResult series that timeseries.npz holds (one row per control tick), and the
#: keys of the stability trace it holds for a sliding-mode law (saved_run reads both back)
TIMESERIES_SERIES = ("t", "q", "qd", "x", "xdot", "x_d", "xdot_d", "xddot_d", "e", "s", "F",
                     "F_hat", "u", "tau", "tau_null", "disturbance", "windup_offset",
                     "sigma_min", "damping")
STABILITY_KEYS = ("stability_t", "stability_delta_f", "stability_dDx_dt")
#: timeseries.npz: key -> unit (README: "The run's time series")
TIMESERIES_UNITS = {
    "t": "s",
    "q": "rad (m for prismatic joints), (N+1, nq)",
    "qd": "rad/s (m/s), (N+1, nv)",
    "x": "task coordinates: m (position axes), rad (rotation vector, orientation axes)",
    "xdot": "m/s, rad/s", "x_d": "m, rad", "xdot_d": "m/s, rad/s", "xddot_d": "m/s^2, rad/s^2",
    "e": "tracking error x - x_d: m, rad (log3(R R_d^T))", "s": "sliding variable: m/s, rad/s",
    "F": "task-space force command: N, N m", "F_hat": "model-based feed-forward: N, N m",
    "u": "the controller's joint torque command: N m (N for prismatic joints), (N+1, nv)",
    "tau": "the torque that reached the joints (u after the actuator saturation): N m",
    "tau_null": "null-space part of u: N m", "disturbance": "task-space disturbance: N, N m",
    "windup_offset": "the saturation-aware switching's error offset: m, rad",
    "sigma_min": "sigma_min of the true task Jacobian: m/rad",
    "damping": "mu^2 of the damped task-inertia inversion (0: exact)",
    "position_lower": "URDF position limits per joint: rad (m); NaN where none",
    "position_index": "the column of q that holds each joint's position; -1: no position limit",
    "position_units": "rad or m, per joint",
    "position_upper": "rad (m); NaN where none", "effort_limit": "N m (N); inf where none",
    "velocity_limit": "rad/s (m/s); inf where none",
    "joint_names": "one per joint (velocity index)", "axes": "task axes, one per column of x",
    "stability_t": "s: the ticks of the stability trace (every 10th; a sliding-mode law only)",
    "stability_delta_f": "N, N m: Delta f per axis at those ticks",
    "stability_dDx_dt": "kg/s: dD_x/dt at those ticks, (samples, n, n)",
}


def write_timeseries(outcome: ExperimentOutcome, out_dir: str | Path) -> Path:
    """timeseries.npz of one experiment in ``out_dir`` (keys and units: TIMESERIES_UNITS)."""
    from taskspace_fsmc.io import atomic_write_npz
    from taskspace_fsmc.limits import JointLimits

    r = outcome.result
    limits = r.joint_limits or JointLimits.from_model(outcome.plant.model)
    arrays = {k: getattr(r, k) for k in TIMESERIES_SERIES}
    arrays.update(position_lower=limits.lower, position_upper=limits.upper,
                  position_index=limits.q_index,
                  position_units=np.array(limits.position_units, dtype=str),
                  effort_limit=limits.effort, velocity_limit=limits.velocity,
                  joint_names=np.array(limits.names, dtype=str),
                  axes=np.array(r.axes, dtype=str),
                  units=np.array([f"{k}: {v}" for k, v in TIMESERIES_UNITS.items()], dtype=str))
    trace = outcome.stability_trace
    if trace is not None:  # what the stability figure draws: `taskspace-fsmc plot` reads it
        arrays.update(zip(STABILITY_KEYS, (trace.t, trace.delta_f, trace.dDx_dt), strict=True))
    return atomic_write_npz(Path(out_dir) / "timeseries.npz", **arrays)


def _refuse_nulls(value, path, what: str, where: str = "") -> None:
    """null is not a default: a key given as null is refused (leave it out instead)."""
    if value is None:
        raise InvalidParameterError(
            f"{what} {path}: {where or 'the document'} is null; null is not a default, leave "
            f"the key out to get the default")
    if isinstance(value, dict):
        for k, v in value.items():
            _refuse_nulls(v, path, what, f"{where}.{k}" if where else str(k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _refuse_nulls(v, path, what, f"{where}[{i}]")


def load_gains_file(path: str | Path) -> tuple[str | None, dict, dict | None]:
    """(controller name or None, gains dict, tuned scenario or None) from a JSON file: a
    best_gains.json, or a plain dict of gains.

    Read with the size and depth limits of :func:`taskspace_fsmc.inputs.load_json`; nulls in
    the gains are refused (null is not a default).
    """
    from taskspace_fsmc.inputs import load_json

    data = load_json(path, "gains file")
    if not isinstance(data, dict):
        raise InvalidParameterError(f"gains file {path} must hold a JSON object")
    if "gains" in data:
        controller = data.get("controller")
        if controller is not None and not isinstance(controller, str):
            raise InvalidParameterError(
                f"gains file {path}: controller must be a name like 'fsmc', got {controller!r}")
        _refuse_nulls(data["gains"], path, "gains file", "gains")
        scenario = data.get("scenario") or None
        if scenario is not None and not isinstance(scenario, dict):
            raise InvalidParameterError(
                f"gains file {path}: scenario must be the JSON object tune writes, got "
                f"{type(scenario).__name__}")
        return controller, data["gains"], scenario
    _refuse_nulls(data, path, "gains file")
    return None, data, None


def load_uncertainty_file(path: str | Path) -> tuple[ModelPerturbation, PlantEffects | None]:
    """{"model": {...ModelPerturbation}, "plant": {...PlantEffects}} from JSON (limits and
    nulls as in :func:`load_gains_file`)."""
    from taskspace_fsmc.inputs import load_json

    data = load_json(path, "uncertainty file")
    if not isinstance(data, dict) or not set(data) <= {"model", "plant"}:
        raise InvalidParameterError(
            f"uncertainty file {path} must be a JSON object with keys 'model' and/or 'plant'")
    _refuse_nulls(data, path, "uncertainty file")
    model = ModelPerturbation.from_dict(data.get("model", {}))
    plant = PlantEffects.from_dict(data["plant"]) if "plant" in data else None
    return model, plant
