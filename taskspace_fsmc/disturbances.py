"""Task-space disturbances T_dx(t) (N).

As in the paper's eq (12), T_dx enters the task-space dynamics beside H_x:
D_x xddot + H_x + T_dx = F. The simulator applies it to the plant in joint space through the
true Jacobian: the plant sees u - J^T T_dx.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from taskspace_fsmc.errors import InvalidParameterError, ShapeError


class Disturbance(ABC):
    """A force on the end-effector, per task axis, as a function of time."""

    @abstractmethod
    def __call__(self, t: float) -> np.ndarray:
        """T_dx(t) (N)."""

    def sample_grid(self, times: np.ndarray) -> np.ndarray:
        """T_dx at each of ``times``, (len(times), dim); a subclass may vectorise it."""
        return np.array([self(t) for t in np.asarray(times, dtype=float).tolist()])

    def describe(self) -> dict:
        return {"type": type(self).__name__}


class NoDisturbance(Disturbance):
    def __init__(self, dim: int):
        self.dim = dim

    def __call__(self, t: float) -> np.ndarray:
        return np.zeros(self.dim)

    def describe(self) -> dict:
        return {"type": "none"}


class ConstantDisturbance(Disturbance):
    """A constant force per axis (Table I: 5 N on each axis)."""

    def __init__(self, value):
        self.value = np.atleast_1d(np.asarray(value, dtype=float))
        if self.value.ndim != 1 or not np.all(np.isfinite(self.value)):
            raise InvalidParameterError(f"value must be a finite vector, got {value!r}")

    def __call__(self, t: float) -> np.ndarray:
        return self.value.copy()

    def describe(self) -> dict:
        return {"type": "constant", "value_N": self.value.tolist()}


@dataclass(frozen=True)
class ChallengingDisturbance(Disturbance):
    """The time-varying profile of Step 3 (the paper's Fig. 9 gives no formula; this is ours).

    Per axis i (axis 1 with the sinusoid's phase shifted by ``phase_step`` rad per axis):

        T_i(t) = base
                 + step_up    for t >= t_step_up
                 - step_down  for t >= t_step_down
                 + sin_amp sin(2 pi sin_freq t + i phase_step)
                 + burst_amp w(t) sin(2 pi burst_freq t)      on [t_burst, t_burst + burst_len]

    with w a Hann window, so the burst starts and ends smoothly. Forces in N, times in s,
    frequencies in Hz.
    """

    dim: int = 2
    base: float = 5.0
    step_up: float = 15.0
    t_step_up: float = 2.0
    step_down: float = 25.0
    t_step_down: float = 4.5
    sin_amp: float = 10.0
    sin_freq: float = 0.5
    phase_step: float = np.pi / 2
    burst_amp: float = 30.0
    burst_freq: float = 8.0
    t_burst: float = 7.0
    burst_len: float = 0.6

    def __call__(self, t: float) -> np.ndarray:
        i = np.arange(self.dim)
        d = np.full(self.dim, self.base)
        if t >= self.t_step_up:
            d += self.step_up
        if t >= self.t_step_down:
            d -= self.step_down
        d += self.sin_amp * np.sin(2 * np.pi * self.sin_freq * t + i * self.phase_step)
        tau = (t - self.t_burst) / self.burst_len
        if 0.0 <= tau <= 1.0:
            window = 0.5 * (1 - np.cos(2 * np.pi * tau))
            d += self.burst_amp * window * np.sin(2 * np.pi * self.burst_freq * t)
        return d

    def sample_grid(self, times: np.ndarray) -> np.ndarray:
        """:meth:`__call__` at every time at once, the same operations elementwise."""
        t = np.asarray(times, dtype=float)[:, None]
        i = np.arange(self.dim)[None, :]
        d = np.full((t.shape[0], self.dim), self.base)
        d += np.where(t >= self.t_step_up, self.step_up, 0.0)
        d -= np.where(t >= self.t_step_down, self.step_down, 0.0)
        d += self.sin_amp * np.sin(2 * np.pi * self.sin_freq * t + i * self.phase_step)
        tau = (t - self.t_burst) / self.burst_len
        burst = (tau >= 0.0) & (tau <= 1.0)
        window = 0.5 * (1 - np.cos(2 * np.pi * tau))
        d += np.where(burst, self.burst_amp * window * np.sin(2 * np.pi * self.burst_freq * t),
                      0.0)
        return d

    def describe(self) -> dict:
        out = {"type": "challenging"}
        out.update({k: v for k, v in self.__dict__.items()})
        return out


class CallableDisturbance(Disturbance):
    """A user function of time returning the force per axis (N)."""

    def __init__(self, fn: Callable[[float], object], dim: int):
        self.fn, self.dim = fn, dim

    def __call__(self, t: float) -> np.ndarray:
        d = np.atleast_1d(np.asarray(self.fn(t), dtype=float))
        if d.shape != (self.dim,):
            raise ShapeError(f"disturbance function must return shape ({self.dim},), "
                             f"got {d.shape} at t={t}")
        return d

    def describe(self) -> dict:
        return {"type": "callable", "function": getattr(self.fn, "__name__", repr(self.fn))}
