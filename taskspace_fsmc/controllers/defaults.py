"""Default gains for any arm, derived from its task-space inertia at the start.

With D = D_x(q0) (diagonal entries d_i, in kg for position rows and kg m^2 for orientation
rows), the defaults put every axis on the same time scales whatever the arm's size:

    lam_i = 20 1/s               the sliding surface s = edot + lam e: errors decay in ~50 ms
    A = 20 1/s * D               damping of s (full matrix): D sdot = -A s decays in ~50 ms on
                                 every direction, however coupled the axes are
    K_i = 10 m/s^2 * d_i / rho   switching gain: rejects |Delta f_i| up to 10 m/s^2 times
                                 d_i / rho (a 5 N push on a 2 kg task inertia is 2.5 m/s^2);
                                 rho = lambda_max(D^-1 diag(d)) >= 1 keeps the fastest
                                 eigenvalue of the boundary-layer loop D^-1 2K/gamma at
                                 2 * 10 / gamma = 400 1/s, a loop gain of 0.4 per 1 ms step
    gamma = 0.05 (m/s or rad/s)  FSMC boundary layer; phi = 0.05 for the boundary-layer SMC
    kp = 400 1/s^2, kd = 40 1/s  computed-torque PD: critically damped at 20 rad/s

Inside the boundary layer the switching term acts like a gain 2 K / gamma on s, so a residual
Delta f leaves |s| ~ Delta f / (A + 2 K / gamma) and |e| ~ |s| / lam.
"""

from __future__ import annotations

import numpy as np

from taskspace_fsmc.controllers.gains import (
    BoundaryLayerGains,
    FSMCGains,
    PDGains,
    SlidingGains,
)
from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.model import TaskSpaceModel

LAMBDA = 20.0
DAMPING_RATE = 20.0
SWITCHING_ACCEL = 10.0
BOUNDARY = 0.05
KP, KD = 400.0, 40.0


def default_gains(kind: str, model: TaskSpaceModel, q0: np.ndarray):
    """Gains of controller ``kind`` (smc, fsmc, bl-smc, ct-pd) for ``model`` around q0."""
    terms = model.evaluate(np.asarray(q0, dtype=float), np.zeros(model.nv))
    D = terms.D_x
    d = np.abs(np.diag(D))
    n = model.n_axes
    rho = max(1.0, float(np.max(np.abs(np.linalg.eigvals(np.linalg.solve(D, np.diag(d)))))))
    lam = np.full(n, LAMBDA)
    A = DAMPING_RATE * D
    K = SWITCHING_ACCEL * d / rho
    if kind == "smc":
        return SlidingGains(lam=lam, K=K, A=A)
    if kind == "fsmc":
        return FSMCGains(lam=lam, K=K, A=A, gamma1=BOUNDARY, gamma2=BOUNDARY)
    if kind == "bl-smc":
        return BoundaryLayerGains(lam=lam, K=K, A=A, phi=BOUNDARY)
    if kind == "ct-pd":
        return PDGains(kp=np.full(n, KP), kd=np.full(n, KD))
    raise InvalidParameterError(
        f"controller {kind!r} is not known; choose one of smc, fsmc, bl-smc, ct-pd")
