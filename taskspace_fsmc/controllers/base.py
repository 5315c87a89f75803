"""The task-space controller interface: a state and a reference in, a joint torque out."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from taskspace_fsmc.errors import InvalidParameterError, ShapeError
from taskspace_fsmc.model import TaskSpaceModel, TaskSpaceTerms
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
    """

    u: np.ndarray
    F: np.ndarray
    s: np.ndarray
    e: np.ndarray
    edot: np.ndarray
    F_hat: np.ndarray


class TaskSpaceController(ABC):
    """Base class: model terms from the (estimated) model, errors from the measured task state.

    Args:
        model: the controller's model of the arm (the estimated one, in the paper).
        gains: the controller's gains; their axis count must match the task's.
        torque_limit: optional per-joint |u| bound (N m); the command is clipped to it.
        force_limit: optional per-axis |F| bound (N), the force-bound memberships of eqs 39-40.
    """

    #: short name used in results, the command line and reports
    name: str = "controller"

    def __init__(self, model: TaskSpaceModel, gains, *, torque_limit=None, force_limit=None):
        if gains.n_axes != model.n_axes:
            raise ShapeError(
                f"{type(gains).__name__} has {gains.n_axes} axes but the task {model.axes} "
                f"has {model.n_axes}")
        self.model = model
        self.gains = gains
        self.torque_limit = self._limit("torque_limit", torque_limit, model.nv)
        self.force_limit = self._limit("force_limit", force_limit, model.n_axes)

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
        x: np.ndarray,
        xdot: np.ndarray,
        ref: ReferenceSample,
    ) -> ControlCommand:
        """Joint torque for joint state (q, qd), measured task state (x, xdot) and reference."""
        terms = self.model.evaluate(q, qd)
        e = x - ref.x
        edot = xdot - ref.xdot
        F, s, F_hat = self.task_force(terms, e, edot, ref)
        if self.force_limit is not None:
            F = np.clip(F, -self.force_limit, self.force_limit)
        u = terms.J.T @ F
        if self.torque_limit is not None:
            u = np.clip(u, -self.torque_limit, self.torque_limit)
        return ControlCommand(u=u, F=F, s=s, e=e, edot=edot, F_hat=F_hat)

    @abstractmethod
    def task_force(
        self, terms: TaskSpaceTerms, e: np.ndarray, edot: np.ndarray, ref: ReferenceSample
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(F, s, F_hat) from the model terms, the errors and the reference."""
