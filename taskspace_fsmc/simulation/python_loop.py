"""The readable reference engine: the closed loop in Python, one control tick at a time.

The plant is the *true* model; the controller carries its own (estimated) model. Each control
tick the controller reads the joint state (encoders) and the true end-effector position and
velocity (the paper's task-space measurement), and its torque is held until the next tick.
The task-space disturbance reaches the plant through the true Jacobian: M qdd + h = u - J^T T_dx.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pinocchio as pin

from taskspace_fsmc.controllers.base import TaskSpaceController
from taskspace_fsmc.disturbances import Disturbance, NoDisturbance
from taskspace_fsmc.model import TaskSpaceModel
from taskspace_fsmc.references import Reference
from taskspace_fsmc.simulation.settings import (
    SimulationResult,
    SimulationSettings,
    check_step,
    singular_error,
)
from taskspace_fsmc.uncertainty import PlantEffects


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


def simulate_python(
    plant_model: TaskSpaceModel,
    controller: TaskSpaceController,
    reference: Reference,
    disturbance: Disturbance | None,
    *,
    q0: np.ndarray,
    qd0: np.ndarray | None,
    settings: SimulationSettings,
    plant_effects: PlantEffects | None,
    progress: bool = False,
    plant: Any = None,
) -> SimulationResult:
    """The loop of :func:`taskspace_fsmc.simulation.simulate` (inputs already checked).

    ``plant``: anything with :meth:`Plant.step`'s signature that integrates the arm (e.g. a
    :class:`~taskspace_fsmc.simulation.mujoco_plant.MujocoPlant`); None: our :class:`Plant`.
    """
    n_axes = plant_model.n_axes
    disturbance = disturbance or NoDisturbance(n_axes)
    q = np.array(q0, dtype=float)
    qd = np.zeros(plant_model.nv) if qd0 is None else np.array(qd0, dtype=float)
    plant = plant if plant is not None else Plant(plant_model, disturbance, plant_effects)
    sensor = plant_effects.sensor() if plant_effects is not None else None
    controller.reset()
    N = settings.n_steps
    h = settings.dt_s / settings.substeps
    rec: dict[str, Any] = {k: np.empty((N + 1, n_axes)) for k in (
        "x", "xdot", "x_d", "xdot_d", "xddot_d", "e", "s", "F", "F_hat", "disturbance")}
    rec_q = np.empty((N + 1, plant_model.nq))
    rec_qd = np.empty((N + 1, plant_model.nv))
    rec_u = np.empty((N + 1, plant_model.nv))
    rec_null = np.empty((N + 1, plant_model.nv))
    sigma = np.empty(N + 1)
    condition = np.empty(N + 1)
    damping = np.empty(N + 1)
    t_axis = np.arange(N + 1) * settings.dt_s
    bar = _progress_bar(N, progress, controller.name)
    start = time.perf_counter()
    for k in range(N + 1):
        t = t_axis[k]
        truth = plant_model.measure(q, qd)
        x = plant_model.task_coordinates(truth.position, truth.rotation)
        xdot = truth.velocity[plant_model.rows]
        sigma[k] = plant_model.smallest_singular_value(plant_model.jacobian(q))
        if settings.min_singular_value is not None and sigma[k] < settings.min_singular_value:
            raise singular_error(t, sigma[k], q, settings)
        ref = reference.sample(t)
        cmd = controller.compute(q, qd, truth if sensor is None else sensor(truth), ref)
        check_step(t, q, qd, cmd.u, cmd.e, settings)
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


def _progress_bar(total: int, enabled: bool, label: str):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=f"simulate {label}", unit="step", leave=False)
