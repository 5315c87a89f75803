"""The simulator: integration accuracy, stop diagnostics, bad settings."""

from __future__ import annotations

import numpy as np
import pytest

import taskspace_fsmc as tf
from taskspace_fsmc.controllers.base import TaskSpaceController
from taskspace_fsmc.paper import arm as paper

GAINS = tf.FSMCGains(lam=[50, 100], K=[100, 200], A=[[90, 0], [0, 100]])


class ZeroTorque(TaskSpaceController):
    """Applies no torque: the arm falls freely (a passive double pendulum)."""

    name = "zero"

    def __init__(self, model):
        super().__init__(model, tf.PDGains(kp=[1, 1], kd=[1, 1]))

    def task_force(self, terms, e, edot, ref):
        return np.zeros_like(e), np.zeros_like(e), np.zeros_like(e)


class Exploding(ZeroTorque):
    name = "exploding"

    def task_force(self, terms, e, edot, ref):
        return np.full_like(e, 1e9), np.zeros_like(e), np.zeros_like(e)


def energy(plant, q, qd):
    M = plant.mass_matrix(q)
    x_masses = [paper.forward_kinematics(paper.TwoLinkParameters(1.0, 1e-12, 0, 0), q)[1],
                paper.forward_kinematics(paper.TRUE_PARAMETERS, q)[1]]
    return 0.5 * qd @ M @ qd + 9.8 * (10.0 * x_masses[0] + 8.0 * x_masses[1])


@pytest.mark.parametrize("integrator, tol", [("rk4", 1e-7), ("semi-implicit-euler", 5e-2)])
def test_passive_arm_conserves_energy(plant, integrator, tol):
    q0 = np.array([0.3, 1.2])
    ref = tf.Circle([0.9, 0.9], 0.1, 4.0)
    res = tf.simulate(plant, ZeroTorque(plant), ref, q0=q0, settings=tf.SimulationSettings(
        duration_s=1.0, dt_s=1e-3, integrator=integrator, max_error=10, min_singular_value=1e-6))
    E = np.array([energy(plant, q, qd) for q, qd in zip(res.q, res.qd, strict=True)])
    assert np.max(np.abs(E - E[0])) / (abs(E[0]) + 1) < tol


def test_rk4_is_fourth_order(plant):
    """Halving the step divides the error at t = 0.5 s by about 16 (fourth order)."""
    ref = tf.Circle([0.9, 0.9], 0.1, 4.0)
    q0 = np.array([0.3, 1.2])

    def final(dt, substeps):
        s = tf.SimulationSettings(duration_s=0.5, dt_s=dt, substeps=substeps, max_error=10,
                                  min_singular_value=1e-6)
        return tf.simulate(plant, ZeroTorque(plant), ref, q0=q0, settings=s).q[-1]

    exact = final(1e-3, 8)
    e1, e2 = np.abs(final(0.02, 1) - exact).max(), np.abs(final(0.01, 1) - exact).max()
    assert 10 < e1 / e2 < 22


def test_result_holds_every_series(plant, estimate):
    ref = tf.Circle([0.9, 0.9], 0.2, 4.0)
    q0 = paper.inverse_kinematics(paper.TRUE_PARAMETERS, ref.sample(0).x)
    res = tf.simulate(plant, tf.FuzzySlidingModeController(estimate, GAINS), ref,
                      tf.ConstantDisturbance([5, 5]), q0=q0,
                      settings=tf.SimulationSettings(duration_s=0.2))
    n = 201
    for name in ("t", "q", "qd", "x", "x_d", "e", "s", "F", "u", "disturbance"):
        arr = getattr(res, name)
        assert len(arr) == n and np.all(np.isfinite(arr)), name
    assert np.allclose(res.e, res.x - res.x_d)
    assert np.allclose(res.disturbance, 5.0)


def test_singular_trajectory_stops_with_diagnosis(plant, estimate):
    # a line that pulls the tip out to full reach (|x| = L1 + L2 = 1.8 m): sin q2 -> 0;
    # the pre-run check would refuse it (tests/test_errors.py), so this tests the run-time one
    ref = tf.PointToPoint([1.2, 0.3], [1.85, 0.0], duration=1.0)
    q0 = paper.inverse_kinematics(paper.TRUE_PARAMETERS, np.array([1.2, 0.3]))
    with pytest.raises(tf.SingularConfigurationError, match=r"singular configuration at t = ") \
            as info:
        tf.simulate(plant, tf.FuzzySlidingModeController(estimate, GAINS), ref, q0=q0,
                    settings=tf.SimulationSettings(duration_s=2.0, max_error=10,
                                                   check_reference=False))
    assert 0 < info.value.time < 2.0


def test_divergence_stops_with_diagnosis_not_nan(plant):
    ref = tf.Circle([0.9, 0.9], 0.1, 4.0)
    with pytest.raises(tf.SimulationDivergedError, match=r"diverged at t = .*") as info:
        tf.simulate(plant, Exploding(plant), ref, q0=np.array([0.3, 1.2]),
                    settings=tf.SimulationSettings(duration_s=1.0))
    assert info.value.time is not None
    assert isinstance(info.value, tf.SimulationError)


@pytest.mark.parametrize("kwargs, match", [
    (dict(duration_s=0), "duration_s"),
    (dict(duration_s=-1), "duration_s"),
    (dict(dt_s=0), "dt_s"),
    (dict(dt_s=np.nan), "dt_s"),
    (dict(dt_s=2.0, duration_s=1.0), "must not exceed"),
    (dict(substeps=0), "substeps"),
    (dict(substeps=1.5), "substeps"),
    (dict(integrator="euler"), "integrator"),
])
def test_bad_settings_raise(kwargs, match):
    with pytest.raises(tf.InvalidParameterError, match=match):
        tf.SimulationSettings(**kwargs)


def test_bad_initial_state_and_reference_shapes(plant, estimate):
    ctrl = tf.FuzzySlidingModeController(estimate, GAINS)
    ref = tf.Circle([0.9, 0.9], 0.2, 4.0)
    with pytest.raises(tf.ShapeError, match=r"q must have shape \(2,\)"):
        tf.simulate(plant, ctrl, ref, q0=np.zeros(3))
    with pytest.raises(tf.InvalidParameterError, match="finite"):
        tf.simulate(plant, ctrl, ref, q0=np.array([np.nan, 1.0]))
    with pytest.raises(tf.ShapeError, match="reference has 3 axes"):
        tf.simulate(plant, ctrl, tf.Circle([0.9, 0.0, 0.9], 0.2, 4.0), q0=np.array([0.3, 1.2]))
