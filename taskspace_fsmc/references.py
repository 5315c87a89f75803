"""Desired task-space trajectories x_d(t) with their first two derivatives."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from taskspace_fsmc.errors import InvalidParameterError, ShapeError


@dataclass(frozen=True)
class ReferenceSample:
    """x_d, its velocity and acceleration at one time, in task coordinates.

    Position rows in m, m/s, m/s^2; orientation rows in rad (rotation vector of ``rotation``),
    rad/s (omega_d) and rad/s^2. ``rotation`` is the desired orientation R_d, needed by tasks
    with orientation rows (their error is log3(R R_d^T)).
    """

    x: np.ndarray
    xdot: np.ndarray
    xddot: np.ndarray
    rotation: np.ndarray | None = None


class Reference(ABC):
    """A desired trajectory in the task space."""

    #: number of task axes
    dim: int

    @abstractmethod
    def sample(self, t: float) -> ReferenceSample:
        """x_d, xdot_d, xddot_d at time t (s)."""

    def describe(self) -> dict:
        """Settings for reports and metrics.json."""
        return {"type": type(self).__name__}

    def sample_grid(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x_d, xdot_d, xddot_d) at every time of ``t``, each (len(t), dim).

        The compiled kernel samples whole runs this way; subclasses vectorise it.
        """
        samples = [self.sample(float(ti)) for ti in np.asarray(t, dtype=float)]
        return tuple(np.array([getattr(s, k) for s in samples]).reshape(len(samples), self.dim)
                     for k in ("x", "xdot", "xddot"))  # type: ignore[return-value]


def _scalar(name: str, value) -> float:
    """A finite float, or :class:`InvalidParameterError` naming the bad value."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(number):
        raise InvalidParameterError(f"{name} must be finite, got {value!r}")
    return number


def _vector(name: str, value, dim: int | None = None) -> np.ndarray:
    try:
        arr = np.atleast_1d(np.asarray(value, dtype=float))
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{name} must be a vector of numbers, got {value!r}") from None
    if arr.ndim != 1 or (dim is not None and arr.shape != (dim,)):
        raise ShapeError(f"{name} must have shape ({dim if dim else 'n'},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{name} must be finite, got {arr}")
    return arr


class Circle(Reference):
    """A circle at constant speed: x_d = c + r (cos(w t + p) u + sin(w t + p) v).

    Args:
        center: circle centre in task coordinates (m).
        radius: radius (m), > 0.
        period: time for one lap (s), > 0.
        plane: the two task-axis indices (u, v) that span the circle.
        phase: starting angle (rad).
        ramp: time (s) over which the angular speed rises from 0 to 2 pi / period with a
            minimum-jerk profile, so an arm at rest on the start point starts without a jump
            in the reference velocity; 0 (default) starts at full speed.
    """

    def __init__(self, center, radius: float, period: float, plane=(0, 1), phase: float = 0.0,
                 ramp: float = 0.0):
        self.center = _vector("center", center)
        self.dim = len(self.center)
        radius, period, phase = (_scalar(n, v) for n, v in (("radius", radius),
                                                             ("period", period),
                                                             ("phase", phase)))
        if not radius > 0 or not period > 0:
            raise InvalidParameterError(
                f"radius and period must be finite and > 0, got radius={radius}, "
                f"period={period}")
        if len(plane) != 2 or len(set(plane)) != 2 or not all(0 <= i < self.dim for i in plane):
            raise InvalidParameterError(
                f"plane must be two distinct axis indices in [0, {self.dim}), got {plane}")
        if not (_scalar("ramp", ramp) >= 0 and np.isfinite(ramp)):
            raise InvalidParameterError(f"ramp must be >= 0 s, got {ramp}")
        self.radius, self.period, self.plane, self.phase = float(radius), float(period), tuple(
            plane), float(phase)
        self.ramp = float(ramp)

    def _angle(self, t):
        """Angle, angular speed and angular acceleration at t (a float or an array)."""
        w = 2 * np.pi / self.period
        T = self.ramp
        t = np.asarray(t, dtype=float)
        if T <= 0:
            return self.phase + w * t, np.full_like(t, w), np.zeros_like(t)
        tau = np.clip(t, 0.0, None) / T
        p = 10 * tau**3 - 15 * tau**4 + 6 * tau**5  # speed profile 0 -> 1
        integral = T * (2.5 * tau**4 - 3 * tau**5 + tau**6)
        dp = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
        ramping = t < T
        return (np.where(ramping, self.phase + w * integral, self.phase + w * (t - 0.5 * T)),
                np.where(ramping, w * p, w), np.where(ramping, w * dp, 0.0))

    def sample_grid(self, t: np.ndarray):
        a, ad, add = self._angle(np.asarray(t, dtype=float))
        n = len(a)
        x = np.tile(self.center, (n, 1))
        v, acc = np.zeros((n, self.dim)), np.zeros((n, self.dim))
        i, j = self.plane
        r = self.radius
        c, s = np.cos(a), np.sin(a)
        x[:, i] += r * c
        x[:, j] += r * s
        v[:, i], v[:, j] = -r * ad * s, r * ad * c
        acc[:, i] = -r * add * s - r * ad**2 * c
        acc[:, j] = r * add * c - r * ad**2 * s
        return x, v, acc

    def sample(self, t: float) -> ReferenceSample:
        x, v, acc = self.sample_grid(np.array([t]))
        return ReferenceSample(x[0], v[0], acc[0])

    def describe(self) -> dict:
        return {"type": "circle", "center_m": self.center.tolist(), "radius_m": self.radius,
                "period_s": self.period, "plane_axes": list(self.plane), "phase_rad": self.phase,
                "ramp_s": self.ramp}


class PointToPoint(Reference):
    """Minimum-jerk move from ``start`` to ``goal`` over ``duration`` s, starting at ``t0``.

    x_d = start + (goal - start) (10 tau^3 - 15 tau^4 + 6 tau^5), tau = (t - t0) / duration,
    held at the ends; velocity and acceleration are zero at both ends.
    """

    def __init__(self, start, goal, duration: float, t0: float = 0.0):
        self.start = _vector("start", start)
        self.goal = _vector("goal", goal, len(self.start))
        self.dim = len(self.start)
        duration, t0 = _scalar("duration", duration), _scalar("t0", t0)
        if not duration > 0:
            raise InvalidParameterError(f"duration must be finite and > 0 s, got {duration}")
        self.duration, self.t0 = float(duration), float(t0)

    def sample(self, t: float) -> ReferenceSample:
        T = self.duration
        tau = min(max((t - self.t0) / T, 0.0), 1.0)
        p = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        dp = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
        ddp = (60 * tau - 180 * tau**2 + 120 * tau**3) / T**2
        d = self.goal - self.start
        return ReferenceSample(self.start + p * d, dp * d, ddp * d)

    def describe(self) -> dict:
        return {"type": "point-to-point", "start_m": self.start.tolist(),
                "goal_m": self.goal.tolist(), "duration_s": self.duration, "t0_s": self.t0}


class CallableReference(Reference):
    """A user function of time.

    ``fn(t)`` returns either x_d, or a tuple (x_d, xdot_d, xddot_d). When it returns x_d only,
    the derivatives come from central differences with step ``h`` (s); their error is
    O(h^2) times the third (fourth) derivative of x_d.
    """

    def __init__(self, fn: Callable[[float], object], h: float = 1e-4):
        if not callable(fn):
            raise InvalidParameterError(f"fn must be callable, got {type(fn).__name__}")
        h = _scalar("h", h)
        if not h > 0:
            raise InvalidParameterError(f"h must be finite and > 0 s, got {h}")
        self.fn, self.h = fn, h
        first = fn(0.0)
        self._full = isinstance(first, tuple)
        self.dim = len(np.atleast_1d(first[0] if self._full else first))

    def sample(self, t: float) -> ReferenceSample:
        if self._full:
            x, v, a = (_vector(n, val, self.dim) for n, val in zip(
                ("x_d", "xdot_d", "xddot_d"), self.fn(t), strict=True))
            return ReferenceSample(x, v, a)
        h = self.h
        xm, x0, xp = (_vector("x_d", self.fn(t + k * h), self.dim) for k in (-1, 0, 1))
        return ReferenceSample(x0, (xp - xm) / (2 * h), (xp - 2 * x0 + xm) / h**2)

    def describe(self) -> dict:
        return {"type": "callable", "function": getattr(self.fn, "__name__", repr(self.fn))}


class PoseReference(Reference):
    """A position reference plus a desired orientation, for tasks with orientation rows.

    Args:
        position: a 3-D position reference (world x, y, z).
        rotation: the desired orientation R_d (3x3 rotation matrix, held constant).
        axes: the task's axes (as TaskSpaceModel.axes), to pick the rows this reference gives.
    """

    def __init__(self, position: Reference, rotation, axes: tuple[str, ...]):
        from taskspace_fsmc.model import AXIS_INDEX, parse_axes

        if position.dim != 3:
            raise ShapeError(f"position reference must be 3-D (x, y, z), got {position.dim}")
        R = np.asarray(rotation, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or not np.isclose(
                np.linalg.det(R), 1.0, atol=1e-9):
            raise InvalidParameterError(f"rotation must be a 3x3 rotation matrix, got {R.tolist()}")
        self.position_ref, self.R = position, R
        self.axes = parse_axes(axes)
        self.rows = np.array([AXIS_INDEX[a] for a in self.axes])
        self.dim = len(self.rows)

    def sample(self, t: float) -> ReferenceSample:
        import pinocchio as pin

        p = self.position_ref.sample(t)
        x = np.concatenate([p.x, pin.log3(self.R)])[self.rows]
        v = np.concatenate([p.xdot, np.zeros(3)])[self.rows]
        a = np.concatenate([p.xddot, np.zeros(3)])[self.rows]
        return ReferenceSample(x, v, a, rotation=self.R)

    def describe(self) -> dict:
        return {"type": "pose", "position": self.position_ref.describe(),
                "rotation": self.R.tolist(), "axes": list(self.axes)}
