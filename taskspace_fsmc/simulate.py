"""Closed-loop simulation: controller at its own rate with zero-order hold, plant by RK4.

The plant is the *true* model; the controller carries its own (estimated) model. Each control
tick the controller reads the joint state (encoders) and the true end-effector position and
velocity (the paper's task-space measurement), and its torque is held until the next tick.
The task-space disturbance reaches the plant through the true Jacobian: M qdd + h = u - J^T T_dx.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from taskspace_fsmc.controllers.base import TaskSpaceController
from taskspace_fsmc.disturbances import Disturbance, NoDisturbance
from taskspace_fsmc.errors import (
    InvalidParameterError,
    ShapeError,
    SimulationDivergedError,
    SingularConfigurationError,
)
from taskspace_fsmc.model import TaskSpaceModel
from taskspace_fsmc.references import Reference
from taskspace_fsmc.uncertainty import PlantEffects

INTEGRATORS = ("rk4", "semi-implicit-euler")
ENGINES = ("auto", "python", "compiled")


@dataclass(frozen=True)
class SimulationSettings:
    """How a run is integrated and when it is stopped.

    Attributes:
        duration: simulated time (s), > 0.
        dt: control period (s), > 0; the controller runs at 1/dt Hz (default 1 kHz).
        substeps: plant integration steps per control period (>= 1).
        integrator: "rk4" (classic fourth order) or "semi-implicit-euler".
        min_singular_value: stop when sigma_min of the true task Jacobian drops below this
            (m/rad): the arm is at a singularity. None: never stop for it, and let the
            damped inversion of the task inertia carry the run through.
        max_error: stop when |e| on any axis exceeds this (m): the loop has diverged.
        max_joint_velocity: stop when any |qd| exceeds this (rad/s).
        check_reference: before the run, check that the reference stays within the arm's
            reach and (tasks with as many axes as joints) that following it keeps
            sigma_min(J) >= min_singular_value (taskspace_fsmc.workspace); False skips both.
    """

    duration: float = 10.0
    dt: float = 1e-3
    substeps: int = 1
    integrator: str = "rk4"
    min_singular_value: float | None = 1e-2
    max_error: float = 2.0
    max_joint_velocity: float = 100.0
    check_reference: bool = True

    def __post_init__(self):
        if not isinstance(self.check_reference, (bool, np.bool_)):
            raise InvalidParameterError(
                f"check_reference must be True or False, got {self.check_reference!r}")
        names = ["duration", "dt", "max_error", "max_joint_velocity"]
        if self.min_singular_value is not None:
            names.append("min_singular_value")
        for name in names:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                raise InvalidParameterError(f"{name} must be a number, got {value!r}")
            if not (np.isfinite(value) and value > 0):
                raise InvalidParameterError(f"{name} must be finite and > 0, got {value!r}")
        if self.dt > self.duration:
            raise InvalidParameterError(
                f"dt ({self.dt} s) must not exceed duration ({self.duration} s)")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise InvalidParameterError(f"substeps must be an integer >= 1, got {self.substeps}")
        if self.integrator not in INTEGRATORS:
            raise InvalidParameterError(
                f"integrator {self.integrator!r} is not known; choose one of {INTEGRATORS}")

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.dt))


@dataclass(frozen=True)
class SimulationResult:
    """Time series of one run, sampled at the control ticks (row k at t = k dt).

    Units (position rows / orientation rows): t (s), q (rad), qd (rad/s), x, x_d, e (m / rad),
    xdot, xdot_d, s (m/s / rad/s), xddot_d (m/s^2 / rad/s^2), F, F_hat, disturbance (N / N m),
    u, tau_null (N m). Singularity log per tick: sigma_min (sigma_min of the true J, m/rad),
    lambda_condition (condition number of the controller's J M^-1 J^T), damping (mu^2 of the
    controller's damped inversion, 0 where the exact inverse was used). x of orientation rows
    is the rotation vector log3(R), for plots; the controller's error uses log3(R R_d^T).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    x_d: np.ndarray
    xdot_d: np.ndarray
    xddot_d: np.ndarray
    e: np.ndarray
    s: np.ndarray
    F: np.ndarray
    F_hat: np.ndarray
    u: np.ndarray
    disturbance: np.ndarray
    sigma_min: np.ndarray
    lambda_condition: np.ndarray
    damping: np.ndarray
    tau_null: np.ndarray
    controller: str
    gains: dict
    axes: tuple[str, ...]
    settings: SimulationSettings
    reference: dict = field(default_factory=dict)
    disturbance_info: dict = field(default_factory=dict)
    plant_effects: dict = field(default_factory=dict)
    wall_time_s: float = 0.0
    #: "python" (this module's loop) or "compiled" (taskspace_fsmc.kernel)
    engine: str = "python"

    @property
    def damped_steps(self) -> int:
        """How many control ticks used the damped inversion."""
        return int(np.count_nonzero(self.damping > 0))


class Plant:
    """The true arm plus the disturbance and friction: joint accelerations for a held torque."""

    def __init__(self, model: TaskSpaceModel, disturbance: Disturbance,
                 effects: PlantEffects | None = None):
        self.model = model
        self.disturbance = disturbance
        self.effects = effects if effects is not None and effects.has_friction else None

    def acceleration(self, t: float, q: np.ndarray, qd: np.ndarray, u: np.ndarray):
        J = self.model.jacobian(q)
        tau = u - J.T @ self.disturbance(t)
        if self.effects is not None:
            tau = tau + self.effects.friction_torque(qd)
        return self.model.forward_dynamics(q, qd, tau)

    def step(self, t, q, qd, u, h, integrator):
        m = self.model.model
        if integrator == "semi-implicit-euler":
            qd_next = qd + h * self.acceleration(t, q, qd, u)
            return pin.integrate(m, q, qd_next * h), qd_next
        # classic RK4 on (q, qd); positions advanced with pin.integrate (exact for R^n joints)
        a1 = self.acceleration(t, q, qd, u)
        v2 = qd + 0.5 * h * a1
        q2 = pin.integrate(m, q, 0.5 * h * qd)
        a2 = self.acceleration(t + 0.5 * h, q2, v2, u)
        v3 = qd + 0.5 * h * a2
        q3 = pin.integrate(m, q, 0.5 * h * v2)
        a3 = self.acceleration(t + 0.5 * h, q3, v3, u)
        v4 = qd + h * a3
        q4 = pin.integrate(m, q, h * v3)
        a4 = self.acceleration(t + h, q4, v4, u)
        q_next = pin.integrate(m, q, h / 6.0 * (qd + 2 * v2 + 2 * v3 + v4))
        qd_next = qd + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
        return q_next, qd_next


def simulate(
    plant_model: TaskSpaceModel,
    controller: TaskSpaceController,
    reference: Reference,
    disturbance: Disturbance | None = None,
    *,
    q0: np.ndarray,
    qd0: np.ndarray | None = None,
    settings: SimulationSettings | None = None,
    plant_effects: PlantEffects | None = None,
    progress: bool = False,
    engine: str = "auto",
) -> SimulationResult:
    """Run the closed loop and return its time series.

    Args:
        plant_model: the true arm seen through the task frame and axes.
        controller: any :class:`TaskSpaceController` (it holds the estimated model).
        reference: the desired trajectory, with as many axes as the task.
        disturbance: task-space force on the plant (default none).
        q0, qd0: initial joint state (rad, rad/s; qd0 defaults to rest).
        settings: duration, rates, integrator and stop criteria.
        plant_effects: friction in the plant, noise and delay on the measurement.
        progress: show a progress bar (tqdm) on stderr (Python engine; compiled runs take
            milliseconds).
        engine: "auto" (default) runs the compiled kernel when it is built and supports the
            set-up (the four controllers of taskspace_fsmc.controllers), else this module's
            Python loop; "python" forces the Python loop (the readable reference); "compiled"
            requires the kernel. Both give the same trajectories (tests/test_kernel.py);
            ``result.engine`` says which ran.

    Raises:
        SimulationDivergedError: a non-finite state or torque, or a bound exceeded; the
            message says when and which quantity.
        SingularConfigurationError: sigma_min(J) fell below its bound.
        WorkspaceError, TrajectorySingularError: found before the run (unless
            ``settings.check_reference`` is False): the reference leaves the arm's reach, or
            following it passes a singular configuration; the message gives time and point.
    """
    if engine not in ENGINES:
        raise InvalidParameterError(f"engine {engine!r} is not known; choose one of {ENGINES}")
    settings = settings or SimulationSettings()
    n_axes = plant_model.n_axes
    plant_model.check_state(np.asarray(q0, dtype=float), qd0)
    if reference.dim != n_axes:
        raise ShapeError(f"reference has {reference.dim} axes but the task {plant_model.axes} "
                         f"has {n_axes}")
    if settings.check_reference:
        from taskspace_fsmc.workspace import check_reference

        check_reference(plant_model, reference, np.asarray(q0, dtype=float), settings.duration,
                        settings.dt, settings.min_singular_value)
    if engine != "python":
        from taskspace_fsmc import kernel

        reason = kernel.unsupported_reason(plant_model, controller, plant_effects)
        if reason is None:
            return kernel.simulate_compiled(plant_model, controller, reference, disturbance,
                                            q0=q0, qd0=qd0, settings=settings,
                                            plant_effects=plant_effects)
        if engine == "compiled":
            raise InvalidParameterError(f"engine='compiled' cannot run this set-up: {reason}")
    disturbance = disturbance or NoDisturbance(n_axes)
    q = np.array(q0, dtype=float)
    qd = np.zeros(plant_model.nv) if qd0 is None else np.array(qd0, dtype=float)
    if controller.model.n_axes != n_axes:
        raise ShapeError(f"controller's task has {controller.model.n_axes} axes, the plant's "
                         f"{n_axes}")
    plant = Plant(plant_model, disturbance, plant_effects)
    sensor = plant_effects.sensor() if plant_effects is not None else None
    controller.reset()
    N = settings.n_steps
    h = settings.dt / settings.substeps
    rec = {k: np.empty((N + 1, n_axes)) for k in (
        "x", "xdot", "x_d", "xdot_d", "xddot_d", "e", "s", "F", "F_hat", "disturbance")}
    rec_q = np.empty((N + 1, plant_model.nq))
    rec_qd = np.empty((N + 1, plant_model.nv))
    rec_u = np.empty((N + 1, plant_model.nv))
    rec_null = np.empty((N + 1, plant_model.nv))
    sigma = np.empty(N + 1)
    condition = np.empty(N + 1)
    damping = np.empty(N + 1)
    t_axis = np.arange(N + 1) * settings.dt
    bar = _progress_bar(N, progress, controller.name)
    start = time.perf_counter()
    for k in range(N + 1):
        t = t_axis[k]
        truth = plant_model.measure(q, qd)
        x = plant_model.task_coordinates(truth.position, truth.rotation)
        xdot = truth.velocity[plant_model.rows]
        sigma[k] = plant_model.smallest_singular_value(plant_model.jacobian(q))
        if settings.min_singular_value is not None and sigma[k] < settings.min_singular_value:
            raise SingularConfigurationError(
                f"singular configuration at t = {t:.4f} s: sigma_min(J) = {sigma[k]:.3g} < "
                f"{settings.min_singular_value:g} at q = {np.round(q, 4).tolist()}; keep the "
                "trajectory away from the singularity (e.g. |sin q2| >= 0.2 for the planar arm)",
                time=t)
        ref = reference.sample(t)
        cmd = controller.compute(q, qd, truth if sensor is None else sensor(truth), ref)
        _check_step(t, q, qd, cmd.u, cmd.e, settings)
        rec_q[k], rec_qd[k], rec_u[k], rec_null[k] = q, qd, cmd.u, cmd.tau_null
        damping[k] = cmd.damping
        condition[k] = _condition(cmd, controller)
        for key, value in (("x", x), ("xdot", xdot), ("x_d", ref.x), ("xdot_d", ref.xdot),
                           ("xddot_d", ref.xddot), ("e", cmd.e), ("s", cmd.s), ("F", cmd.F),
                           ("F_hat", cmd.F_hat), ("disturbance", disturbance(t))):
            rec[key][k] = value
        if k == N:
            break
        for sub in range(settings.substeps):
            q, qd = plant.step(t + sub * h, q, qd, cmd.u, h, settings.integrator)
        if bar is not None and k % max(N // 100, 1) == 0:
            bar.update(max(N // 100, 1))
    if bar is not None:
        bar.close()
    return SimulationResult(
        t=t_axis, q=rec_q, qd=rec_qd, u=rec_u, sigma_min=sigma, lambda_condition=condition,
        damping=damping, tau_null=rec_null,
        plant_effects=plant_effects.to_dict() if plant_effects is not None else {},
        controller=controller.name, gains=controller.gains.to_dict(), axes=plant_model.axes,
        settings=settings, reference=reference.describe(),
        disturbance_info=disturbance.describe(), wall_time_s=time.perf_counter() - start,
        **rec)


def _condition(cmd, controller: TaskSpaceController) -> float:
    """cond(J M^-1 J^T) of the controller's model at this tick (from its last evaluation)."""
    terms = controller.last_terms
    return terms.Lambda_inv_condition if terms is not None else float("nan")


def _check_step(t, q, qd, u, e, settings: SimulationSettings) -> None:
    for name, value in (("q", q), ("qd", qd), ("torque u", u), ("error e", e)):
        if not np.all(np.isfinite(value)):
            raise SimulationDivergedError(
                f"simulation diverged at t = {t:.4f} s: {name} is not finite ({value})", time=t)
    if np.max(np.abs(qd)) > settings.max_joint_velocity:
        raise SimulationDivergedError(
            f"simulation diverged at t = {t:.4f} s: |qd| = {np.max(np.abs(qd)):.3g} rad/s "
            f"exceeds max_joint_velocity = {settings.max_joint_velocity:g}", time=t)
    if np.max(np.abs(e)) > settings.max_error:
        raise SimulationDivergedError(
            f"simulation diverged at t = {t:.4f} s: tracking error {np.abs(e).max():.3g} m "
            f"exceeds max_error = {settings.max_error:g} m", time=t)


def _progress_bar(total: int, enabled: bool, label: str):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=f"simulate {label}", unit="step", leave=False)
