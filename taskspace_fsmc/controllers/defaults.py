"""Default gains for any arm, derived from its task-space inertia at the start.

With D = D_x(q0) (diagonal entries d_i, in kg for position rows and kg m^2 for orientation
rows), the defaults put every axis on the same time scales whatever the arm's size:

    lam_i = 20 1/s               the sliding surface s = edot + lam e: errors decay in ~50 ms
    A = 20 1/s * (D + 0.25 diag(mean d))   (mean over the position rows, or the orientation rows)
                                 damping of s (full matrix): D sdot = -A s decays in ~50 ms or
                                 faster on every direction, however coupled the axes are; the
                                 floor keeps an axis of small task inertia (a wrist-driven one)
                                 from getting almost no damping
    K_i = 10 m/s^2 * d_i / rho   switching gain: an inertia part (a 5 N push on a 2 kg task
          + 0.2 |G_i| + 5 N      inertia is 2.5 m/s^2), rho = lambda_max(D^-1 diag(d)) >= 1,
                                 plus a robust part for the usual Delta f: a 20 % error of the
                                 task-space gravity force G = H_x(q0, 0) and a 5 N push
                                 (position rows; 0.5 N m for orientation rows)
    gamma = max(0.05, 4 dt lambda_max(D^-1 diag(K)))
                                 FSMC boundary layer (m/s or rad/s); phi the same for the
                                 boundary-layer SMC. Inside it the switching acts as a gain
                                 2 K / gamma, so this keeps the fastest eigenvalue of the
                                 discrete boundary-layer loop, D^-1 2 K / gamma, at or below
                                 0.5 / dt (0.5 per control step): no chattering
    kp = 400 1/s^2, kd = 40 1/s  computed-torque PD: critically damped at 20 rad/s

Each controller class builds its own defaults from these (``default_gains``).

Inside the boundary layer the switching term acts like a gain 2 K / gamma on s, so a residual
Delta f leaves |s| ~ Delta f / (A + 2 K / gamma) and |e| ~ |s| / lam.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # annotations only: importing the controllers needs no Pinocchio
    from taskspace_fsmc.model import TaskSpaceModel


LAMBDA = 20.0
DAMPING_RATE = 20.0
SWITCHING_ACCEL = 10.0
GRAVITY_ERROR = 0.2
INERTIA_FLOOR = 0.25
PUSH_LINEAR, PUSH_ANGULAR = 5.0, 0.5
BOUNDARY = 0.05
KP, KD = 400.0, 40.0


@dataclass(frozen=True)
class SlidingScales:
    """The default sliding-mode gains of one arm around q0 (rules in the module docstring).

    Attributes:
        lam: surface slope per axis (1/s).
        K: switching gain per axis (N or N m).
        A: damping matrix (N s/m).
        boundary: boundary-layer width (m/s): FSMC's gamma1 = gamma2 and BL-SMC's phi.
    """

    lam: np.ndarray
    K: np.ndarray
    A: np.ndarray
    boundary: float


def sliding_scales(model: TaskSpaceModel, q0: np.ndarray, dt: float = 1e-3) -> SlidingScales:
    """The default sliding gains for ``model`` around ``q0``, for a control period ``dt`` (s)."""
    terms = model.evaluate(np.asarray(q0, dtype=float), np.zeros(model.nv))
    D = terms.D_x
    d = np.abs(np.diag(D))
    n = model.n_axes

    def fastest(K: np.ndarray) -> float:  # lambda_max(D^-1 diag(K))
        return float(np.max(np.abs(np.linalg.eigvals(np.linalg.solve(D, np.diag(K))))))

    rho = max(1.0, fastest(d))
    rotational = np.array([a.startswith("r") for a in model.axes])
    floor = np.where(rotational, np.mean(d[rotational]) if rotational.any() else 0.0,
                     np.mean(d[~rotational]) if (~rotational).any() else 0.0)
    A = DAMPING_RATE * (D + INERTIA_FLOOR * np.diag(floor))
    push = np.where(rotational, PUSH_ANGULAR, PUSH_LINEAR)
    K = SWITCHING_ACCEL * d / rho + GRAVITY_ERROR * np.abs(terms.H_x) + push
    boundary = max(BOUNDARY, 4.0 * dt * fastest(K))
    return SlidingScales(lam=np.full(n, LAMBDA), K=K, A=A, boundary=boundary)
