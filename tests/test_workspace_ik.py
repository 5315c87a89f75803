"""The reference check's inverse kinematics: the extrapolated warm start follows the same
joint path as plain warm starts, to the tracking tolerance; the kernel's path is the Python
loop's."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from taskspace_fsmc import workspace
from taskspace_fsmc.errors import InvalidParameterError, JointLimitError, TrajectorySingularError
from taskspace_fsmc.limits import JointLimits
from taskspace_fsmc.references import Circle, PointToPoint, PoseReference
from taskspace_fsmc.robots import load_robot
from taskspace_fsmc.simulation import compiled
from taskspace_fsmc.workspace import PathEnd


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


# -- the compiled path against the Python reference ----------------------------------------

def _two_link():
    from taskspace_fsmc.paper import arm as paper

    robot = load_robot("two_link")
    start = np.array([1.2, 0.3])
    return robot.task_model(), paper.inverse_kinematics(paper.TRUE_PARAMETERS, start), start


def _paper_circle():
    from taskspace_fsmc.paper.scenario import PaperScenario

    scenario = PaperScenario()
    task = load_robot("two_link").task_model()
    return task, scenario.reference(), scenario.initial_state()[0], 60.0, 1e-2, False


def _near_stretched_line():
    task, q0, start = _two_link()
    goal = 1.79995 * np.array([np.cos(0.3), np.sin(0.3)])
    return task, PointToPoint(start, goal, duration=1.0), q0, 1.5, 1e-2, False


def _out_of_reach_line():
    """Beyond the 1.8 m reach at t ~ 0.6 s: the tracking loses it (no sigma bound given)."""
    task, q0, start = _two_link()
    return task, PointToPoint(start, np.array([2.5, 0.3]), duration=1.0), q0, 1.5, None, False


def _unreachable_start():
    task, q0, _ = _two_link()
    return task, Circle(np.array([3.0, 0.0]), 0.1, 2.0), q0, 1.0, 1e-2, False


def _elbow_limited():
    from taskspace_fsmc.model import TaskSpaceModel
    from taskspace_fsmc.paper.scenario import PaperScenario

    robot = load_robot("two_link")
    scenario = PaperScenario()
    q0, _ = scenario.initial_state()
    model = pin.Model(robot.model)
    model.upperPositionLimit = np.array([6.2832, q0[1] + 0.05])
    task = TaskSpaceModel(model, robot.frame, robot.task_axes)
    return task, scenario.reference(), q0, 4.0, 1e-2, True


def _ur5_pose_circle():
    """A 6-axis pose task (orientation rows too) on UR5, its home orientation held."""
    from taskspace_fsmc.model import TaskSpaceModel

    robot = load_robot("ur5")
    task = TaskSpaceModel(robot.model, robot.frame, ("x", "y", "z", "rx", "ry", "rz"))
    q0 = np.array(robot.home_q)
    pin.forwardKinematics(task.model, task.data, q0)
    pose = pin.updateFramePlacement(task.model, task.data, task.frame_id)
    circle = Circle(pose.translation + [0.0, 0.05, 0.0], 0.05, 2.0, plane=(1, 2),
                    phase=-np.pi / 2)
    return (task, PoseReference(circle, pose.rotation, task.axes), q0, 4.0, 1e-3, True)


PATHS = {"paper circle, 60 s": (_paper_circle, PathEnd.FOLLOWED),
         "near the stretched arm": (_near_stretched_line, PathEnd.SINGULAR),
         "out of reach": (_out_of_reach_line, PathEnd.LOST),
         "start far from the reference": (_unreachable_start, PathEnd.LOST),
         "elbow stop": (_elbow_limited, PathEnd.JOINT_LIMIT),
         "ur5 pose circle": (_ur5_pose_circle, PathEnd.FOLLOWED)}


@pytest.mark.skipif(not compiled.available(), reason="compiled kernel not built")
@pytest.mark.parametrize("case", list(PATHS))
def test_the_compiled_path_is_the_python_path(case):
    """Same end, same sample, same stop; q and sigma_min to 1e-9: the two take the same
    Gauss-Newton steps, differing only in the rounding of the 2 x 2 to 6 x 6 solves and the
    SVD (1e-16 relative), which the Newton iteration does not amplify."""
    setup, end = PATHS[case]
    task, reference, q0, duration, min_sv, with_limits = setup()
    times = np.append(np.arange(0.0, duration, max(1e-3, 0.02, duration / 2000)), duration)
    limits = JointLimits.from_model(task.model) if with_limits else None
    python = workspace.follow_path_python(task, reference, q0, times, min_sv, limits)
    kernel = workspace.follow_path_compiled(task, reference, q0, times, min_sv, limits)
    assert python.status == end  # the case tests what its name says
    assert (kernel.status, kernel.k, kernel.stop) == (python.status, python.k, python.stop)
    np.testing.assert_allclose(kernel.q, python.q, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(kernel.x, python.x)
    if np.isfinite(python.sigma_min):
        assert kernel.sigma_min == pytest.approx(python.sigma_min, rel=1e-9, abs=1e-12)
    if end == PathEnd.FOLLOWED:
        assert python.k == len(times)


@pytest.mark.skipif(not compiled.available(), reason="compiled kernel not built")
@pytest.mark.parametrize("case", ["near the stretched arm", "elbow stop"])
def test_both_engines_raise_the_same_error(case):
    task, reference, q0, duration, min_sv, with_limits = PATHS[case][0]()
    messages = []
    for engine in ("python", "compiled"):
        with pytest.raises((TrajectorySingularError, JointLimitError)) as info:
            workspace.check_reference(task, reference, q0, duration, 1e-3, min_sv,
                                      joint_limits=with_limits, engine=engine)
        messages.append((type(info.value), str(info.value), info.value.time))
    assert messages[0] == messages[1]


def test_an_unknown_engine_is_refused():
    task, reference, q0, duration, min_sv, _ = _near_stretched_line()
    with pytest.raises(InvalidParameterError, match="engine 'gpu' is not known"):
        workspace.check_singularities(task, reference, q0, duration, 1e-3, min_sv, engine="gpu")
