"""The task-space controller interface: a state and a reference in, a joint torque out."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, NoReturn

import numpy as np

from taskspace_fsmc.controllers.gains import PostureGains
from taskspace_fsmc.errors import (
    NonFiniteError,
    NonFiniteResultError,
    ShapeError,
)
from taskspace_fsmc.validation import all_finite, flag, limit_vector

if TYPE_CHECKING:  # annotations only: importing the controllers needs no Pinocchio
    from taskspace_fsmc.model import TaskMeasurement, TaskSpaceModel, TaskSpaceTerms
    from taskspace_fsmc.references import ReferenceSample


@dataclass(slots=True)  # per tick: a frozen dataclass's __init__ costs 4x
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
        clipped: the torque or torque-rate limit changed the command this tick.
        windup_offset: the error offset z of the saturation-aware switching (m / rad).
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
    clipped: bool = False
    windup_offset: np.ndarray | None = None


class TaskSpaceController(ABC):
    """Base class: model terms from the (estimated) model, errors from the measured task state.

    Args:
        model: the controller's model of the arm (the estimated one, in the paper).
        gains: the controller's gains; their axis count must match the task's.
        torque_limit: optional per-joint |u| bound (N m); the command is clipped to it.
        force_limit: optional per-axis |F| bound (N), the force-bound memberships of eqs 39-40.
        posture: null-space task for redundant arms (more joints than task axes): posture
            hold with gravity compensation and joint-limit avoidance; default
            :class:`PostureGains` (toward the configuration at the first step). Ignored when
            the task uses every joint.
        torque_rate_limit: optional per-joint |du/dt| bound (N m/s), as real drives have
            (Franka: 1000 N m/s): each tick the command moves at most torque_rate_limit * dt
            from the previous one (the first tick is free). Applied after torque_limit.
        anti_windup: saturation-aware switching (default True). While the torque or
            torque-rate limit clips the command, the error growth it causes is moved into an
            offset z (z_k = z_(k-1) + e_k - e_(k-1) after a clipped tick), and the control law
            sees e - z; once the command is free again, z bleeds back at the sliding surface's
            rate (z_k = z_(k-1) / (1 + r dt), r = lam, or kd / 2 for the PD). The sliding
            variable then does not wind up while the arm cannot follow, and the arm returns
            to the reference at the surface's pace instead of with a torque burst. Without
            clipping z stays exactly 0 and the law is the unmodified one.

    Stateful across ticks (the previous command, the offset z, the captured posture):
    :meth:`reset` starts a new run.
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

    @classmethod
    def windup_rate(cls, gains: Any) -> np.ndarray:
        """Per axis, the rate (1/s) at which the anti-windup offset bleeds back: the gains'
        lam (the sliding surface's rate), else 20 1/s."""
        lam = getattr(gains, "lam", None)
        return np.asarray(lam if lam is not None else 20.0, dtype=float)

    def __init__(self, model: TaskSpaceModel, gains, *, torque_limit=None, force_limit=None,
                 posture: PostureGains | None = None, torque_rate_limit=None,
                 anti_windup: bool = True):
        if gains.n_axes != model.n_axes:
            raise ShapeError(
                f"{type(gains).__name__} has {gains.n_axes} axes but the task {model.axes} "
                f"has {model.n_axes}")
        self.model = model
        self.gains = gains
        self.torque_limit = limit_vector("torque_limit", torque_limit, model.nv)
        self.force_limit = limit_vector("force_limit", force_limit, model.n_axes)
        self.posture = posture if posture is not None else PostureGains()
        if self.posture.posture is not None and self.posture.posture.shape != (model.nq,):
            raise ShapeError(f"posture must have shape ({model.nq},), got "
                             f"{self.posture.posture.shape}")
        self.torque_rate_limit = limit_vector("torque_rate_limit", torque_rate_limit, model.nv)
        self.anti_windup = flag("anti_windup", anti_windup)
        from taskspace_fsmc.limits import JointLimits  # Pinocchio: not at import (--help)

        self.limits = JointLimits.from_model(model.model)
        self._zone = self.limits.zone(self.posture.limit_zone)
        self._rate = np.broadcast_to(self.windup_rate(gains), (model.n_axes,)).astype(float)
        self._decay_dt: float | None = None
        self._decay = np.ones(model.n_axes)
        self.reset()

    def reset(self) -> None:
        """Forget state from a previous run (posture, previous command, windup offset)."""
        self._q_posture = self.posture.posture
        self.last_terms: TaskSpaceTerms | None = None
        self._u_prev: np.ndarray | None = None
        self._e_prev: np.ndarray | None = None
        self._clipped = False
        self._z = np.zeros(self.model.n_axes)
        self._z_is_zero = True

    def compute(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        measurement: TaskMeasurement | None,
        ref: ReferenceSample,
        dt: float | None = None,
    ) -> ControlCommand:
        """Joint torque for the joint state (q, qd), the measured end-effector and a reference.

        The model terms come from the controller's own (estimated) model at q; the error from
        the measurement, so kinematic errors of the model do not bias the tracking. None
        measures the end effector with the controller's model (from the same kinematics pass
        as its terms). ``dt`` is the control period (s), which the torque-rate limit and the
        anti-windup decay need (simulate passes it); without it neither acts.

        Raises:
            NonFiniteError: q, qd, the measurement or the reference holds NaN or infinity.
            NonFiniteResultError: the torque came out non-finite (an overflow).
        """
        # Issue 16, no NaN in and no NaN out, checked on the command alone: every input and
        # term reaches it, so a non-finite one makes it non-finite, and only then are they
        # searched for the culprit to name (a tick pays one check, not three).
        terms = self.model.evaluate(q, qd, check=False)
        self.last_terms = terms
        if measurement is None:
            measurement = terms.measurement
        e, edot = self.model.error(measurement, ref)
        if self.anti_windup:
            if self._clipped and self._e_prev is not None:
                self._z = self._z + (e - self._e_prev)
                self._z_is_zero = False
            elif dt is not None and not self._z_is_zero:  # a zero offset decays to zero
                if dt != self._decay_dt:  # the per-period decay, computed once per period
                    self._decay_dt, self._decay = dt, 1.0 / (1.0 + self._rate * dt)
                self._z = self._z * self._decay
        self._e_prev = e
        # until the first clipped tick z is exactly zero, and e - z is e: two calls saved
        F, s, F_hat = self.task_force(terms, e if self._z_is_zero else e - self._z, edot, ref)
        if self.force_limit is not None:  # ndarray.clip: a third of np.clip's call cost
            F = F.clip(-self.force_limit, self.force_limit)
        u = F.dot(terms.J)  # J^T F; ndarray.dot per tick (model.evaluate says why)
        if self.model.is_redundant:
            tau_null = self.null_space_torque(terms, q, qd)
            u = u + tau_null
        else:
            tau_null = np.zeros(self.model.nv)
        command = u
        if self.torque_limit is not None:
            u = u.clip(-self.torque_limit, self.torque_limit)
        if not all_finite(u, F):
            self._diagnose(q, qd, measurement, ref, terms, u, F)
        if self.torque_rate_limit is not None and self._u_prev is not None and dt is not None:
            step = self.torque_rate_limit * dt
            u = u.clip(self._u_prev - step, self._u_prev + step)
        self._clipped = u is not command and bool((u != command).any())
        self._u_prev = u
        return ControlCommand(u=u, F=F, s=s, e=e, edot=edot, F_hat=F_hat, tau_null=tau_null,
                              sigma_min=terms.sigma_min, damping=terms.damping,
                              clipped=self._clipped, windup_offset=self._z.copy())

    def _diagnose(self, q, qd, measurement: TaskMeasurement, ref: ReferenceSample,
                  terms: TaskSpaceTerms, u: np.ndarray, F: np.ndarray) -> NoReturn:
        """The named error for a command that is not finite: the input, then the model
        term, that is not finite; else the command itself."""
        _check_finite_inputs(q, qd, measurement, ref)
        self.model.check_terms(q, qd, terms)
        raise NonFiniteResultError(
            f"{type(self).__name__} computed a non-finite command (u = {u}, F = {F}) from "
            f"finite inputs: the gains or the errors are too large for floating point")

    def null_space_torque(self, terms: TaskSpaceTerms, q: np.ndarray, qd: np.ndarray):
        """N^T tau_0 with the dynamically consistent projector N = I - Jbar J.

        Jbar = M^-1 J^T D_x, so N^T = I - J^T Jbar^T = I - J^T D_x J M^-1; tau_0 is the
        posture PD plus the joint-limit avoidance at the acceleration level, times M, plus h
        (PostureGains): M (-kp (q - q_posture) - kd qd + a_limits) + h. J M^-1 N^T = 0: it
        adds no task acceleration. With h in tau_0 the whole torque J^T F + N^T tau_0
        carries h exactly once (J^T F holds the task's part J^T D_x J M^-1 h through H_x).
        """
        if self._q_posture is None:
            self._q_posture = np.array(q, dtype=float)
        p = self.posture
        acc = -p.kp * self.posture_error(q) - p.kd * qd
        if p.limit_gain > 0:
            near = self._limit_terms(q, qd)
            if near is not None:
                acc = acc + near
        tau0 = terms.M.dot(acc)
        if p.compensate:
            tau0 = tau0 + terms.h
        # Jbar^T tau0 = D_x (J M^-1 tau0): products with vectors only, no matrix product;
        # v.dot(A) is A^T v without forming the transpose
        task_part = terms.D_x.dot(tau0.dot(terms.Minv_JT))  # D_x J M^-1 tau0
        return tau0 - task_part.dot(terms.J)

    def posture_error(self, q: np.ndarray) -> np.ndarray:
        """q - q_posture as a velocity-sized vector: Pinocchio's configuration difference,
        so a continuous joint's (cos, sin) pair gives its angle difference (nq > nv)."""
        if self.model.nq == self.model.nv:
            return q - self._q_posture
        import pinocchio as pin

        return pin.difference(self.model.model, self._q_posture, q)

    def limit_acceleration(self, q: np.ndarray, qd: np.ndarray | None = None) -> np.ndarray:
        """a_limits of :class:`PostureGains`: away from every limit nearer than its zone.

        Inside the zone, a joint moving toward the limit also gets the braking qd^2 / (2 d)
        that would stop it there (d floored at rho / 20 like the repulsion).
        """
        near = self._limit_terms(q, qd)
        return np.zeros(self.model.nv) if near is None else near

    def _limit_terms(self, q: np.ndarray, qd: np.ndarray | None) -> np.ndarray | None:
        """:meth:`limit_acceleration`, or None when no joint is inside its zone (a tick far
        from every limit then adds nothing)."""
        g = self.posture.limit_gain
        a: list[float] | None = None
        # on Python floats: numpy's per-element indexing would cost more than the arithmetic
        qs, zone = q.tolist(), self._zone.tolist()
        qds = qd.tolist() if qd is not None else None
        for v, i, lo, hi in self.limits.stops:
            rho = zone[v]
            d = qs[i] - lo
            if d < rho:
                a = a or [0.0] * self.model.nv
                dd = max(d, 0.05 * rho)
                a[v] += g * rho * (1.0 / dd - 1.0 / rho)
                if qds is not None and qds[v] < 0:
                    a[v] += qds[v] * qds[v] / (2.0 * dd)
            d = hi - qs[i]
            if d < rho:
                a = a or [0.0] * self.model.nv
                dd = max(d, 0.05 * rho)
                a[v] -= g * rho * (1.0 / dd - 1.0 / rho)
                if qds is not None and qds[v] > 0:
                    a[v] -= qds[v] * qds[v] / (2.0 * dd)
        return None if a is None else np.array(a)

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
    if all_finite(*values.values()):
        return
    for name, value in values.items():
        if value is not None and not np.all(np.isfinite(value)):
            raise NonFiniteError(f"compute(): {name} must be finite, got "
                                 f"{np.asarray(value).tolist()}")
