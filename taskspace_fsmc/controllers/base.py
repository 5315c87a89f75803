"""The task-space controller interface: a state and a reference in, a joint torque out."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from taskspace_fsmc.controllers.gains import PostureGains
from taskspace_fsmc.errors import (
    InvalidParameterError,
    NonFiniteError,
    NonFiniteResultError,
    ShapeError,
)

if TYPE_CHECKING:  # annotations only: importing the controllers needs no Pinocchio
    from taskspace_fsmc.model import TaskMeasurement, TaskSpaceModel, TaskSpaceTerms
    from taskspace_fsmc.references import ReferenceSample


@dataclass(frozen=True)
class ControlCommand:
    """One control step's output.

    Attributes:
        u: joint torque sent to the arm (N m), after the torque limit.
        F: task-space force command (N), after the force limit.
        s: sliding variable (m/s); zeros for controllers without one.
        e: tracking error x - x_d (m), from the measured end-effector.
        edot: its rate (m/s).
        F_hat: the model-based feed-forward F^ = D^ xddot_r + H^ (N).
        tau_null: the null-space part N^T tau_0 of u (N m); zeros for non-redundant tasks.
        sigma_min: sigma_min of the controller's J (m/rad).
        damping: mu^2 of the damped task-inertia inversion (0: exact inverse).
    """

    u: np.ndarray
    F: np.ndarray
    s: np.ndarray
    e: np.ndarray
    edot: np.ndarray
    F_hat: np.ndarray
    tau_null: np.ndarray
    sigma_min: float = 0.0
    damping: float = 0.0


class TaskSpaceController(ABC):
    """Base class: model terms from the (estimated) model, errors from the measured task state.

    Args:
        model: the controller's model of the arm (the estimated one, in the paper).
        gains: the controller's gains; their axis count must match the task's.
        torque_limit: optional per-joint |u| bound (N m); the command is clipped to it.
        force_limit: optional per-axis |F| bound (N), the force-bound memberships of eqs 39-40.
        posture: null-space posture gains for redundant arms (more joints than task axes);
            default :class:`PostureGains` (toward the configuration at the first step).
            Ignored when the task uses every joint.
    """

    #: registry name, used in results, the command line and reports (controllers.CONTROLLERS)
    name: ClassVar[str]
    #: the gains dataclass this controller takes
    gains_class: ClassVar[type]
    #: the control law of the compiled kernel that computes this controller exactly (a name of
    #: simulation.compiled.laws()), or None: the Python engine runs it. A subclass that changes
    #: the law must set it again (the kernel checks the class, not its parents).
    kernel_law: ClassVar[str | None] = None

    @classmethod
    def default_gains(cls, model: TaskSpaceModel, q0: np.ndarray, dt: float = 1e-3,
                      path=None, effort_limits=None) -> Any:
        """Gains that work on ``model`` around ``q0`` for a control period ``dt`` (s).

        ``path`` (configurations along the reference) and ``effort_limits`` (N m) let the
        defaults fit the whole motion and the arm's torque limits.

        See :mod:`taskspace_fsmc.controllers.defaults` for the scaling rules. A registered
        controller defines it (the command line builds its defaults); others may not.
        """
        raise NotImplementedError(f"{cls.__name__} defines no default gains; pass its gains")

    @classmethod
    def kernel_gains(cls, gains: Any) -> dict[str, Any]:
        """``gains`` as the compiled law reads them: field name -> value (the names of
        ``_kernel.GAIN_FIELDS``); fields left out are zero."""
        raise NotImplementedError(f"{cls.__name__} has no compiled law")

    def __init__(self, model: TaskSpaceModel, gains, *, torque_limit=None, force_limit=None,
                 posture: PostureGains | None = None):
        if gains.n_axes != model.n_axes:
            raise ShapeError(
                f"{type(gains).__name__} has {gains.n_axes} axes but the task {model.axes} "
                f"has {model.n_axes}")
        self.model = model
        self.gains = gains
        self.torque_limit = self._limit("torque_limit", torque_limit, model.nv)
        self.force_limit = self._limit("force_limit", force_limit, model.n_axes)
        self.posture = posture if posture is not None else PostureGains()
        if self.posture.posture is not None and self.posture.posture.shape != (model.nq,):
            raise ShapeError(f"posture must have shape ({model.nq},), got "
                             f"{self.posture.posture.shape}")
        self._q_posture = self.posture.posture
        self.last_terms: TaskSpaceTerms | None = None

    def reset(self) -> None:
        """Forget state from a previous run (the captured posture)."""
        self._q_posture = self.posture.posture
        self.last_terms = None

    @staticmethod
    def _limit(name: str, value, n: int) -> np.ndarray | None:
        if value is None:
            return None
        arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy() if np.ndim(
            value) == 0 else np.asarray(value, dtype=float)
        if arr.shape != (n,):
            raise ShapeError(f"{name} must be a scalar or have shape ({n},), got {arr.shape}")
        if np.any(~(arr > 0)):
            raise InvalidParameterError(f"{name} must be > 0 everywhere, got {arr}")
        return arr

    def compute(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        measurement: TaskMeasurement,
        ref: ReferenceSample,
    ) -> ControlCommand:
        """Joint torque for the joint state (q, qd), the measured end-effector and a reference.

        The model terms come from the controller's own (estimated) model at q; the error from
        the measurement, so kinematic errors of the model do not bias the tracking.

        Raises:
            NonFiniteError: q, qd, the measurement or the reference holds NaN or infinity.
            NonFiniteResultError: the torque came out non-finite (an overflow).
        """
        _check_finite_inputs(q, qd, measurement, ref)  # issue 16: no NaN in, no NaN out
        terms = self.model.evaluate(q, qd)
        self.last_terms = terms
        e, edot = self.model.error(measurement, ref)
        F, s, F_hat = self.task_force(terms, e, edot, ref)
        if self.force_limit is not None:
            F = np.clip(F, -self.force_limit, self.force_limit)
        u = terms.J.T @ F
        tau_null = np.zeros(self.model.nv)
        if self.model.is_redundant:
            tau_null = self.null_space_torque(terms, q, qd)
            u = u + tau_null
        if self.torque_limit is not None:
            u = np.clip(u, -self.torque_limit, self.torque_limit)
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(F))):
            raise NonFiniteResultError(
                f"{type(self).__name__} computed a non-finite command (u = {u}, F = {F}) from "
                f"finite inputs: the gains or the errors are too large for floating point")
        return ControlCommand(u=u, F=F, s=s, e=e, edot=edot, F_hat=F_hat, tau_null=tau_null,
                              sigma_min=terms.sigma_min, damping=terms.damping)

    def null_space_torque(self, terms: TaskSpaceTerms, q: np.ndarray, qd: np.ndarray):
        """N^T tau_0 with the dynamically consistent projector N = I - Jbar J.

        Jbar = M^-1 J^T D_x, so N^T = I - J^T Jbar^T = I - J^T D_x J M^-1; tau_0 is the
        posture PD M (-kp (q - q_posture) - kd qd). J M^-1 N^T = 0: it adds no task
        acceleration.
        """
        if self._q_posture is None:
            self._q_posture = np.array(q, dtype=float)
        p = self.posture
        tau0 = terms.M @ (-p.kp * (q - self._q_posture) - p.kd * qd)
        Jbar_T = terms.D_x @ terms.Minv_JT.T  # = D_x J M^-1
        return tau0 - terms.J.T @ (Jbar_T @ tau0)

    @abstractmethod
    def task_force(
        self, terms: TaskSpaceTerms, e: np.ndarray, edot: np.ndarray, ref: ReferenceSample
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(F, s, F_hat) from the model terms, the errors and the reference."""


def _check_finite_inputs(q, qd, measurement: TaskMeasurement, ref: ReferenceSample) -> None:
    """NonFiniteError naming the first input of compute() that holds NaN or infinity."""
    values = {"q": q, "qd": qd, "measurement.position": measurement.position,
              "measurement.rotation": measurement.rotation,
              "measurement.velocity": measurement.velocity, "reference x": ref.x,
              "reference xdot": ref.xdot, "reference xddot": ref.xddot}
    for name, value in values.items():
        if value is not None and not np.all(np.isfinite(value)):
            raise NonFiniteError(f"compute(): {name} must be finite, got "
                                 f"{np.asarray(value).tolist()}")
