"""Default gains for any arm, derived from its task-space inertia and its effort limits.

With D = D_x(q0) (diagonal entries d_i, in kg for position rows and kg m^2 for orientation
rows), D_k = D_x(q_k) at the configurations along the run's reference (``path``, when
given: experiment.prepare passes the inverse-kinematics path and, on a redundant arm, the
configurations its self-motion takes under the controllers, taskspace_fsmc.preview; the
xArm7's wrist drifts 1.5 rad off the IK path there, to a task inertia five times lighter,
and gains sized on the IK path alone diverged) and the control period dt, the defaults put
every axis on the same time scales whatever the arm's size, from a 0.6 kg hobby arm to a
30 kg industrial one. Inside the
boundary layer the sliding loop is D sdot = -(A + 2 K / gamma) s + Delta f, which the
control period makes a discrete loop: its fastest eigenvalue (D_k^-1 times the gain) must
stay below about 1 / dt. The defaults give it 0.6 / dt on every direction of the task,
0.4 / dt from A (a full matrix shaped like D, so no direction is left slow however coupled
the axes are) and 0.2 / dt from the switching:

    A = a D,  a = 0.4 / (dt max_k lambda_max(D_k^-1 D))
                                 damping of s: every direction of the task decays at the
                                 same rate, whatever its inertia (a wrist-driven one too)
    K = max(kappa d, need),      switching gain: proportional to the task inertia, with
    kappa = max_i need_i / d_i   the smallest kappa that gives every axis its need
    need_i = 10 m/s^2 d_i + 0.2 |G_i| + 5 N
                                 an inertia part, a 20 % error of the task-space gravity
                                 force G = H_x(q0, 0) and a 5 N push (0.5 N m on orientation
                                 rows)
    gamma = max(0.05, 10 dt max_k lambda_max(D_k^-1 diag(K)))
                                 FSMC boundary layer (m/s or rad/s); phi the same for the
                                 boundary-layer SMC: the switching acts as a gain 2 K / gamma
                                 inside it, <= 0.2 / dt
    lam_i = 0.6 / (4 dt) = 150 1/s (dt = 1 ms)
                                 the sliding surface s = edot + lam e; a quarter of the s
                                 loop's rate, so the error dynamics stay critically damped or
                                 better
    kp = 400 1/s^2, kd = 40 1/s  computed-torque PD: critically damped at 20 rad/s

A residual Delta f leaves s = (A + 2 K / gamma)^-1 Delta f and |e| ~ |s| / lam
(:func:`push_error`); at best (D_k = D on the whole path) |s| = dt |D^-1 Delta f| / 0.6: a 5 N
push on a 0.07 kg task direction leaves ~1.3 mm.

Effort limits (``effort_limits``, N m): the switching torque |J^T| K plus the gravity torque
may use at most the limit at q0 and along the path; kappa is lowered to fit (never below
what each axis needs). Where gravity and the push alone exceed a limit, :func:`effort_notes`
says so and the run prints it before it starts.

Each controller class builds its own defaults from these (``default_gains``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # annotations only: importing the controllers needs no Pinocchio
    from taskspace_fsmc.model import TaskSpaceModel


#: the sliding loop's fastest eigenvalue times dt: total, from A, from the switching
LOOP_RATE, DAMPING_SHARE, SWITCHING_SHARE = 0.6, 0.4, 0.2
#: lam as a share of the sliding loop's rate (critical damping of the error at 1/4)
LAMBDA_SHARE = 0.25
SWITCHING_ACCEL = 10.0
GRAVITY_ERROR = 0.2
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


def push_error(scales: SlidingScales, push: np.ndarray) -> float:
    """The error (m, rad) that gains ``scales`` leave under a constant task force ``push``
    (N, N m) inside the boundary layer: |(A + 2 K / gamma)^-1 push| / lam (module text)."""
    G = scales.A + np.diag(2.0 * scales.K / scales.boundary)
    return float(np.linalg.norm(np.linalg.solve(G, push) / scales.lam))


def sliding_scales(model: TaskSpaceModel, q0: np.ndarray, dt: float = 1e-3,
                   path: Sequence[np.ndarray] | None = None,
                   effort_limits: np.ndarray | None = None) -> SlidingScales:
    """The default sliding gains for ``model`` around ``q0``, for a control period ``dt`` (s).

    ``path``: configurations along the run's reference (the boundary layer is kept wide
    enough on all of them); ``effort_limits``: per-joint torque limits (N m, inf for none).
    """
    q0 = np.asarray(q0, dtype=float)
    terms = model.evaluate(q0, np.zeros(model.nv))
    D = terms.D_x
    d = np.abs(np.diag(D))
    n = model.n_axes
    configurations = [q0, *(path or [])]

    def fastest(Dq: np.ndarray, G: np.ndarray) -> float:  # lambda_max(D^-1 G), G diag or full
        G = np.diag(G) if G.ndim == 1 else G
        return float(np.max(np.abs(np.linalg.eigvals(np.linalg.solve(Dq, G)))))

    inertias = [D] + [model.evaluate(q, np.zeros(model.nv)).D_x for q in configurations[1:]]
    A = DAMPING_SHARE / dt / max(fastest(Dq, D) for Dq in inertias) * D
    push = default_push(model)
    need = SWITCHING_ACCEL * d + GRAVITY_ERROR * np.abs(terms.H_x) + push
    kappa = float(np.max(need / d))
    if effort_limits is not None:
        kappa = _fit_effort(model, configurations, d, kappa, _limits(effort_limits))
    K = np.maximum(kappa * d, need)
    boundary = max(BOUNDARY, 2.0 * dt / SWITCHING_SHARE
                   * max(fastest(Dq, K) for Dq in inertias))
    lam = LAMBDA_SHARE * LOOP_RATE / dt
    return SlidingScales(lam=np.full(n, lam), K=K, A=A, boundary=boundary)


def default_push(model: TaskSpaceModel) -> np.ndarray:
    """The push the defaults are sized for: 5 N per position row, 0.5 N m per rotation row."""
    return np.array([PUSH_ANGULAR if a.startswith("r") else PUSH_LINEAR for a in model.axes])


def _limits(effort_limits) -> np.ndarray:
    limits = np.asarray(effort_limits, dtype=float)
    return np.where(np.isfinite(limits) & (limits > 0), limits, np.inf)


def _gravity(model: TaskSpaceModel, q: np.ndarray) -> np.ndarray:
    """g(q) (N m). Pinocchio is imported here, not with the module: the command line's
    --help lists the controllers without loading it."""
    import pinocchio as pin

    return pin.computeGeneralizedGravity(model.model, model.data, q)


def _fit_effort(model: TaskSpaceModel, configurations, d, kappa, limits) -> float:
    """The largest kappa <= ``kappa`` whose switching torque plus gravity fits the limits
    (K = max(kappa d, need) keeps each axis' need whatever it gives)."""
    for q in configurations:
        J = model.jacobian(q)
        room = limits - np.abs(_gravity(model, q))
        per_d = np.abs(J.T) @ d  # torque per unit kappa
        with np.errstate(divide="ignore", invalid="ignore"):
            cap = np.where(per_d > 0, room / per_d, np.inf)
        kappa = min(kappa, float(np.min(cap)))
    return max(kappa, 0.0)


def effort_notes(model: TaskSpaceModel, configurations, effort_limits,
                 push_N: float = PUSH_LINEAR) -> list[str]:
    """What the effort limits do not allow at these configurations: holding the arm against
    gravity and a push of ``push_N`` on every position axis (no gains can help there).
    Empty when they allow it."""
    limits = _limits(effort_limits)
    push = np.array([0.0 if a.startswith("r") else push_N for a in model.axes])
    worst = 0.0
    for q in configurations:
        g = np.abs(_gravity(model, q))
        need = np.abs(model.jacobian(q).T) @ push + g
        worst = max(worst, float(np.max(need / limits)))
    if worst <= 1.0:
        return []
    return [f"the effort limits are too low for this run: holding the arm against gravity and "
            f"the push ({push_N:g} N per position axis) takes {worst:.0%} of a joint's limit "
            "somewhere on the path; expect torques at the limits and a larger error"]
