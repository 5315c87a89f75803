"""References: derivatives against finite differences, boundary conditions, validation."""

from __future__ import annotations

import numpy as np
import pytest

import taskspace_fsmc as tf

H = 1e-5  # central differences: truncation ~H^2 * |x'''| ~ 1e-9, round-off ~1e-16/H ~ 1e-11


def check_derivatives(ref, times):
    for t in times:
        s, sp, sm = ref.sample(t), ref.sample(t + H), ref.sample(t - H)
        assert np.allclose(s.xdot, (sp.x - sm.x) / (2 * H), atol=1e-7)
        assert np.allclose(s.xddot, (sp.xdot - sm.xdot) / (2 * H), atol=1e-6)


def test_circle():
    ref = tf.Circle([0.9, 0.9], 0.2, 4.0)
    check_derivatives(ref, np.linspace(0, 8, 17))
    xs = np.array([ref.sample(t).x for t in np.linspace(0, 4, 50)])
    assert np.allclose(np.linalg.norm(xs - [0.9, 0.9], axis=1), 0.2)


def test_point_to_point_minimum_jerk():
    ref = tf.PointToPoint([0.0, 0.0, 0.5], [0.3, -0.1, 0.5], duration=2.0, t0=0.5)
    check_derivatives(ref, np.linspace(0.6, 2.4, 10))
    for t in (0.0, 0.5, 2.5, 4.0):  # rest at both ends
        s = ref.sample(t)
        assert np.allclose(s.xdot, 0) and np.allclose(s.xddot, 0)
    assert np.allclose(ref.sample(1.5).x, [0.15, -0.05, 0.5])  # symmetric: half way at mid time
    assert np.allclose(ref.sample(9).x, [0.3, -0.1, 0.5])


def test_callable_reference_with_and_without_derivatives():
    full = tf.CallableReference(lambda t: (np.array([t**3, 1.0]), np.array([3 * t**2, 0.0]),
                                           np.array([6 * t, 0.0])))
    assert np.allclose(full.sample(2.0).xddot, [12, 0])
    positions = tf.CallableReference(lambda t: [np.sin(t), np.cos(2 * t)], h=1e-4)
    s = positions.sample(0.7)
    assert np.allclose(s.xdot, [np.cos(0.7), -2 * np.sin(1.4)], atol=1e-7)
    assert np.allclose(s.xddot, [-np.sin(0.7), -4 * np.cos(1.4)], atol=1e-4)


def test_bad_references():
    with pytest.raises(tf.InvalidParameterError, match="radius"):
        tf.Circle([0, 0], -1.0, 4.0)
    with pytest.raises(tf.InvalidParameterError, match="plane"):
        tf.Circle([0, 0], 1.0, 4.0, plane=(0, 2))
    with pytest.raises(tf.ShapeError, match="goal"):
        tf.PointToPoint([0, 0], [1, 1, 1], 1.0)
    with pytest.raises(tf.InvalidParameterError, match="duration"):
        tf.PointToPoint([0, 0], [1, 1], 0.0)
    with pytest.raises(tf.InvalidParameterError, match="callable"):
        tf.CallableReference(3.0)


def test_challenging_disturbance_profile():
    d = tf.ChallengingDisturbance()
    assert np.allclose(d(0.0), [5.0, 5.0 + 10.0])  # base + sinusoid (axis 2 shifted by pi/2)
    assert d(3.0)[0] == pytest.approx(5 + 15 + 10 * np.sin(2 * np.pi * 0.5 * 3.0))
    quiet = abs(d(6.99)[0] - (5 + 15 - 25 + 10 * np.sin(2 * np.pi * 0.5 * 6.99)))
    assert quiet < 1e-9
    burst = max(abs(d(t)[0] - (5 - 10 + 10 * np.sin(np.pi * t))) for t in np.linspace(7, 7.6, 601))
    assert 20 < burst <= 30
