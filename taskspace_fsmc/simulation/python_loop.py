"""The readable reference engine: the closed loop in Python, one control tick at a time.

The plant is the *true* model; the controller carries its own (estimated) model. Each control
tick the controller reads the joint state (encoders) and the true end-effector position and
velocity (the paper's task-space measurement), and its torque is held until the next tick.
The task-space disturbance reaches the plant through the true Jacobian: M qdd + h = tau - J^T T_dx,
with tau the command after the actuator saturation. Unless the settings ask for an ideal plant,
the URDF's limits act as :mod:`taskspace_fsmc.limits` documents: effort saturation, rigid
position stops after every integration step.
"""

from __future__ import annotations

import operator
import time
from functools import partial
from typing import Any

import numpy as np
import pinocchio as pin

from taskspace_fsmc.controllers.base import TaskSpaceController
from taskspace_fsmc.disturbances import Disturbance, NoDisturbance
from taskspace_fsmc.limits import JointLimits, apply_stops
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
    """The true arm plus the disturbance and friction: joint accelerations for a held torque.

    With ``limits`` (the plant's :class:`~taskspace_fsmc.limits.JointLimits`) the actuators
    saturate (:meth:`actuate`) and the joints stop at their position limits (:meth:`step`).
    """

    def __init__(self, model: TaskSpaceModel, disturbance: Disturbance,
                 effects: PlantEffects | None = None, limits: JointLimits | None = None):
        self.model = model
        self.disturbance = disturbance
        self.effects = effects if effects is not None and effects.has_friction else None
        self.limits = limits
        m = model.model
        # q + dq where every joint is a vector space (nq == nv: revolute or prismatic), the
        # same numbers as pin.integrate's without its call (operator.add: no Python frame)
        self._advance = operator.add if m.nq == m.nv else partial(pin.integrate, m)

    def actuate(self, u: np.ndarray) -> np.ndarray:
        """The torque that reaches the joints for the command u."""
        return u if self.limits is None else self.limits.saturate(u)

    def acceleration(self, t: float, q: np.ndarray, qd: np.ndarray, u: np.ndarray,
                     J: np.ndarray | None = None):
        """qdd under the held torque u; ``J``: the task Jacobian at q, if already known."""
        if J is None:
            J = self.model.jacobian(q)
        tau = u - np.dot(self.disturbance(t), J)  # u - J^T T_dx, no transpose formed
        if self.effects is not None:
            tau = tau + self.effects.friction_torque(qd)
        return self.model.forward_dynamics(q, qd, tau)

    def step(self, t, q, qd, u, h, integrator, J=None):
        """One integration step of length h under the joint torque u, then the stops.

        ``J``: the task Jacobian at q, if the caller has it (the first stage reuses it)."""
        q_next, qd_next = self._integrate(t, q, qd, u, h, integrator, J)
        if self.limits is not None:
            q_next, qd_next = apply_stops(self.model.model, self.model.data, self.limits,
                                          q_next, qd_next)
        return q_next, qd_next

    def _integrate(self, t, q, qd, u, h, integrator, J=None):
        advance = self._advance
        if integrator == "semi-implicit-euler":
            qd_next = qd + h * self.acceleration(t, q, qd, u, J)
            return advance(q, qd_next * h), qd_next
        # classic RK4 on (q, qd); positions advanced on the configuration manifold
        a1 = self.acceleration(t, q, qd, u, J)
        v2 = qd + 0.5 * h * a1
        q2 = advance(q, 0.5 * h * qd)
        a2 = self.acceleration(t + 0.5 * h, q2, v2, u)
        v3 = qd + 0.5 * h * a2
        q3 = advance(q, 0.5 * h * v2)
        a3 = self.acceleration(t + 0.5 * h, q3, v3, u)
        v4 = qd + h * a3
        q4 = advance(q, h * v3)
        a4 = self.acceleration(t + h, q4, v4, u)
        q_next = advance(q, h / 6.0 * (qd + 2 * v2 + 2 * v3 + v4))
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
    limits = JointLimits.from_model(plant_model.model)
    own_plant = plant is None
    if plant is None:
        plant = Plant(plant_model, disturbance, plant_effects,
                      None if settings.ideal_plant else limits)
    sensor = plant_effects.sensor() if plant_effects is not None else None
    controller.reset()
    N = settings.n_steps
    h = settings.dt_s / settings.substeps
    rec: dict[str, Any] = {k: np.empty((N + 1, n_axes)) for k in (
        "x", "xdot", "x_d", "xdot_d", "xddot_d", "e", "s", "F", "F_hat", "disturbance")}
    rec_q = np.empty((N + 1, plant_model.nq))
    rec_qd = np.empty((N + 1, plant_model.nv))
    rec_u = np.empty((N + 1, plant_model.nv))
    rec_tau = np.empty((N + 1, plant_model.nv))
    rec_null = np.empty((N + 1, plant_model.nv))
    rec_z = np.empty((N + 1, n_axes))
    sigma = np.empty(N + 1)
    # J M^-1 J^T of the controller's model per tick; its condition numbers in one batch
    lambda_inv = np.full((N + 1, n_axes, n_axes), np.nan)
    damping = np.empty(N + 1)
    t_axis = np.arange(N + 1) * settings.dt_s
    times = t_axis.tolist()  # Python floats: cheaper arithmetic in the per-step calls
    bar = _progress_bar(N, progress, controller.name)
    start = time.perf_counter()
    for k in range(N + 1):
        t = times[k]
        truth = plant_model.measure(q, qd)
        x = plant_model.task_coordinates(truth.position, truth.rotation)
        xdot = truth.velocity[plant_model.row_take]
        J = plant_model.jacobian(q)  # also the first integration stage's
        sigma[k] = s_min = plant_model.smallest_singular_value(J)
        if settings.min_singular_value is not None and s_min < settings.min_singular_value:
            raise singular_error(t, s_min, q, settings)
        ref = reference.sample(t)
        cmd = controller.compute(q, qd, truth if sensor is None else sensor(truth), ref,
                                 dt=settings.dt_s)
        check_step(t, q, qd, cmd.u, cmd.e, settings)
        tau = plant.actuate(cmd.u)
        rec_q[k], rec_qd[k], rec_u[k], rec_null[k] = q, qd, cmd.u, cmd.tau_null
        rec_tau[k] = tau
        rec_z[k] = cmd.windup_offset if cmd.windup_offset is not None else 0.0
        damping[k] = cmd.damping
        terms = controller.last_terms
        if terms is not None:
            lambda_inv[k] = terms.Lambda_inv
        rec["x"][k], rec["xdot"][k], rec["disturbance"][k] = x, xdot, disturbance(t)
        rec["x_d"][k], rec["xdot_d"][k], rec["xddot_d"][k] = ref.x, ref.xdot, ref.xddot
        rec["e"][k], rec["s"][k], rec["F"][k], rec["F_hat"][k] = cmd.e, cmd.s, cmd.F, cmd.F_hat
        if k == N:
            break
        for sub in range(settings.substeps):
            if own_plant:
                q, qd = plant.step(t + sub * h, q, qd, tau, h, settings.integrator,
                                   J if sub == 0 else None)
            else:
                q, qd = plant.step(t + sub * h, q, qd, tau, h, settings.integrator)
        if bar is not None and k % max(N // 100, 1) == 0:
            bar.update(max(N // 100, 1))
    if bar is not None:
        bar.close()
    return SimulationResult(
        t=t_axis, q=rec_q, qd=rec_qd, u=rec_u, sigma_min=sigma,
        lambda_condition=condition_numbers(lambda_inv),
        damping=damping, tau_null=rec_null, tau=rec_tau, windup_offset=rec_z,
        joint_limits=limits, torque_rate_limit=controller.torque_rate_limit,
        plant_effects=plant_effects.to_dict() if plant_effects is not None else {},
        controller=controller.name, gains=controller.gains.to_dict(), axes=plant_model.axes,
        settings=settings, reference=reference.describe(),
        disturbance_info=disturbance.describe(), wall_time_s=time.perf_counter() - start,
        **rec)


def condition_numbers(matrices: np.ndarray) -> np.ndarray:
    """cond() of each of a stack of square matrices, as TaskSpaceTerms.Lambda_inv_condition
    computes one: largest over smallest singular value, inf where singular, NaN where the
    matrix holds NaN (a tick without model terms)."""
    sv = np.full(matrices.shape[:2], np.nan)
    ok = np.isfinite(matrices).all(axis=(1, 2))
    if ok.any():
        sv[ok] = np.linalg.svd(matrices[ok], compute_uv=False)
    low = sv[:, -1]
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = sv[:, 0] / low
    cond[low == 0] = np.inf
    return cond


def _progress_bar(total: int, enabled: bool, label: str):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=f"simulate {label}", unit="step", leave=False)
