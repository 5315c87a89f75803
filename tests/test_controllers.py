"""Controllers: the laws as written, the gain validation, the limits."""

from __future__ import annotations

import numpy as np
import pytest

import taskspace_fsmc as tf
from taskspace_fsmc.fuzzy import tsk_output
from taskspace_fsmc.references import ReferenceSample

TABLE_II = dict(lam=[50, 100], K=[100, 200], A=[[90, 0], [0, 100]])


def sample_state(rng, plant):
    q = np.array([0.3, 1.2]) + rng.normal(scale=0.1, size=2)
    qd = rng.normal(size=2)
    meas = plant.measure(q, qd)
    x, xdot = plant.kinematics(q, qd)
    ref = ReferenceSample(x + rng.normal(scale=0.01, size=2), xdot + rng.normal(scale=0.1, size=2),
                          rng.normal(size=2))
    return q, qd, meas, x, xdot, ref


def test_smc_law_eq19_20(plant, estimate, rng):
    ctrl = tf.SlidingModeController(estimate, tf.SlidingGains(**TABLE_II))
    q, qd, meas, x, xdot, ref = sample_state(rng, plant)
    cmd = ctrl.compute(q, qd, meas, ref)
    g = ctrl.gains
    e, edot = x - ref.x, xdot - ref.xdot
    s = edot + g.lam * e
    terms = estimate.evaluate(q, qd)
    F_hat = terms.D_x @ (ref.xddot - g.lam * edot) + terms.H_x
    F = F_hat - g.K * np.sign(s) - g.A @ s
    assert np.allclose(cmd.s, s) and np.allclose(cmd.F, F) and np.allclose(cmd.u, terms.J.T @ F)


def test_fsmc_equals_two_rule_tsk_inference(plant, estimate, rng):
    gains = tf.FSMCGains(**TABLE_II, gamma1=0.2783, gamma2=0.2621)
    ctrl = tf.FuzzySlidingModeController(estimate, gains)
    for _ in range(20):
        q, qd, meas, x, xdot, ref = sample_state(rng, plant)
        cmd = ctrl.compute(q, qd, meas, ref)
        F_p = cmd.F_hat + gains.K - gains.A @ cmd.s
        F_n = cmd.F_hat - gains.K - gains.A @ cmd.s
        assert np.allclose(cmd.F, tsk_output(cmd.s, F_p, F_n, 0.2783, 0.2621), atol=1e-9)


def test_fsmc_reduces_to_smc_outside_the_boundary_layer(plant, estimate, rng):
    smc = tf.SlidingModeController(estimate, tf.SlidingGains(**TABLE_II))
    fsmc = tf.FuzzySlidingModeController(estimate, tf.FSMCGains(**TABLE_II, gamma1=1e-3,
                                                                    gamma2=1e-3))
    q, qd, meas, x, xdot, ref = sample_state(rng, plant)
    a, b = smc.compute(q, qd, meas, ref), fsmc.compute(q, qd, meas, ref)
    assert np.all(np.abs(a.s) > 1e-3)
    assert np.allclose(a.u, b.u)


def test_boundary_layer_and_ct_pd(plant, estimate, rng):
    q, qd, meas, x, xdot, ref = sample_state(rng, plant)
    bl = tf.BoundaryLayerSMC(estimate, tf.BoundaryLayerGains(**TABLE_II, phi=1e6))
    cmd = bl.compute(q, qd, meas, ref)
    assert np.allclose(cmd.F, cmd.F_hat - bl.gains.K * cmd.s / 1e6 - bl.gains.A @ cmd.s)
    pd = tf.ComputedTorquePD(estimate, tf.PDGains(kp=[400, 400], kd=[40, 40]))
    cmd = pd.compute(q, qd, meas, ref)
    terms = estimate.evaluate(q, qd)
    xdd = ref.xddot - 40 * (xdot - ref.xdot) - 400 * (x - ref.x)
    assert np.allclose(cmd.F, terms.D_x @ xdd + terms.H_x)


def test_torque_and_force_limits_clip(plant, estimate, rng):
    q, qd, meas, x, xdot, ref = sample_state(rng, plant)
    ctrl = tf.SlidingModeController(estimate, tf.SlidingGains(**TABLE_II), torque_limit=[5, 3])
    cmd = ctrl.compute(q, qd, meas, ref)
    assert np.all(np.abs(cmd.u) <= [5, 3])
    ctrl = tf.SlidingModeController(estimate, tf.SlidingGains(**TABLE_II), force_limit=1.0)
    assert np.all(np.abs(ctrl.compute(q, qd, meas, ref).F) <= 1.0)
    with pytest.raises(tf.InvalidParameterError, match="torque_limit"):
        tf.SlidingModeController(estimate, tf.SlidingGains(**TABLE_II), torque_limit=[5, -1])
    with pytest.raises(tf.ShapeError, match=r"torque_limit.*\(2,\)"):
        tf.SlidingModeController(estimate, tf.SlidingGains(**TABLE_II), torque_limit=[5, 1, 1])


@pytest.mark.parametrize("bad, match", [
    (dict(lam=[50, -1]), "lam"),
    (dict(lam=[50, 0]), "lam"),
    (dict(K=[100, 0]), "K"),
    (dict(K=[100, np.nan]), "K"),
    (dict(K=[100, 200, 300]), r"K must have shape \(2,\)"),
    (dict(A=[[90, 0], [0, -1]]), "positive definite"),
    (dict(A=[[1, 5], [5, 1]]), "positive definite"),
    (dict(A=[[90, 0, 0], [0, 100, 0]]), r"A must have shape \(2, 2\)"),
])
def test_invalid_sliding_gains_raise_named_errors(bad, match):
    with pytest.raises(tf.InvalidParameterError, match=match):
        tf.SlidingGains(**{**TABLE_II, **bad})


@pytest.mark.parametrize("name", ["gamma1", "gamma2"])
@pytest.mark.parametrize("value", [0.0, -0.5, np.inf])
def test_invalid_gammas(name, value):
    with pytest.raises(tf.InvalidParameterError, match=name):
        tf.FSMCGains(**TABLE_II, **{name: value})


def test_gains_errors_are_value_errors_and_shape_checked_against_task(estimate):
    with pytest.raises(ValueError):
        tf.PDGains(kp=[1, 1], kd=[1, 0])
    with pytest.raises(tf.ShapeError, match="3 axes"):
        tf.SlidingModeController(estimate, tf.SlidingGains(lam=[1, 1, 1], K=[1, 1, 1],
                                                           A=[1, 1, 1]))
    with pytest.raises(tf.InvalidParameterError, match="unknown gain names"):
        tf.FSMCGains.from_dict({**TABLE_II, "gama1": 0.5})


def test_gains_round_trip_through_dict():
    g = tf.FSMCGains(**TABLE_II, gamma1=0.3, gamma2=0.4)
    back = tf.FSMCGains.from_dict(g.to_dict())
    assert back.to_dict() == g.to_dict()
    assert np.array_equal(tf.SlidingGains(lam=[1, 2], K=[3, 4], A=[5, 6]).A, np.diag([5, 6]))
