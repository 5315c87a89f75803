"""The paper's two-link arm: parameters (Table I), gains (Tables II-III), corrected closed form.

The closed form is Craig's Cartesian dynamics of the two-link arm written in the frame at the
tip of link 2 (eqs 54-63, 69), with the misprints of (55), (57), (61) and (63) corrected as in
``taskspace_fsmc/paper/notes.md``. It is an independent cross-check of the Pinocchio model;
the toolkit itself always uses Pinocchio. Angles: q1 from the world x axis, q2 relative to
link 1, both about (0, -1, 0); task coordinates are world (x, z), the paper's (X, Y).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TwoLinkParameters:
    """Link lengths (m), point masses at the link ends (kg), gravity (m/s^2)."""

    L1: float
    L2: float
    m1: float
    m2: float
    g: float = 9.8


#: Table I, the true arm.
TRUE_PARAMETERS = TwoLinkParameters(L1=1.0, L2=0.8, m1=10.0, m2=8.0)
#: Table I, the controller's estimate (the table prints "kg" for L2^: a unit typo).
ESTIMATED_PARAMETERS = TwoLinkParameters(L1=1.1, L2=0.9, m1=9.5, m2=7.5)
#: Table I, the constant task-space disturbance of Steps 1-2 (N, per axis).
CONSTANT_DISTURBANCE_N = (5.0, 5.0)

#: Table II: gains of Steps 1-2 (lambda 1/s, K N, A N s/m, gamma m/s).
TABLE_II = {
    "lam": (50.0, 100.0),
    "K": (100.0, 200.0),
    "A": ((90.0, 0.0), (0.0, 100.0)),
    "gamma1": 0.5,
    "gamma2": 0.5,
}
#: Table III: the paper's SAMBA-tuned gains of Step 3.
TABLE_III = {
    "lam": (32.0, 69.0),
    "K": (84.0, 158.0),
    "A": ((57.0, 0.0), (0.0, 71.0)),
    "gamma1": 0.2783,
    "gamma2": 0.2621,
}


def _trig(q: np.ndarray) -> tuple[float, float, float, float, float, float]:
    q1, q2 = float(q[0]), float(q[1])
    return np.sin(q1), np.cos(q1), np.sin(q2), np.cos(q2), np.sin(q1 + q2), np.cos(q1 + q2)


def forward_kinematics(p: TwoLinkParameters, q: np.ndarray) -> np.ndarray:
    """Tip position (x, z) in the world (m)."""
    s1, c1, _, _, s12, c12 = _trig(q)
    return np.array([p.L1 * c1 + p.L2 * c12, p.L1 * s1 + p.L2 * s12])


def inverse_kinematics(p: TwoLinkParameters, x: np.ndarray, elbow: int = 1) -> np.ndarray:
    """Joint angles that put the tip at world (x, z); ``elbow`` = +1 or -1 picks the branch."""
    r2 = float(x[0] ** 2 + x[1] ** 2)
    c2 = (r2 - p.L1**2 - p.L2**2) / (2 * p.L1 * p.L2)
    if abs(c2) > 1:
        raise ValueError(f"point {x} is out of reach (|x| must be in [{abs(p.L1 - p.L2)}, "
                         f"{p.L1 + p.L2}] m)")
    q2 = elbow * np.arccos(c2)
    q1 = np.arctan2(x[1], x[0]) - np.arctan2(p.L2 * np.sin(q2), p.L1 + p.L2 * np.cos(q2))
    return np.array([q1, q2])


def joint_space_terms(p: TwoLinkParameters, q: np.ndarray, qd: np.ndarray):
    """Joint-space M(q) and h(q, qd) = C qd + G of the point-mass arm."""
    s1, c1, s2, c2, s12, c12 = _trig(q)
    L1, L2, m1, m2, g = p.L1, p.L2, p.m1, p.m2, p.g
    M11 = m1 * L1**2 + m2 * (L1**2 + 2 * L1 * L2 * c2 + L2**2)
    M12 = m2 * (L1 * L2 * c2 + L2**2)
    M = np.array([[M11, M12], [M12, m2 * L2**2]])
    Cqd = np.array([
        -m2 * L1 * L2 * s2 * (2 * qd[0] * qd[1] + qd[1] ** 2),
        m2 * L1 * L2 * s2 * qd[0] ** 2,
    ])
    G = np.array([(m1 + m2) * g * L1 * c1 + m2 * g * L2 * c12, m2 * g * L2 * c12])
    return M, Cqd + G


# -- the tip frame (the paper's own frame) ----------------------------------------------------
def tip_jacobian(p: TwoLinkParameters, q: np.ndarray) -> np.ndarray:
    """Eq (69): the Jacobian expressed in the rotating tip frame of link 2."""
    _, _, s2, c2, _, _ = _trig(q)
    return np.array([[p.L1 * s2, 0.0], [p.L1 * c2 + p.L2, p.L2]])


def tip_inertia(p: TwoLinkParameters, q: np.ndarray) -> np.ndarray:
    """Eq (55), corrected: D_x = diag(m2 + m1 / sin^2 q2, m2)."""
    s2 = np.sin(q[1])
    return np.array([[p.m2 + p.m1 / s2**2, 0.0], [0.0, p.m2]])


def tip_velocity_terms(p: TwoLinkParameters, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Eq (57)-(60), parentheses restored: the vector V_x(q, qd) qd."""
    _, _, s2, c2, _, _ = _trig(q)
    L1, L2, m1, m2 = p.L1, p.L2, p.m1, p.m2
    q1d, q2d = qd
    first = (
        -(m2 * L1 * c2 + m2 * L2) * q1d**2
        - m2 * L2 * q2d**2
        - (2 * m2 * L2 + m2 * L1 * c2 + m1 * L1 * c2 / s2**2) * q1d * q2d
    )
    second = m2 * L1 * s2 * q1d**2 + m2 * L1 * s2 * q1d * q2d
    return np.array([first, second])


def tip_gravity(p: TwoLinkParameters, q: np.ndarray) -> np.ndarray:
    """Eq (61), corrected: G_x = [m1 g c1/s2 + m2 g sin(q1+q2), m2 g cos(q1+q2)]."""
    _, c1, s2, _, s12, c12 = _trig(q)
    return np.array([p.m1 * p.g * c1 / s2 + p.m2 * p.g * s12, p.m2 * p.g * c12])


def tip_inertia_rate(p: TwoLinkParameters, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Eq (63), corrected: dD_x11/dt = -2 m1 cos q2 / sin^3 q2 * qd2, other entries zero."""
    s2, c2 = np.sin(q[1]), np.cos(q[1])
    return np.array([[-2 * p.m1 * c2 / s2**3 * qd[1], 0.0], [0.0, 0.0]])


# -- the world frame (where position is tracked) ----------------------------------------------
def tip_rotation(q: np.ndarray) -> np.ndarray:
    """R: tip-frame (x, z) components to world (x, z) components."""
    a = q[0] + q[1]
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def world_jacobian(p: TwoLinkParameters, q: np.ndarray) -> np.ndarray:
    return tip_rotation(q) @ tip_jacobian(p, q)


def world_inertia(p: TwoLinkParameters, q: np.ndarray) -> np.ndarray:
    """D_x,world = R D_x,tip R^T."""
    R = tip_rotation(q)
    return R @ tip_inertia(p, q) @ R.T


def world_bias(p: TwoLinkParameters, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """H_x,world (without disturbance).

    The tip-frame equation D_t d(v_t)/dt + H_t = F_t with v_w = R v_t, F_w = R F_t gives
    H_w = R H_t - D_w Rdot v_t, where Rdot = (qd1 + qd2) R [[0, -1], [1, 0]].
    """
    R = tip_rotation(q)
    H_t = tip_velocity_terms(p, q, qd) + tip_gravity(p, q)
    v_t = tip_jacobian(p, q) @ qd
    R_dot = (qd[0] + qd[1]) * R @ np.array([[0.0, -1.0], [1.0, 0.0]])
    return R @ H_t - world_inertia(p, q) @ R_dot @ v_t


def world_inertia_rate(p: TwoLinkParameters, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """dD_x,world/dt = Rdot D_t R^T + R Dt_dot R^T + R D_t Rdot^T."""
    R = tip_rotation(q)
    R_dot = (qd[0] + qd[1]) * R @ np.array([[0.0, -1.0], [1.0, 0.0]])
    D_t = tip_inertia(p, q)
    return R_dot @ D_t @ R.T + R @ tip_inertia_rate(p, q, qd) @ R.T + R @ D_t @ R_dot.T
