"""Task-space dynamics of an arm, computed by Pinocchio for one frame and a selection of axes.

A task selects rows of the frame's 6-D world-aligned motion: x, y, z (position of the frame
origin) and rx, ry, rz (orientation). At (q, qd):

    xdot = J qd,   xddot = J qdd + Jdot qd,   M qdd + h = u
    D_x = (J M^-1 J^T)^-1,   H_x = D_x (J M^-1 h - Jdot qd),   D_x xddot + H_x = D_x J M^-1 u

For a square, invertible J the last line is the paper's eq (13) with F = J^-T u, and
D_x = J^-T M J^-1. The general form also holds for redundant arms (more joints than axes).

Orientation rows: the error is the SO(3) log map e_R = log3(R R_d^T) (world frame, rad) and its
rate is omega - omega_d; no Euler angles. A task may take any subset of the rotation rows
(``x,z,ry``, ``x,y,z,rz``): the error is the same rows of e_R (:func:`orientation_error`), the
rate the same rows of omega - omega_d. That rate is exact whenever the frame turns about one
fixed axis (a planar arm's ry: e_ry = theta - theta_d). In general the exact rate of e_R is
J_l^-1(e_R) (omega - R R_d^T omega_d) (J_l the left Jacobian of SO(3)), which is
omega - omega_d to first order in |e_R|: the rows a task leaves free may drift, and their part
of e_R then couples into the chosen rows by at most |e_R| |omega| / 2. The compiled kernel
uses the same definition (rows of log3(R R_d^T), rate rows of omega - omega_d).

Near a singularity J M^-1 J^T loses rank and D_x blows up. Below ``damping_threshold`` on
sigma_min(J) the inverse is damped: with Lambda^-1 = J M^-1 J^T,

    D_x = (Lambda^-2 + mu^2 I)^-1 Lambda^-1,
    mu^2 = damping * (1 - (sigma_min / threshold)^2) * (trace(Lambda^-1) / n)^2,

which is zero at the threshold and grows continuously as sigma_min -> 0, so the torque has
no jump when the threshold is crossed and D_x stays bounded (by 1 / (2 mu)).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from taskspace_fsmc.errors import (
    FrameNotFoundError,
    InvalidParameterError,
    NonFiniteResultError,
    ShapeError,
)
from taskspace_fsmc.small_linalg import (
    inverse_and_solve_spd,
    inverse_spd,
    mirror_upper,
    singular_values,
    smallest_singular_value,
    solve_spd,
)
from taskspace_fsmc.validation import all_finite

AXIS_INDEX = {"x": 0, "y": 1, "z": 2, "rx": 3, "ry": 4, "rz": 5}
TASK_AXES = {"position": ("x", "y", "z"), "pose": ("x", "y", "z", "rx", "ry", "rz")}
_WORLD = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def frame_jacobian(model: pin.Model, data: pin.Data, q: np.ndarray, frame_id: int) -> np.ndarray:
    """The frame's 6 x nv world-aligned Jacobian (Pinocchio returns a 1-joint arm's as (6,))."""
    return pin.computeFrameJacobian(model, data, q, frame_id, _WORLD).reshape(6, model.nv)


def orientation_error(rotation: np.ndarray, desired: np.ndarray, rows=(0, 1, 2)) -> np.ndarray:
    """The ``rows`` (0: rx, 1: ry, 2: rz) of e_R = log3(R R_d^T) (world frame, rad)."""
    return pin.log3(np.asarray(rotation) @ np.asarray(desired).T)[np.asarray(rows, dtype=int)]


def parse_axes(axes: str | Sequence[str]) -> tuple[str, ...]:
    """Normalise a task-axis selection.

    Accepts a task name (``"position"``, ``"pose"``), letters (``"xz"``), comma-separated
    names (``"x,z,ry"``) or a sequence (``("x", "z")``). Returns names in x, y, z, rx, ry, rz
    order.
    """
    if isinstance(axes, str):
        text = axes.strip().lower()
        if text in TASK_AXES:
            names: tuple[str, ...] = TASK_AXES[text]
        elif text in AXIS_INDEX:
            names = (text,)
        elif "," in text:
            names = tuple(a.strip() for a in text.split(",") if a.strip())
        else:
            names = tuple(text)
    else:
        names = tuple(str(a).lower() for a in axes)
    bad = [a for a in names if a not in AXIS_INDEX]
    if bad or not names or len(set(names)) != len(names):
        raise InvalidParameterError(
            f"task axes {axes!r} are not allowed: give distinct names among "
            f"{', '.join(AXIS_INDEX)} or a task name ({', '.join(TASK_AXES)})"
        )
    return tuple(sorted(names, key=AXIS_INDEX.__getitem__))


@dataclass(slots=True)  # per tick: a frozen dataclass's __init__ costs 4x
class TaskMeasurement:
    """The frame's pose and spatial velocity in the world (what a task-space sensor reports).

    Attributes:
        position: origin (m), shape (3,).
        rotation: orientation matrix, (3, 3).
        velocity: [linear (m/s), angular (rad/s)], world-aligned, (6,).
    """

    position: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray


@dataclass(slots=True)  # per tick: a frozen dataclass's __init__ costs 4x
class TaskSpaceTerms:
    """Everything the controller needs at one state, all world-aligned, selected rows.

    Units (translational / rotational rows): x (m / rad, rotation vector of R), xdot
    (m/s / rad/s), J (m/rad / -), Jdot_qd, M (kg m^2), h (N m), D_x (kg / kg m^2),
    H_x (N / N m). ``damping`` is the mu^2 used in the inversion (0: exact inverse);
    ``sigma_min`` is sigma_min(J).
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
    rotation: np.ndarray
    sigma_min: float
    damping: float
    #: the frame's pose and velocity in this model at (q, qd): what a sensor on an arm
    #: equal to the model would report
    measurement: TaskMeasurement
    #: J M^-1 J^T (1/kg), the matrix D_x inverts
    Lambda_inv: np.ndarray

    @property
    def Lambda_inv_condition(self) -> float:
        """Condition number of J M^-1 J^T."""
        # np.linalg.cond's own ratio of singular values, without its wrapper's checks
        sv = singular_values(self.Lambda_inv)
        low = float(sv[-1])
        if low > 0:
            return float(sv[0]) / low
        return math.nan if math.isnan(low) else math.inf  # as np.linalg.cond: singular is inf


class TaskSpaceModel:
    """A Pinocchio model seen through one end-effector frame and a selection of axes.

    Args:
        model: the Pinocchio model.
        frame: end-effector frame name.
        axes: task axes (see :func:`parse_axes`); default the 3-D position.
        damping_threshold: sigma_min(J) below which D_x is computed with damping (m/rad);
            0 disables damping.
        damping: the relative damping reached at sigma_min = 0 (dimensionless, > 0).

    Holds its own ``pinocchio.Data``, so one instance must not be shared between threads.
    """

    def __init__(
        self,
        model: pin.Model,
        frame: str,
        axes: str | Sequence[str] = "position",
        *,
        damping_threshold: float = 0.02,
        damping: float = 1e-2,
    ):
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
        if model.frames[self.frame_id].parentJoint == 0:  # issue 16: J would be zero
            moving = [f.name for f in model.frames if f.parentJoint != 0]
            raise InvalidParameterError(
                f"frame {frame!r} is fixed to the world: no joint moves it, so it cannot "
                f"track anything; choose a frame below a moving joint: "
                f"{', '.join(moving[-8:])}")
        self.axes = parse_axes(axes)
        self.rows = np.array([AXIS_INDEX[a] for a in self.axes])
        self.rot_rows = np.array([i for i, r in enumerate(self.rows) if r >= 3], dtype=int)
        self.lin_rows = np.array([i for i, r in enumerate(self.rows) if r < 3], dtype=int)
        #: the rows as a slice where they are evenly spaced (x,y,z; x,z; ...): a view, which
        #: costs a tenth of fancy indexing in the per-tick code
        self.row_take: slice | np.ndarray = _as_slice(self.rows)
        if len(self.rows) > model.nv:
            raise InvalidParameterError(
                f"task has {len(self.rows)} axes {self.axes} but the arm has only "
                f"{model.nv} joints; choose at most {model.nv} axes"
            )
        if not (damping_threshold >= 0 and np.isfinite(damping_threshold)):
            raise InvalidParameterError(f"damping_threshold must be >= 0, got {damping_threshold}")
        if not (damping > 0 and np.isfinite(damping)):
            raise InvalidParameterError(f"damping must be > 0, got {damping}")
        self.damping_threshold = float(damping_threshold)
        self.damping = float(damping)

    @property
    def n_axes(self) -> int:
        return len(self.rows)

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def has_orientation(self) -> bool:
        return len(self.rot_rows) > 0

    @property
    def is_redundant(self) -> bool:
        return self.nv > self.n_axes

    @property
    def joint_names(self) -> list[str]:
        """One name per velocity coordinate (the order of qd and of joint torques); a joint
        with several (a spherical one) gets name[0], name[1], ..."""
        names = []
        for j in range(1, self.model.njoints):
            name, nv = self.model.names[j], self.model.joints[j].nv
            names += [name] if nv == 1 else [f"{name}[{k}]" for k in range(nv)]
        return names

    def with_model(self, model: pin.Model) -> TaskSpaceModel:
        """The same task (frame, axes, damping) on another model, e.g. an estimated one."""
        return TaskSpaceModel(model, self.frame, self.axes,
                              damping_threshold=self.damping_threshold, damping=self.damping)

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
    def task_coordinates(self, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """Selected entries of [position, log3(rotation)]: the task's x, for records and plots."""
        if not self.has_orientation:
            return position[self.row_take].copy()
        return np.concatenate([position, pin.log3(rotation)])[self.rows]

    def position(self, q: np.ndarray) -> np.ndarray:
        """Task coordinates x(q) (m for position rows, rad rotation vector for rotation rows)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        oMf = self.data.oMf[self.frame_id]
        return self.task_coordinates(oMf.translation, oMf.rotation)

    def measure(self, q: np.ndarray, qd: np.ndarray) -> TaskMeasurement:
        """The frame's world pose and spatial velocity: the plant's task-space sensor."""
        pin.forwardKinematics(self.model, self.data, q, qd)
        oMf = pin.updateFramePlacement(self.model, self.data, self.frame_id)
        v = pin.getFrameVelocity(self.model, self.data, self.frame_id, _WORLD)
        return TaskMeasurement(oMf.translation.copy(), oMf.rotation.copy(), v.vector.copy())

    def kinematics(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x, xdot) in task coordinates."""
        m = self.measure(q, qd)
        return self.task_coordinates(m.position, m.rotation), m.velocity[self.rows]

    def error(self, measurement: TaskMeasurement, ref) -> tuple[np.ndarray, np.ndarray]:
        """Tracking error e and its rate from a measurement and a reference sample.

        Position rows: x - x_d. Orientation rows: log3(R R_d^T), rate omega - omega_d; they
        need ``ref.rotation`` (a :class:`~taskspace_fsmc.references.PoseReference` gives it).
        """
        take = self.row_take
        if not self.has_orientation:
            return (measurement.position[take] - ref.x,
                    measurement.velocity[take] - ref.xdot)
        e = np.empty(self.n_axes)
        lin_idx = self.rows[self.lin_rows]
        e[self.lin_rows] = measurement.position[lin_idx] - ref.x[self.lin_rows]
        if self.has_orientation:
            if ref.rotation is None:
                raise InvalidParameterError(
                    f"task axes {self.axes} include orientation, so the reference must give a "
                    "rotation (use PoseReference)")
            e[self.rot_rows] = orientation_error(measurement.rotation, ref.rotation,
                                                 self.rows[self.rot_rows] - 3)
        edot = measurement.velocity[take] - ref.xdot
        return e, edot

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Task Jacobian J (world-aligned, selected rows of the 6-D frame Jacobian)."""
        # row_take: a slice (a view) where the rows are evenly spaced; the 6 x nv Jacobian is
        # a new array per call, so the view is not overwritten by the next call
        return frame_jacobian(self.model, self.data, q, self.frame_id)[self.row_take]

    def orientation(self, q: np.ndarray) -> np.ndarray:
        """Rotation matrix of the frame in the world."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.frame_id].rotation.copy()

    # -- dynamics ---------------------------------------------------------------------------
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        return mirror_upper(pin.crba(self.model, self.data, q).copy())

    def task_inertia(self, J: np.ndarray, Minv_JT: np.ndarray) -> tuple[np.ndarray, float, float]:
        """(D_x, mu^2, sigma_min(J)): the exact inverse of J M^-1 J^T, damped near singularity."""
        lam_inv = J @ Minv_JT
        sigma = smallest_singular_value(J)
        if sigma >= self.damping_threshold:  # Cholesky reads one triangle: no symmetrising
            return inverse_spd(lam_inv), 0.0, sigma
        D, mu2 = self._damped_inverse(lam_inv, sigma)
        return D, mu2, sigma

    def _damped_inverse(self, lam_inv: np.ndarray, sigma: float) -> tuple[np.ndarray, float]:
        """(D_x, mu^2) below the damping threshold: (L^2 + mu^2 I)^-1 L, L = J M^-1 J^T."""
        lam_inv = 0.5 * (lam_inv + lam_inv.T)
        ratio = sigma / self.damping_threshold
        scale = np.trace(lam_inv) / len(lam_inv)
        mu2 = self.damping * (1.0 - ratio * ratio) * scale * scale
        D = np.linalg.solve(lam_inv @ lam_inv + mu2 * np.eye(len(lam_inv)), lam_inv)
        return 0.5 * (D + D.T), float(mu2)

    def evaluate(self, q: np.ndarray, qd: np.ndarray, check: bool = True) -> TaskSpaceTerms:
        """All task-space terms at (q, qd).

        ``check=False`` skips the finite check of the terms, for a caller that checks what it
        computes from them (a controller checks its command, then names the culprit with
        :meth:`check_terms`).

        Raises:
            NonFiniteResultError: a term is not finite (checked), or M or J M^-1 J^T is
                singular.
        """
        model, data, fid = self.model, self.data, self.frame_id
        # One pass: M (upper triangle), h, the joint Jacobians, and the frame's velocity and
        # classical acceleration with qdd = 0, whose value is Jdot qd.
        pin.computeAllTerms(model, data, q, qd)
        placement = pin.updateFramePlacement(model, data, fid)
        rotation = placement.rotation.copy()
        velocity = pin.getFrameVelocity(model, data, fid, _WORLD).vector.copy()
        measurement = TaskMeasurement(placement.translation.copy(), rotation, velocity)
        take = self.row_take
        # task_coordinates, inline for a position task: a view of the measurement's own copy
        x = (measurement.position[take] if not self.has_orientation
             else self.task_coordinates(measurement.position, rotation))
        xdot = velocity[take]  # views of arrays made for this call
        Jdot_qd = pin.getFrameClassicalAcceleration(model, data, fid, _WORLD).vector[take].copy()
        # reshaped: eigenpy returns a 6 x 1 Jacobian (a 1-DOF arm) as a vector
        J = pin.getFrameJacobian(model, data, fid, _WORLD).reshape(6, model.nv)[take]
        M = mirror_upper(data.M.copy())
        h = data.nle.copy()
        try:
            Minv_JT = solve_spd(M, J.T)
            # ndarray.dot, not @: per call on these small arrays about 60 % of matmul's
            # instructions (its generalized-ufunc dispatch), and h.dot(X) needs no X.T
            b = h.dot(Minv_JT) - Jdot_qd  # (M^-1 J^T)^T h - Jdot qd; H_x = D_x b
            sigma = smallest_singular_value(J)
            Lambda_inv = J.dot(Minv_JT)
            if sigma >= self.damping_threshold:  # task_inertia's exact inverse, and H_x with it
                D_x, H_x = inverse_and_solve_spd(Lambda_inv, b)
                mu2 = 0.0
            else:
                D_x, mu2 = self._damped_inverse(Lambda_inv, sigma)
                H_x = D_x.dot(b)
        except np.linalg.LinAlgError as exc:
            raise NonFiniteResultError(
                f"the task-space terms at q = {np.round(q, 4).tolist()} cannot be computed: "
                f"{exc} (the joint-space inertia M or J M^-1 J^T is singular or not "
                f"finite)") from None
        terms = TaskSpaceTerms(x, xdot, J, Jdot_qd, M, h, D_x, H_x, Minv_JT, rotation, sigma,
                               mu2, measurement, Lambda_inv)
        if check:
            self.check_terms(q, qd, terms)
        return terms

    @staticmethod
    def check_terms(q: np.ndarray, qd: np.ndarray, terms: TaskSpaceTerms) -> None:
        """NonFiniteResultError naming the first term of ``terms`` that is not finite."""
        _check_finite_terms(q, qd, x=terms.x, xdot=terms.xdot, Jdot_qd=terms.Jdot_qd,
                            M=terms.M, h=terms.h, D_x=terms.D_x, H_x=terms.H_x)

    def jacobian_time_derivative(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Jdot = dJ/dt along qd (world-aligned, selected rows)."""
        pin.computeJointJacobiansTimeVariation(self.model, self.data, q, qd)
        dJ = pin.getFrameJacobianTimeVariation(self.model, self.data, self.frame_id, _WORLD)
        return np.reshape(dJ, (6, self.nv))[self.rows].copy()

    def mass_matrix_time_derivative(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Mdot = C + C^T, with Pinocchio's Christoffel-consistent Coriolis matrix C."""
        C = pin.computeCoriolisMatrix(self.model, self.data, q, qd)
        return C + C.T

    def task_inertia_time_derivative(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """dD_x/dt = -D_x d(J M^-1 J^T)/dt D_x (kg/s), with the (damped) D_x of :meth:`evaluate`.

        Exact where no damping acts; under damping it is the same product with the damped
        D_x, which keeps it bounded near a singularity.
        """
        J = self.jacobian(q)
        M = self.mass_matrix(q)
        Jdot = self.jacobian_time_derivative(q, qd)
        Mdot = self.mass_matrix_time_derivative(q, qd)
        X = np.linalg.solve(M, J.T)  # M^-1 J^T
        D_x, _, _ = self.task_inertia(J, X)
        # d/dt (J M^-1 J^T) = Jdot M^-1 J^T + J M^-1 Jdot^T - J M^-1 Mdot M^-1 J^T
        lam_inv_dot = Jdot @ X + X.T @ Jdot.T - X.T @ Mdot @ X
        dD = -D_x @ lam_inv_dot @ D_x
        return 0.5 * (dD + dD.T)

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Joint accelerations by Pinocchio's ABA (a new array: the binding copies data.ddq)."""
        return pin.aba(self.model, self.data, q, qd, tau)

    def smallest_singular_value(self, J: np.ndarray) -> float:
        """sigma_min(J), used to detect the approach to a singularity."""
        return smallest_singular_value(J)


def _as_slice(rows: np.ndarray) -> slice | np.ndarray:
    """``rows`` as the slice that takes the same entries, if they are evenly spaced."""
    if len(rows) == 1:
        return slice(int(rows[0]), int(rows[0]) + 1)
    step = int(rows[1] - rows[0])
    if step > 0 and np.array_equal(rows, np.arange(rows[0], rows[-1] + 1, step)):
        return slice(int(rows[0]), int(rows[-1]) + 1, step)
    return rows


def _check_finite_terms(q: np.ndarray, qd: np.ndarray, **terms: np.ndarray) -> None:
    """Issue 16: finite inputs that overflow (|qd| ~ 1e200) give a named error, not NaN."""
    if all_finite(*terms.values()):
        return
    bad = [name for name, value in terms.items() if not np.all(np.isfinite(value))]
    if bad:
        raise NonFiniteResultError(
            f"the task-space terms {', '.join(bad)} are not finite at q = "
            f"{np.round(q, 4).tolist()}, qd = {np.asarray(qd).tolist()}: the state is too "
            f"large for floating point (|qd|^2 overflows); use physical velocities")


def check_inertia(model: pin.Model, source: str) -> None:
    """Raise UrdfError unless the joint-space inertia is finite and positive definite.

    Checked at a generic configuration (neutral plus a fixed, irregular velocity step),
    where only a model that cannot move some joint at all is singular: a joint with no mass
    or inertia anywhere below it, whose acceleration no torque determines.
    """
    from taskspace_fsmc.errors import UrdfError

    data = model.createData()
    step = 0.37 + 0.113 * np.arange(model.nv)
    q = pin.integrate(model, pin.neutral(model), step)
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    if not np.all(np.isfinite(M)):
        raise UrdfError(f"URDF {source}: the joint-space inertia is not finite (masses or "
                        "inertias too large); every link's mass and inertia must be physical")
    diag = np.diag(M)
    scale = max(float(np.max(np.abs(diag))), 1e-300)
    dead = [j for j in range(1, model.njoints)
            if model.joints[j].nv and np.all(
                diag[model.joints[j].idx_v:model.joints[j].idx_v + model.joints[j].nv]
                <= 1e-12 * scale)]
    if dead or float(np.linalg.eigvalsh(M)[0]) <= 1e-14 * scale:
        names = ", ".join(repr(model.names[j]) for j in dead) or "some joint"
        raise UrdfError(f"URDF {source}: the joint-space inertia is singular: {names} moves "
                        "no mass (every link it carries has zero mass and inertia); give the "
                        "links it moves a mass > 0")
