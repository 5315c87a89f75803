"""The reference check's inverse kinematics: the extrapolated warm start follows the same
joint path as plain warm starts, to the tracking tolerance."""

from __future__ import annotations

import numpy as np
import pytest

from taskspace_fsmc import workspace
from taskspace_fsmc.references import Circle
from taskspace_fsmc.robots import load_robot


def _paths(task, reference, q0, times):
    """(extrapolated, plain) joint paths over ``times``, both from q0."""
    rest = np.zeros(task.nv)
    ahead, plain = [np.array(q0, dtype=float)], [np.array(q0, dtype=float)]
    previous = None
    for k, t in enumerate(times):
        ref = reference.sample(float(t))
        q, ok = workspace._track_ahead(task, ahead[-1], previous, ref, rest, 100 if k == 0 else 20)
        assert ok
        previous = ahead[-1] if k > 0 else None
        ahead.append(q)
        q, ok = workspace._track(task, plain[-1], ref, rest, 100 if k == 0 else 20)
        assert ok
        plain.append(q)
    return np.array(ahead), np.array(plain)


@pytest.mark.parametrize("radius, period", [(0.1, 4.0), (0.3, 1.0)])
def test_extrapolated_tracking_follows_the_plain_path(radius, period):
    robot = load_robot("two_link")
    task = robot.task_model()
    q0 = np.array(robot.home_q)
    x0 = task.measure(q0, np.zeros(2)).position[[0, 2]]
    reference = Circle(x0 - [radius, 0.0], radius, period)
    ahead, plain = _paths(task, reference, q0, np.arange(0.0, 8.0, 0.03))
    # both converge to |e| < 1e-7 m at each sample; J is well conditioned along this path
    assert np.abs(ahead - plain).max() < 1e-5
    assert np.abs(np.diff(ahead, axis=0)[1:]).max() > 1e-3  # the arm moved


def test_a_step_much_longer_than_the_last_falls_back_to_the_plain_warm_start():
    """After a near-standstill (a tiny last step) a long step is not taken from the
    extrapolation: the result is the plain warm start's, bit for bit."""
    robot = load_robot("two_link")
    task = robot.task_model()
    q = np.array(robot.home_q)
    rest = np.zeros(2)
    x = task.measure(q, rest).position[[0, 2]]
    reference = Circle(x - [0.1, 0.0], 0.1, 4.0)
    q1, _ = workspace._track(task, q, reference.sample(0.0), rest, 100)
    previous = q1 - 1e-6  # rad: the arm barely moved over the last step
    q2, ok = workspace._track_ahead(task, q1, previous, reference.sample(0.3), rest, 20)
    plain, _ = workspace._track(task, q1, reference.sample(0.3), rest, 20)
    assert ok and np.array_equal(q2, plain)
    # and where the step is as long as the last, the extrapolation is kept
    q3, ok = workspace._track_ahead(task, q1, q1 - 0.9 * (plain - q1), reference.sample(0.3),
                                    rest, 20)
    assert ok and not np.array_equal(q3, plain) and np.allclose(q3, plain, atol=1e-6)
