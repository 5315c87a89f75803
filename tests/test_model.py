"""Task-space model against finite differences and against Pinocchio's forward dynamics.

Finite differences use central steps eps = 1e-6 along qd, whose truncation error is about
eps^2 |d3| ~ 1e-12 and round-off about 1e-16 / eps ~ 1e-10 relative: hence rtol 1e-6, far
below any real modelling mistake (which shows at 1e-2 and above).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from taskspace_fsmc.robots import load_robot

ROBOTS = ["two_link", "ur5", "panda"]
EPS = 1e-6
FD_RTOL = 1e-6


def random_state(task, rng, min_sigma=0.1):
    """A seeded state at least min_sigma (m/rad) away from singular: no damping acts there."""
    model = task.model
    lower = np.where(np.isfinite(model.lowerPositionLimit), model.lowerPositionLimit, -np.pi)
    upper = np.where(np.isfinite(model.upperPositionLimit), model.upperPositionLimit, np.pi)
    while True:
        q = rng.uniform(np.maximum(lower, -3), np.minimum(upper, 3))
        if task.smallest_singular_value(task.jacobian(q)) >= min_sigma:
            return q, rng.normal(size=model.nv)


def rel(a, b):
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-9)


@pytest.fixture(params=ROBOTS)
def task(request):
    return load_robot(request.param).task_model()


def test_jacobian_matches_finite_differences_of_position(task, rng):
    for _ in range(10):
        q, _ = random_state(task, rng)
        J = task.jacobian(q)
        cols = []
        for j in range(task.nv):
            dq = np.zeros(task.nv)
            dq[j] = EPS
            cols.append((task.position(q + dq) - task.position(q - dq)) / (2 * EPS))
        assert rel(J, np.array(cols).T) < FD_RTOL


def test_jdot_qd_and_dDx_dt_match_finite_differences(task, rng):
    for _ in range(10):
        q, qd = random_state(task, rng)
        terms = task.evaluate(q, qd)
        J_fd = (task.jacobian(q + EPS * qd) - task.jacobian(q - EPS * qd)) / (2 * EPS)
        assert rel(terms.Jdot_qd, J_fd @ qd) < FD_RTOL
        assert rel(task.jacobian_time_derivative(q, qd), J_fd) < FD_RTOL
        D_fd = (task.evaluate(q + EPS * qd, qd).D_x - task.evaluate(q - EPS * qd, qd).D_x) / (
            2 * EPS)
        assert rel(task.task_inertia_time_derivative(q, qd), D_fd) < FD_RTOL


def test_task_space_identity_against_aba(task, rng):
    """D_x xddot + H_x = D_x J M^-1 u, with xddot from Pinocchio's ABA; = F when u = J^T F."""
    for _ in range(20):
        q, qd = random_state(task, rng)
        u = rng.normal(scale=20.0, size=task.nv)
        terms = task.evaluate(q, qd)
        qdd = pin.aba(task.model, task.data, q, qd, u)
        xddot = terms.J @ qdd + terms.Jdot_qd
        lhs = terms.D_x @ xddot + terms.H_x
        assert rel(lhs, terms.D_x @ (terms.Minv_JT.T @ u)) < 1e-9
        F = rng.normal(scale=20.0, size=task.n_axes)
        qdd = pin.aba(task.model, task.data, q, qd, terms.J.T @ F)
        assert rel(terms.D_x @ (terms.J @ qdd + terms.Jdot_qd) + terms.H_x, F) < 1e-8


def test_square_jacobian_gives_classical_task_inertia(plant, rng):
    for _ in range(20):
        q = np.array([rng.uniform(-3, 3), rng.uniform(0.3, 2.8)])
        terms = plant.evaluate(q, np.zeros(2))
        Jinv = np.linalg.inv(terms.J)
        assert rel(terms.D_x, Jinv.T @ terms.M @ Jinv) < 1e-12


def test_mass_matrix_is_symmetric_positive_definite(task, rng):
    q, _ = random_state(task, rng)
    M = task.mass_matrix(q)
    assert np.allclose(M, M.T, atol=0)
    assert np.linalg.eigvalsh(M).min() > 0


def test_results_do_not_alias_pinocchio_buffers(task, rng):
    """forward_dynamics and jacobian return no copy of their own (speed): what they return
    must still be a new array per call, not a view of Pinocchio's Data that the next call
    overwrites (the Python engine keeps both across RK4 stages)."""
    q1, qd1 = random_state(task, rng)
    q2, qd2 = random_state(task, rng)
    tau = rng.normal(size=task.nv)
    a1, J1 = task.forward_dynamics(q1, qd1, tau), task.jacobian(q1)
    kept_a, kept_J = a1.copy(), J1.copy()
    task.forward_dynamics(q2, qd2, -tau)
    task.jacobian(q2)
    assert np.array_equal(a1, kept_a) and np.array_equal(J1, kept_J)
    assert not np.shares_memory(a1, task.data.ddq)
