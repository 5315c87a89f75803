"""Any arm: generated physics tests per robot, pose tasks, redundancy, singularities.

One generated case per URDF in robots/ and per listed example-robot-data arm. Tolerances as
in test_model.py (FD rtol 1e-6 with central steps of 1e-6; identities 1e-8 relative).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import taskspace_fsmc as tf
from taskspace_fsmc.robots import EXAMPLE_ROBOTS, ROBOTS_DIR

LOCAL_ROBOTS = sorted(p.name for p in ROBOTS_DIR.iterdir() if (p / "robot.json").is_file())
ALL_ROBOTS = LOCAL_ROBOTS + sorted(EXAMPLE_ROBOTS)
EPS = 1e-6


def random_state(task, rng, home=None, min_sigma=0.1):
    """Seeded state near ``home`` and at least min_sigma (m/rad) from singular."""
    home = np.zeros(task.nq) if home is None else home
    while True:
        q = home + rng.uniform(-0.8, 0.8, task.nq)
        if task.smallest_singular_value(task.jacobian(q)) >= min_sigma:
            return q, rng.normal(size=task.nv)


def rel(a, b):
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-9)


def tasks_of(name):
    robot = tf.load_robot(name)
    out = [robot.task_model()]
    if robot.nq >= 6:
        out.append(robot.task_model(axes="pose"))
    return robot, out


@pytest.mark.parametrize("name", ALL_ROBOTS)
def test_task_space_identity_against_forward_dynamics(name, rng):
    """D_x xddot + H_x = F for u = J^T F, with xddot from Pinocchio's ABA."""
    robot, tasks = tasks_of(name)
    for task in tasks:
        for _ in range(5):
            q, qd = random_state(task, rng, robot.home_q)
            terms = task.evaluate(q, qd)
            F = rng.normal(scale=10.0, size=task.n_axes)
            qdd = pin.aba(task.model, task.data, q, qd, terms.J.T @ F)
            assert terms.damping == 0
            assert rel(terms.D_x @ (terms.J @ qdd + terms.Jdot_qd) + terms.H_x, F) < 1e-8


@pytest.mark.parametrize("name", [n for n in ALL_ROBOTS if tf.load_robot(n).nq >= 6])
def test_pose_jacobian_and_rates_match_finite_differences(name, rng):
    robot = tf.load_robot(name)
    task = robot.task_model(axes="pose")
    for _ in range(4):
        q, qd = random_state(task, rng, robot.home_q)
        J = task.jacobian(q)
        R0 = task.orientation(q)
        p0 = task.position(q)[:3]
        for j in range(task.nv):
            dq = np.zeros(task.nv)
            dq[j] = EPS
            dp = (task.position(q + dq)[:3] - task.position(q - dq)[:3]) / (2 * EPS)
            # world angular velocity: log3(R(q + dq) R(q - dq)^T) / (2 eps)
            dw = pin.log3(task.orientation(q + dq) @ task.orientation(q - dq).T) / (2 * EPS)
            assert np.allclose(J[:3, j], dp, atol=1e-7), (j, J[:3, j], dp)
            assert np.allclose(J[3:, j], dw, atol=1e-7), (j, J[3:, j], dw)
        assert np.allclose(task.position(q)[:3], p0) and np.allclose(task.orientation(q), R0)
        terms = task.evaluate(q, qd)
        J_fd = (task.jacobian(q + EPS * qd) - task.jacobian(q - EPS * qd)) / (2 * EPS)
        assert rel(terms.Jdot_qd, J_fd @ qd) < 1e-6
        D_fd = (task.evaluate(q + EPS * qd, qd).D_x - task.evaluate(q - EPS * qd, qd).D_x) / (
            2 * EPS)
        assert rel(task.task_inertia_time_derivative(q, qd), D_fd) < 1e-6


def test_axis_mask_selects_rows():
    task = tf.load_robot("ur5").task_model(axes="x,z,rz")
    full = tf.load_robot("ur5").task_model(axes="pose")
    q = np.array([0.1, -1.2, 1.5, -1.9, -1.57, 0.3])
    assert task.axes == ("x", "z", "rz")
    assert np.allclose(task.jacobian(q), full.jacobian(q)[[0, 2, 5]])


@pytest.mark.parametrize("name", ["panda", "xarm7"])
def test_null_space_torque_does_not_accelerate_the_task(name, rng):
    robot = tf.load_robot(name)
    task = robot.task_model()
    ctrl = tf.FuzzySlidingModeController(
        task, tf.FSMCGains(lam=[20] * 3, K=[10] * 3, A=[30] * 3),
        posture=tf.PostureGains(kp=50, kd=10, posture=robot.home_q))
    for _ in range(10):
        q, qd = random_state(task, rng, robot.home_q)
        terms = task.evaluate(q, qd)
        tau_null = ctrl.null_space_torque(terms, q, qd)
        assert np.linalg.norm(tau_null) > 1e-3
        task_acc = terms.J @ np.linalg.solve(terms.M, tau_null)
        assert np.max(np.abs(task_acc)) < 1e-10 * max(1.0, np.max(np.abs(tau_null)))


def test_damped_inversion_is_continuous_and_bounded():
    task = tf.load_robot("two_link").task_model()
    threshold = task.damping_threshold
    # sigma_min shrinks as q2 -> 0: find q2 at the threshold by bisection
    lo, hi = 1e-6, 0.5
    sig = lambda q2: task.smallest_singular_value(task.jacobian(np.array([0.3, q2])))  # noqa
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if sig(mid) < threshold else (lo, mid)
    D = lambda q2: task.evaluate(np.array([0.3, q2]), np.zeros(2))  # noqa: E731
    below, above = D(lo - 1e-9), D(hi + 1e-9)
    assert below.damping > 0 and above.damping == 0
    # no jump across the threshold: the difference shrinks with the distance to it
    gap_small = rel(below.D_x, above.D_x)
    gap_large = rel(D(lo - 1e-6).D_x, D(hi + 1e-6).D_x)
    assert gap_small < 1e-3 and gap_small < gap_large / 100
    at_singularity = D(0.0)
    assert np.all(np.isfinite(at_singularity.D_x)) and at_singularity.damping > 0
    assert np.max(np.abs(at_singularity.D_x)) < 1e5


def test_trajectory_through_singularity_completes_bounded_with_damping_recorded(plant, estimate):
    from taskspace_fsmc.paper import arm as paper

    ref = tf.PointToPoint([1.2, 0.3], [1.85, 0.0], duration=1.0)
    q0 = paper.inverse_kinematics(paper.TRUE_PARAMETERS, np.array([1.2, 0.3]))
    ctrl = tf.FuzzySlidingModeController(
        estimate, tf.FSMCGains(lam=[50, 100], K=[100, 200], A=[[90, 0], [0, 100]]),
        torque_limit=2000)
    # the line ends beyond reach, which the pre-run check refuses: this tests the damping
    res = tf.simulate(plant, ctrl, ref, q0=q0, settings=tf.SimulationSettings(
        duration_s=2.0, max_error=10, min_singular_value=None, check_reference=False))
    assert res.sigma_min.min() < 0.005
    assert res.damped_steps > 0 and np.all(res.damping[res.damping > 0] > 0)
    assert np.all(np.isfinite(res.u)) and np.abs(res.u).max() <= 2000
    assert np.all(np.isfinite(res.lambda_condition))


@pytest.mark.parametrize("name", ["panda", "ur5"])
@pytest.mark.parametrize("task", ["position", "pose"])
def test_fsmc_tracks_a_10cm_circle_with_10pct_mass_error(name, task):
    """The issue's acceptance case: 10 cm circle, estimate 10 % heavy, 5 N disturbance."""
    from taskspace_fsmc.experiment import ExperimentSpec, effort_report, run_experiment

    spec = ExperimentSpec(robot=name, task=task, duration_s=4.0,
                          perturbation=tf.ModelPerturbation(mass_scale=1.1))
    out = run_experiment(spec)
    m = out.metrics
    assert m.position_axes == [a for a in out.result.axes if a in "xyz"]
    assert max(m.max_abs_error_after_settling_m) < 2e-3
    assert effort_report(out)["within_limits"]
    assert max(m.chattering_index) < 0.1  # N m; SMC's sgn switching gives hundreds
    if task == "pose":
        assert len(m.max_abs_error_after_settling_rad) == 3
        assert max(m.max_abs_error_after_settling_rad) < 0.01
