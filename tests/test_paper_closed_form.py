"""The corrected closed form of the paper (tip and world frames) against Pinocchio.

Tolerance: relative 1e-9 of the largest entry. Both sides are exact formulas evaluated in
double precision; the observed discrepancy is about 1e-14, and 1e-9 leaves room for the
1/sin^3 q2 amplification at |sin q2| = 0.2 while still catching any wrong term (a misprint
changes entries at the 1e-1 level).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_two_link_states

from taskspace_fsmc.paper import arm as paper

RTOL = 1e-9
N_STATES = 120
P = paper.TRUE_PARAMETERS


def rel_err(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(np.max(np.abs(b)), 1e-12)


@pytest.fixture()
def states(rng):
    return random_two_link_states(rng, N_STATES)


def test_world_frame_terms_match_pinocchio(plant, states):
    worst = {}
    for q, qd in states:
        terms = plant.evaluate(q, qd)
        M, h = paper.joint_space_terms(P, q, qd)
        pairs = {
            "x": (terms.x, paper.forward_kinematics(P, q)),
            "J": (terms.J, paper.world_jacobian(P, q)),
            "M": (terms.M, M),
            "h": (terms.h, h),
            "D_x": (terms.D_x, paper.world_inertia(P, q)),
            "H_x": (terms.H_x, paper.world_bias(P, q, qd)),
            "dD_x/dt": (plant.task_inertia_time_derivative(q, qd),
                        paper.world_inertia_rate(P, q, qd)),
        }
        for key, (ours, closed) in pairs.items():
            worst[key] = max(worst.get(key, 0.0), rel_err(ours, closed))
    assert all(v <= RTOL for v in worst.values()), worst


def tip_frame_terms(task, q, qd):
    """Pinocchio's terms in the tip frame (LOCAL), rows x and z: the paper's own frame."""
    model, data, fid = task.model, task.data, task.frame_id
    J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)[[0, 2]]
    pin.computeJointJacobiansTimeVariation(model, data, q, qd)
    Jdot = pin.getFrameJacobianTimeVariation(model, data, fid, pin.LOCAL)[[0, 2]]
    M = task.mass_matrix(q)
    h = pin.nonLinearEffects(model, data, q, qd)
    D = np.linalg.inv(J @ np.linalg.solve(M, J.T))
    H = D @ (J @ np.linalg.solve(M, h) - Jdot @ qd)
    return J, D, H


def test_tip_frame_closed_form_matches_pinocchio(plant, states):
    worst = {"J": 0.0, "D_x": 0.0, "H_x": 0.0, "J^-T M J^-1": 0.0}
    for q, qd in states:
        J, D, H = tip_frame_terms(plant, q, qd)
        H_closed = paper.tip_velocity_terms(P, q, qd) + paper.tip_gravity(P, q)
        Jinv = np.linalg.inv(J)
        worst["J"] = max(worst["J"], rel_err(J, paper.tip_jacobian(P, q)))
        worst["D_x"] = max(worst["D_x"], rel_err(D, paper.tip_inertia(P, q)))
        worst["H_x"] = max(worst["H_x"], rel_err(H, H_closed))
        worst["J^-T M J^-1"] = max(worst["J^-T M J^-1"],
                                   rel_err(Jinv.T @ plant.mass_matrix(q) @ Jinv, D))
    assert all(v <= RTOL for v in worst.values()), worst


def test_tip_inertia_rate_eq63_matches_finite_differences(states):
    # d/dt along qd of the closed-form D_x,tip; step 1e-6 -> central-difference error ~1e-11
    eps = 1e-6
    for q, qd in states[:40]:
        fd = (paper.tip_inertia(P, q + eps * qd) - paper.tip_inertia(P, q - eps * qd)) / (2 * eps)
        assert rel_err(paper.tip_inertia_rate(P, q, qd), fd) < 1e-6


def test_printed_misprint_of_eq55_would_fail(plant):
    """The check can fail: the paper's printed D_x11 = m1 + m2/sin^2 q2 is far off."""
    q = np.array([0.4, 0.5])
    _, D, _ = tip_frame_terms(plant, q, np.zeros(2))
    printed = P.m1 + P.m2 / np.sin(q[1]) ** 2
    assert abs(D[0, 0] - printed) / D[0, 0] > 0.05


def test_inverse_kinematics_round_trip(rng):
    for _ in range(50):
        q = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(0.3, 2.8)])
        x = paper.forward_kinematics(P, q)
        back = paper.inverse_kinematics(P, x, elbow=1)
        assert np.allclose(paper.forward_kinematics(P, back), x, atol=1e-12)
    with pytest.raises(ValueError, match="out of reach"):
        paper.inverse_kinematics(P, np.array([3.0, 0.0]))
