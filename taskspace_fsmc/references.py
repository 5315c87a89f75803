"""Desired task-space trajectories x_d(t) with their first two derivatives."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from taskspace_fsmc.errors import InvalidParameterError, ShapeError


@dataclass(frozen=True)
class ReferenceSample:
    """x_d (m), its velocity (m/s) and acceleration (m/s^2) at one time."""

    x: np.ndarray
    xdot: np.ndarray
    xddot: np.ndarray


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


def _vector(name: str, value, dim: int | None = None) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=float))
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
    """

    def __init__(self, center, radius: float, period: float, plane=(0, 1), phase: float = 0.0):
        self.center = _vector("center", center)
        self.dim = len(self.center)
        if not radius > 0 or not period > 0:
            raise InvalidParameterError(
                f"radius and period must be > 0, got radius={radius}, period={period}")
        if len(plane) != 2 or len(set(plane)) != 2 or not all(0 <= i < self.dim for i in plane):
            raise InvalidParameterError(
                f"plane must be two distinct axis indices in [0, {self.dim}), got {plane}")
        self.radius, self.period, self.plane, self.phase = float(radius), float(period), tuple(
            plane), float(phase)

    def sample(self, t: float) -> ReferenceSample:
        w = 2 * np.pi / self.period
        a = w * t + self.phase
        x, v, acc = self.center.copy(), np.zeros(self.dim), np.zeros(self.dim)
        i, j = self.plane
        r = self.radius
        x[i] += r * np.cos(a)
        x[j] += r * np.sin(a)
        v[i], v[j] = -r * w * np.sin(a), r * w * np.cos(a)
        acc[i], acc[j] = -r * w**2 * np.cos(a), -r * w**2 * np.sin(a)
        return ReferenceSample(x, v, acc)

    def describe(self) -> dict:
        return {"type": "circle", "center_m": self.center.tolist(), "radius_m": self.radius,
                "period_s": self.period, "plane_axes": list(self.plane), "phase_rad": self.phase}


class PointToPoint(Reference):
    """Minimum-jerk move from ``start`` to ``goal`` over ``duration`` s, starting at ``t0``.

    x_d = start + (goal - start) (10 tau^3 - 15 tau^4 + 6 tau^5), tau = (t - t0) / duration,
    held at the ends; velocity and acceleration are zero at both ends.
    """

    def __init__(self, start, goal, duration: float, t0: float = 0.0):
        self.start = _vector("start", start)
        self.goal = _vector("goal", goal, len(self.start))
        self.dim = len(self.start)
        if not duration > 0:
            raise InvalidParameterError(f"duration must be > 0 s, got {duration}")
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
        self.fn, self.h = fn, float(h)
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
