"""One closed-loop experiment on any arm, with defaults that work everywhere.

This is what ``taskspace-fsmc simulate`` runs: load the arm, build the controller's estimated
model (the robot's shipped estimate, an uncertainty file, or by default link masses 10 % too
heavy), pick a reference around the end-effector's start, derive gains from the task-space
inertia (controllers/defaults.py), simulate, measure and write the outputs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from taskspace_fsmc.controllers import (
    FuzzySlidingModeController,
    SlidingGains,
    controller_class,
)
from taskspace_fsmc.disturbances import ChallengingDisturbance, ConstantDisturbance, NoDisturbance
from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.io import atomic_write_json
from taskspace_fsmc.metrics import Metrics, compute_metrics
from taskspace_fsmc.model import TaskSpaceModel
from taskspace_fsmc.references import (
    Circle,
    PointToPoint,
    PoseReference,
    Reference,
    TabulatedReference,
)
from taskspace_fsmc.robots import Robot, load_robot
from taskspace_fsmc.simulation import SimulationResult, SimulationSettings, simulate
from taskspace_fsmc.stability import stability_margins, stability_trace
from taskspace_fsmc.uncertainty import ModelPerturbation, PlantEffects
from taskspace_fsmc.validation import choice, finite, flag, number, positive

#: the estimate used when the robot ships none and no uncertainty file is given
DEFAULT_PERTURBATION = ModelPerturbation(mass_scale=1.1)
TRAJECTORIES = ("circle", "point-to-point")
DISTURBANCES = ("constant", "challenging", "none")


@dataclass(frozen=True)
class ExperimentSpec:
    """Everything one experiment needs; defaults work on any arm.

    Attributes:
        robot: robots/ name, URDF path or example-robot-data arm.
        frame: end-effector frame (default: the robot's).
        task: "position", "pose", or axis names (e.g. "x,z,rz").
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
        q0: start configuration (default: the robot's home).
        settling_window_s: metrics after this time are the "after settling" ones.
        check_reference: check the reference against the arm's reach and singularities
            before the run (SimulationSettings.check_reference).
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
    ideal_plant: bool = False
    torque_rate_limit: float | None = None

    def __post_init__(self):
        controller_class(self.controller)  # raises, listing the names, if unknown
        choice("disturbance", self.disturbance, DISTURBANCES)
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


def build_models(spec: ExperimentSpec) -> tuple[Robot, TaskSpaceModel, TaskSpaceModel]:
    """(robot, plant task model, the controller's estimated task model)."""
    robot = load_robot(spec.robot, frame=spec.frame)
    axes = spec.task or robot.task_axes
    perturbation = spec.perturbation
    plant_model = robot.model
    if perturbation is None:
        try:
            estimate = load_robot(spec.robot, frame=spec.frame, estimated=True)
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
        position = TabulatedReference.from_csv(spec.trajectory, len(lin_axes),
                                               hint=f" or one of {', '.join(TRAJECTORIES)}")
    elif spec.trajectory == "circle":
        # the circle's plane: the last two position axes (y-z for 3-D, x-z for the planar arm)
        plane = (len(lin_axes) - 2, len(lin_axes) - 1) if len(lin_axes) >= 2 else None
        if plane is None:
            raise InvalidParameterError("a circle needs at least two position axes")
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
    if len(lin_axes) != 3:
        raise InvalidParameterError(
            f"an orientation task needs all three position axes with it, got {plant.axes}")
    return PoseReference(position, start.rotation, plant.axes)


def build_disturbance(spec: ExperimentSpec, plant: TaskSpaceModel):
    if spec.disturbance == "none":
        return NoDisturbance(plant.n_axes)
    if spec.disturbance == "challenging":
        return ChallengingDisturbance(dim=plant.n_axes)
    value = np.array([spec.disturbance_N if a in "xyz" else 0.0 for a in plant.axes])
    return ConstantDisturbance(value)


def build_gains(spec: ExperimentSpec, estimate: TaskSpaceModel, q0: np.ndarray):
    cls = controller_class(spec.controller)
    if spec.gains is None:
        return cls.default_gains(estimate, q0, dt=spec.dt_s)
    return cls.gains_class.from_dict(spec.gains)


def run_experiment(spec: ExperimentSpec, progress: bool = False) -> ExperimentOutcome:
    robot, plant, estimate = build_models(spec)
    q0 = np.asarray(spec.q0 if spec.q0 is not None else robot.home_q, dtype=float)
    plant.check_state(q0)
    gains = build_gains(spec, estimate, q0)
    controller = controller_class(spec.controller)(estimate, gains,
                                                   **controller_limits(spec, robot))
    reference = build_reference(spec, plant, q0)
    settings = simulation_settings(spec)
    result = simulate(plant, controller, reference, build_disturbance(spec, plant), q0=q0,
                      settings=settings, plant_effects=spec.plant_effects, progress=progress)
    stability = None
    if isinstance(gains, SlidingGains):
        stability = stability_margins(stability_trace(result, plant, gains.lam, stride=10), gains)
    metrics = compute_metrics(result, settling_window=spec.settling_window_s, stability=stability)
    return ExperimentOutcome(spec, robot, plant, result, metrics)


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

    robot, plant, estimate = build_models(spec)
    q0 = np.asarray(spec.q0 if spec.q0 is not None else robot.home_q, dtype=float)
    plant.check_state(q0)
    start = build_gains(replace(spec, controller=FuzzySlidingModeController.name), estimate, q0)
    rollout = RolloutSpec(
        robot=spec.robot, frame=spec.frame, axes=plant.axes, estimate=spec.perturbation,
        reference=build_reference(spec, plant, q0), disturbance=build_disturbance(spec, plant),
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


def summary(outcome: ExperimentOutcome) -> dict:
    """The metrics.json document of one experiment: the scenario, the metrics, the limits."""
    r, spec = outcome.result, outcome.spec
    return {
        "robot": outcome.robot.name, "frame": outcome.plant.frame, "axes": list(r.axes),
        "nq": outcome.robot.nq, "controller": r.controller, "gains": r.gains,
        "scenario": {"trajectory": r.reference, "disturbance": r.disturbance_info,
                     "duration_s": spec.duration_s, "dt_s": spec.dt_s,
                     "integrator": spec.integrator, "initial_q_rad": r.q[0].tolist(),
                     "perturbation": (spec.perturbation.to_dict() if spec.perturbation
                                      else "robot's shipped estimate or mass_scale 1.1"),
                     "plant_effects": r.plant_effects},
        "units": "per-axis values in m (position rows) or rad (orientation rows); torques N m",
        "plant": ("ideal: no limits enforced" if spec.ideal_plant else
                  "the URDF's limits enforced: effort saturation, rigid position stops "
                  "(no penetration), velocity reported"),
        **outcome.metrics.to_dict(),
        "within_limits": (outcome.metrics.limits.within_limits
                          if outcome.metrics.limits is not None else None),
        "effort": effort_report(outcome),
        "singularity": {"min_sigma_min": float(r.sigma_min.min()),
                        "max_lambda_condition": float(np.nanmax(r.lambda_condition)),
                        "damped_steps": r.damped_steps},
        "wall_time_s": r.wall_time_s,
        "wall_time_per_simulated_s": r.wall_time_s / spec.duration_s,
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
    "position_upper": "rad (m); NaN where none", "effort_limit": "N m (N); inf where none",
    "velocity_limit": "rad/s (m/s); inf where none",
    "joint_names": "one per joint (velocity index)", "axes": "task axes, one per column of x",
}


def write_timeseries(outcome: ExperimentOutcome, out_dir: str | Path) -> Path:
    """timeseries.npz of one experiment in ``out_dir`` (keys and units: TIMESERIES_UNITS)."""
    from taskspace_fsmc.io import atomic_write_npz
    from taskspace_fsmc.limits import JointLimits

    r = outcome.result
    limits = r.joint_limits or JointLimits.from_model(outcome.plant.model)
    arrays = {k: getattr(r, k) for k in (
        "t", "q", "qd", "x", "xdot", "x_d", "xdot_d", "xddot_d", "e", "s", "F", "F_hat", "u",
        "tau", "tau_null", "disturbance", "windup_offset", "sigma_min", "damping")}
    arrays.update(position_lower=limits.lower, position_upper=limits.upper,
                  effort_limit=limits.effort, velocity_limit=limits.velocity,
                  joint_names=np.array(limits.names, dtype=str),
                  axes=np.array(r.axes, dtype=str),
                  units=np.array([f"{k}: {v}" for k, v in TIMESERIES_UNITS.items()], dtype=str))
    return atomic_write_npz(Path(out_dir) / "timeseries.npz", **arrays)


def load_gains_file(path: str | Path) -> tuple[str | None, dict]:
    """(controller name or None, gains dict) from a JSON file (best_gains.json format)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InvalidParameterError(f"cannot read gains file {path}: {exc}") from exc
    if not isinstance(data, dict):
        raise InvalidParameterError(f"gains file {path} must hold a JSON object")
    if "gains" in data:
        return data.get("controller"), data["gains"]
    return None, data


def load_uncertainty_file(path: str | Path) -> tuple[ModelPerturbation, PlantEffects | None]:
    """{"model": {...ModelPerturbation}, "plant": {...PlantEffects}} from JSON."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InvalidParameterError(f"cannot read uncertainty file {path}: {exc}") from exc
    if not isinstance(data, dict) or not set(data) <= {"model", "plant"}:
        raise InvalidParameterError(
            f"uncertainty file {path} must be a JSON object with keys 'model' and/or 'plant'")
    model = ModelPerturbation.from_dict(data.get("model", {}))
    plant = PlantEffects.from_dict(data["plant"]) if "plant" in data else None
    return model, plant
