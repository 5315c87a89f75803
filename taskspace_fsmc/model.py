"""Task-space dynamics of an arm, computed by Pinocchio for one frame and a set of axes.

For the task X = selected world-frame coordinates of a frame's origin, at (q, qd):

    xdot = J qd,   xddot = J qdd + Jdot qd,   M qdd + h = u
    D_x = (J M^-1 J^T)^-1,   H_x = D_x (J M^-1 h - Jdot qd),   D_x xddot + H_x = D_x J M^-1 u

For a square, invertible J the last line is the paper's eq (13) with F = J^-T u, and
D_x = J^-T M J^-1. The general form also holds for redundant arms (more joints than axes).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from taskspace_fsmc.errors import FrameNotFoundError, InvalidParameterError, ShapeError

AXIS_INDEX = {"x": 0, "y": 1, "z": 2}
_WORLD = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def parse_axes(axes: str | Sequence[str]) -> tuple[str, ...]:
    """Normalise a task-axis selection: ``"xz"``, ``"x,z"`` or ``("x", "z")``."""
    if isinstance(axes, str):
        axes = [a for a in axes.replace(",", "").strip()]
    names = tuple(str(a).lower() for a in axes)
    bad = [a for a in names if a not in AXIS_INDEX]
    if bad or not names or len(set(names)) != len(names):
        raise InvalidParameterError(
            f"task axes {axes!r} are not allowed: give distinct names among x, y, z"
        )
    return tuple(sorted(names, key=AXIS_INDEX.__getitem__))


@dataclass(frozen=True)
class TaskSpaceTerms:
    """Everything the controller needs at one state, all in the world frame.

    Units: x (m), xdot (m/s), J (m/rad), Jdot_qd (m/s^2), M (kg m^2), h (N m),
    D_x (kg), H_x (N), Minv_JT (M^-1 J^T, rad/(m kg)).
    """

    x: np.ndarray
    xdot: np.ndarray
    J: np.ndarray
    Jdot_qd: np.ndarray
    M: np.ndarray
    h: np.ndarray
    D_x: np.ndarray
    H_x: np.ndarray
    Minv_JT: np.ndarray


class TaskSpaceModel:
    """A Pinocchio model seen through one end-effector frame and a selection of axes.

    Holds its own ``pinocchio.Data``, so one instance must not be shared between threads.
    """

    def __init__(self, model: pin.Model, frame: str, axes: Sequence[str] = ("x", "y", "z")):
        if not model.existFrame(frame):
            names = [f.name for f in model.frames]
            raise FrameNotFoundError(
                f"frame {frame!r} is not in model {model.name!r}; frames that exist: "
                + ", ".join(names)
            )
        self.model = model
        self.data = model.createData()
        self.frame = frame
        self.frame_id = model.getFrameId(frame)
        self.axes = parse_axes(axes)
        self.rows = np.array([AXIS_INDEX[a] for a in self.axes])
        if len(self.rows) > model.nv:
            raise InvalidParameterError(
                f"task has {len(self.rows)} axes {self.axes} but the arm has only "
                f"{model.nv} joints; choose at most {model.nv} axes"
            )

    @property
    def n_axes(self) -> int:
        return len(self.rows)

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    def check_state(self, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        """Raise :class:`ShapeError` unless q (and qd) have the model's sizes and are finite."""
        for name, value, size in (("q", q, self.nq), ("qd", qd, self.nv)):
            if value is None:
                continue
            arr = np.asarray(value)
            if arr.shape != (size,):
                raise ShapeError(f"{name} must have shape ({size},), got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise InvalidParameterError(f"{name} must be finite, got {arr}")

    # -- kinematics -------------------------------------------------------------------------
    def position(self, q: np.ndarray) -> np.ndarray:
        """Selected world coordinates of the frame origin (m)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.frame_id].translation[self.rows].copy()

    def kinematics(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x, xdot) of the frame in the world frame."""
        pin.forwardKinematics(self.model, self.data, q, qd)
        placement = pin.updateFramePlacement(self.model, self.data, self.frame_id)
        v = pin.getFrameVelocity(self.model, self.data, self.frame_id, _WORLD)
        return placement.translation[self.rows].copy(), v.linear[self.rows].copy()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Task Jacobian J = dx/dq (world-aligned, selected rows)."""
        J6 = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, _WORLD)
        return J6[:3][self.rows]

    def orientation(self, q: np.ndarray) -> np.ndarray:
        """Rotation matrix of the frame in the world."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.frame_id].rotation.copy()

    # -- dynamics ---------------------------------------------------------------------------
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        M = pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle only

    def evaluate(self, q: np.ndarray, qd: np.ndarray) -> TaskSpaceTerms:
        """All task-space terms at (q, qd)."""
        model, data, fid = self.model, self.data, self.frame_id
        # One pass with qdd = 0 gives frame velocity and Jdot qd (the classical acceleration).
        pin.forwardKinematics(model, data, q, qd, np.zeros(model.nv))
        placement = pin.updateFramePlacement(model, data, fid)
        x = placement.translation[self.rows].copy()
        xdot = pin.getFrameVelocity(model, data, fid, _WORLD).linear[self.rows].copy()
        Jdot_qd = pin.getFrameClassicalAcceleration(model, data, fid, _WORLD).linear[self.rows]
        pin.computeJointJacobians(model, data, q)
        J = pin.getFrameJacobian(model, data, fid, _WORLD)[:3][self.rows]
        M = self.mass_matrix(q)
        h = pin.nonLinearEffects(model, data, q, qd).copy()
        Minv_JT = np.linalg.solve(M, J.T)
        D_x = np.linalg.inv(J @ Minv_JT)
        D_x = 0.5 * (D_x + D_x.T)
        H_x = D_x @ (Minv_JT.T @ h - Jdot_qd)
        return TaskSpaceTerms(x, xdot, J, Jdot_qd.copy(), M, h, D_x, H_x, Minv_JT)

    def jacobian_time_derivative(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Jdot = dJ/dt along qd (world-aligned, selected rows)."""
        pin.computeJointJacobiansTimeVariation(self.model, self.data, q, qd)
        dJ = pin.getFrameJacobianTimeVariation(self.model, self.data, self.frame_id, _WORLD)
        return dJ[:3][self.rows].copy()

    def mass_matrix_time_derivative(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Mdot = C + C^T, with Pinocchio's Christoffel-consistent Coriolis matrix C."""
        C = pin.computeCoriolisMatrix(self.model, self.data, q, qd)
        return C + C.T

    def task_inertia_time_derivative(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """dD_x/dt = -D_x d(J M^-1 J^T)/dt D_x (kg/s)."""
        J = self.jacobian(q)
        M = self.mass_matrix(q)
        Jdot = self.jacobian_time_derivative(q, qd)
        Mdot = self.mass_matrix_time_derivative(q, qd)
        X = np.linalg.solve(M, J.T)  # M^-1 J^T
        D_x = np.linalg.inv(J @ X)
        # d/dt (J M^-1 J^T) = Jdot M^-1 J^T + J M^-1 Jdot^T - J M^-1 Mdot M^-1 J^T
        lam_inv_dot = Jdot @ X + X.T @ Jdot.T - X.T @ Mdot @ X
        dD = -D_x @ lam_inv_dot @ D_x
        return 0.5 * (dD + dD.T)

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Joint accelerations by Pinocchio's ABA."""
        return pin.aba(self.model, self.data, q, qd, tau).copy()

    def smallest_singular_value(self, J: np.ndarray) -> float:
        """sigma_min(J), used to detect the approach to a singularity."""
        return float(np.linalg.svd(J, compute_uv=False)[-1])
