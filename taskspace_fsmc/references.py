"""Desired task-space trajectories x_d(t) with their first two derivatives."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from taskspace_fsmc.errors import InvalidParameterError, ShapeError
from taskspace_fsmc.validation import finite, vector


@dataclass(slots=True)  # per tick: a frozen dataclass's __init__ costs 4x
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


class Circle(Reference):
    """A circle at constant speed: x_d = c + r (cos(w t + p) u + sin(w t + p) v).

    Args:
        center: circle centre in task coordinates (m).
        radius: radius (m), > 0.
        period: time for one lap (s), > 0.
        plane: the two task-axis indices (u, v) that span the circle; a 1-axis task takes
            one index (u,): the circle seen edge-on, x_d = c + r cos(w t + p).
        phase: starting angle (rad).
        ramp: time (s) over which the angular speed rises from 0 to 2 pi / period with a
            minimum-jerk profile, so an arm at rest on the start point starts without a jump
            in the reference velocity; 0 (default) starts at full speed.
    """

    def __init__(self, center, radius: float, period: float, plane=(0, 1), phase: float = 0.0,
                 ramp: float = 0.0):
        self.center = vector("center", center)
        self.center.setflags(write=False)  # sample() keeps it as floats
        self.dim = len(self.center)
        radius, period, phase = (finite(n, v) for n, v in (("radius", radius),
                                                             ("period", period),
                                                             ("phase", phase)))
        if not radius > 0 or not period > 0:
            raise InvalidParameterError(
                f"radius and period must be finite and > 0, got radius={radius}, "
                f"period={period}")
        plane = tuple(plane)
        if len(plane) == 1 and self.dim == 1 and plane[0] == 0:
            pass  # the edge-on circle of a 1-axis task
        elif len(plane) != 2 or len(set(plane)) != 2 or not all(0 <= i < self.dim
                                                                for i in plane):
            raise InvalidParameterError(
                f"plane must be two distinct axis indices in [0, {self.dim}) (or (0,) for a "
                f"1-axis centre), got {plane}")
        if not (finite("ramp", ramp) >= 0 and np.isfinite(ramp)):
            raise InvalidParameterError(f"ramp must be >= 0 s, got {ramp}")
        self.radius, self.period, self.plane, self.phase = float(radius), float(period), tuple(
            plane), float(phase)
        self.ramp = float(ramp)
        # per-tick constants of sample(): the angular speed and the centre as Python floats
        self._w = 2 * math.pi / self.period
        self._center = tuple(self.center.tolist())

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
        i = self.plane[0]
        r = self.radius
        c, s = np.cos(a), np.sin(a)
        x[:, i] += r * c
        v[:, i] = -r * ad * s
        acc[:, i] = -r * add * s - r * ad**2 * c
        if len(self.plane) == 2:
            j = self.plane[1]
            x[:, j] += r * s
            v[:, j] = r * ad * c
            acc[:, j] = r * add * c - r * ad**2 * s
        return x, v, acc

    def sample(self, t: float) -> ReferenceSample:
        # one time, in Python floats: the same formulas as _angle and sample_grid (a per-tick
        # loop calls this, where numpy's per-call overhead would dominate)
        t = float(t)
        w, T = self._w, self.ramp
        if T <= 0:
            a, ad, add = self.phase + w * t, w, 0.0
        elif t < T:
            tau = max(t, 0.0) / T
            a = self.phase + w * (T * (2.5 * tau**4 - 3 * tau**5 + tau**6))
            ad = w * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
            add = w * ((30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T)
        else:
            a, ad, add = self.phase + w * (t - 0.5 * T), w, 0.0
        c, s, r = math.cos(a), math.sin(a), self.radius
        i = self.plane[0]
        # Python lists, made arrays once: three array allocations instead of nine writes
        x, v, acc = list(self._center), [0.0] * self.dim, [0.0] * self.dim
        x[i] += r * c
        v[i] = -r * ad * s
        acc[i] = -r * add * s - r * ad**2 * c
        if len(self.plane) == 2:
            j = self.plane[1]
            x[j] += r * s
            v[j] = r * ad * c
            acc[j] = r * add * c - r * ad**2 * s
        return ReferenceSample(np.array(x), np.array(v), np.array(acc))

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
        self.start = vector("start", start)
        self.goal = vector("goal", goal, len(self.start))
        self.dim = len(self.start)
        duration, t0 = finite("duration", duration), finite("t0", t0)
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

    def __init__(self, fn: Callable[[float], Any], h: float = 1e-4):
        if not callable(fn):
            raise InvalidParameterError(f"fn must be callable, got {type(fn).__name__}")
        h = finite("h", h)
        if not h > 0:
            raise InvalidParameterError(f"h must be finite and > 0 s, got {h}")
        self.fn, self.h = fn, h
        first = fn(0.0)
        self._full = isinstance(first, tuple)
        self.dim = len(np.atleast_1d(first[0] if self._full else first))

    def sample(self, t: float) -> ReferenceSample:
        if self._full:
            x, v, a = (vector(n, val, self.dim) for n, val in zip(
                ("x_d", "xdot_d", "xddot_d"), self.fn(t), strict=True))
            return ReferenceSample(x, v, a)
        h = self.h
        xm, x0, xp = (vector("x_d", self.fn(t + k * h), self.dim) for k in (-1, 0, 1))
        return ReferenceSample(x0, (xp - xm) / (2 * h), (xp - 2 * x0 + xm) / h**2)

    def describe(self) -> dict:
        return {"type": "callable", "function": getattr(self.fn, "__name__", repr(self.fn))}


class PoseReference(Reference):
    """A position reference plus a desired orientation, for tasks with orientation rows.

    Args:
        position: the position reference: one row per position axis of the task (e.g. x, z
            for a task x, z, ry), or all three (x, y, z; the task's rows are picked).
        rotation: the desired orientation R_d (3x3 rotation matrix, held constant).
        axes: the task's axes (as TaskSpaceModel.axes), to pick the rows this reference gives.
    """

    def __init__(self, position: Reference, rotation, axes: tuple[str, ...]):
        from taskspace_fsmc.model import AXIS_INDEX, parse_axes

        lin = [AXIS_INDEX[a] for a in parse_axes(axes) if AXIS_INDEX[a] < 3]
        if position.dim not in (3, len(lin)):
            raise ShapeError(f"position reference must give the task's {len(lin)} position "
                             f"rows (or all 3: x, y, z), got {position.dim}")
        self.lin_index = np.array(lin if position.dim == 3 else range(len(lin)), dtype=int)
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
        rot = self.rows[self.rows >= 3] - 3
        k = len(rot)
        x = np.concatenate([p.x[self.lin_index], pin.log3(self.R)[rot]])
        v = np.concatenate([p.xdot[self.lin_index], np.zeros(k)])
        a = np.concatenate([p.xddot[self.lin_index], np.zeros(k)])
        return ReferenceSample(x, v, a, rotation=self.R)

    def describe(self) -> dict:
        return {"type": "pose", "position": self.position_ref.describe(),
                "rotation": self.R.tolist(), "axes": list(self.axes)}


class TabulatedReference(Reference):
    """Positions at given times, interpolated by a C2 cubic spline (SciPy), held after the end.

    Velocity and acceleration are the spline's derivatives (zero after the last sample).
    """

    def __init__(self, t: np.ndarray, x: np.ndarray):
        from scipy.interpolate import CubicSpline

        t = np.asarray(t, dtype=float)
        x = np.asarray(x, dtype=float)
        if t.ndim != 1 or x.ndim != 2 or len(t) != len(x) or len(t) < 2:
            raise InvalidParameterError(
                f"need at least two rows of (t, x...), got t {t.shape} and x {x.shape}")
        if not np.all(np.isfinite(t)) or not np.all(np.isfinite(x)) or np.any(np.diff(t) <= 0):
            raise InvalidParameterError("trajectory times must be finite and strictly increasing"
                                        " and positions finite")
        self.t0, self.t1 = float(t[0]), float(t[-1])
        self.samples = (t.copy(), x.copy())  # for describe(): the run can be rebuilt
        self.spline = CubicSpline(t, x, bc_type="clamped")
        self.dim = x.shape[1]

    @classmethod
    def from_csv(cls, path: str | Path, n_axes: int, hint: str = "") -> TabulatedReference:
        """Read t, then ``n_axes`` position columns; ``hint`` ends the missing-file message."""
        try:
            data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2,
                              skiprows=_header_rows(path))
        except OSError as exc:
            raise InvalidParameterError(
                f"cannot read trajectory CSV {path}: {exc.strerror or exc}; pass an existing CSV "
                f"file (t, then one column per position axis){hint}") from None
        except (ValueError, UnicodeError) as exc:
            raise InvalidParameterError(
                f"cannot read trajectory CSV {path}: {str(exc).splitlines()[0]}; it must hold "
                "comma-separated numbers (an optional header row first)") from None
        if data.size == 0:
            raise InvalidParameterError(f"trajectory CSV {path} holds no rows; give at least "
                                        "two rows of t, then one column per position axis")
        if data.shape[1] != n_axes + 1:
            raise InvalidParameterError(
                f"trajectory CSV {path} has {data.shape[1]} columns; the task needs t plus "
                f"{n_axes} position columns")
        return cls(data[:, 0], data[:, 1:])

    def sample(self, t: float) -> ReferenceSample:
        tc = min(max(t, self.t0), self.t1)
        moving = self.t0 <= t <= self.t1
        x = self.spline(tc)
        v = self.spline(tc, 1) if moving else np.zeros(self.dim)
        a = self.spline(tc, 2) if moving else np.zeros(self.dim)
        return ReferenceSample(np.asarray(x), np.asarray(v), np.asarray(a))

    def describe(self) -> dict:
        t, x = self.samples
        return {"type": "tabulated", "t_start_s": self.t0, "t_end_s": self.t1,
                "t_s": t.tolist(), "x_m": x.tolist()}


def _header_rows(path) -> int:
    with open(path) as fh:
        first = fh.readline()
    try:
        [float(v) for v in first.split(",")]
        return 0
    except ValueError:
        return 1
