"""Default gains for any arm, derived from its task-space inertia and its effort limits.

With D = D_x(q0) (diagonal entries d_i, in kg for position rows and kg m^2 for orientation
rows), D_k = D_x(q_k) at the configurations along the run's reference (``path``, when
given) and the control period dt, the defaults put every axis on the same time scales
whatever the arm's size, from a 0.6 kg hobby arm to a 30 kg industrial one. Inside the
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
what each axis needs). Where gravity and the push alone exceed a limit,
:attr:`SlidingScales.notes` says so and the run prints it before it starts.

Each controller class builds its own defaults from these (``default_gains``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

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
        notes: what the effort limits did not allow (empty: nothing), for the run to say.
    """

    lam: np.ndarray
    K: np.ndarray
    A: np.ndarray
    boundary: float
    notes: tuple[str, ...] = ()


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

    rotational = np.array([a.startswith("r") for a in model.axes])
    inertias = [D] + [model.evaluate(q, np.zeros(model.nv)).D_x for q in configurations[1:]]
    A = DAMPING_SHARE / dt / max(fastest(Dq, D) for Dq in inertias) * D
    push = np.where(rotational, PUSH_ANGULAR, PUSH_LINEAR)
    need = SWITCHING_ACCEL * d + GRAVITY_ERROR * np.abs(terms.H_x) + push
    kappa = float(np.max(need / d))
    notes: list[str] = []
    if effort_limits is not None:
        kappa, notes = _fit_effort(model, configurations, d, push, kappa,
                                   np.asarray(effort_limits, dtype=float))
    K = np.maximum(kappa * d, need)
    boundary = max(BOUNDARY, 2.0 * dt / SWITCHING_SHARE
                   * max(fastest(Dq, K) for Dq in inertias))
    lam = LAMBDA_SHARE * LOOP_RATE / dt
    return SlidingScales(lam=np.full(n, lam), K=K, A=A, boundary=boundary,
                         notes=tuple(notes))


def _fit_effort(model: TaskSpaceModel, configurations, d, push, kappa, limits):
    """The largest kappa <= ``kappa`` whose switching torque plus gravity fits the limits,
    and a note where gravity plus the push alone exceed them (no gains can help there)."""
    limits = np.where(np.isfinite(limits) & (limits > 0), limits, np.inf)
    if np.all(np.isinf(limits)):
        return kappa, []
    worst_need, allowed = 0.0, kappa
    for q in configurations:
        J = model.jacobian(q)
        g = np.abs(pin.computeGeneralizedGravity(model.model, model.data, q))
        room = limits - g
        per_d = np.abs(J.T) @ d  # torque per unit kappa
        with np.errstate(divide="ignore", invalid="ignore"):
            cap = np.where(per_d > 0, room / per_d, np.inf)
        allowed = min(allowed, float(np.min(cap)))
        worst_need = max(worst_need, float(np.max((np.abs(J.T) @ push + g) / limits)))
    notes = []
    if worst_need > 1.0:
        notes.append(
            f"the effort limits are too low for this run: holding the arm against gravity and "
            f"the default push ({PUSH_LINEAR:g} N per position axis) takes {worst_need:.0%} of "
            "a joint's limit somewhere on the path; expect torques at the limits and a larger "
            "error, or lower the disturbance (--disturbance none)")
    return max(allowed, 0.0), notes  # K = max(kappa d, need) keeps each axis' need
