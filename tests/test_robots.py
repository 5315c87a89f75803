"""Loading robots by name, path and example-robot-data name; errors name what is allowed."""

from __future__ import annotations

import numpy as np
import pytest

import taskspace_fsmc as tf
from taskspace_fsmc.robots import ROBOTS_DIR


def test_two_link_true_and_estimated_parameters():
    true, est = tf.load_robot("two_link"), tf.load_robot("two_link", estimated=True)
    assert true.nq == est.nq == 2
    masses = lambda r: [r.model.inertias[i].mass for i in (1, 2)]  # noqa: E731
    assert masses(true) == [10.0, 8.0] and masses(est) == [9.5, 7.5]
    assert np.allclose(true.model.gravity.linear, [0, 0, -9.8])
    assert np.allclose(true.task_model().position(np.zeros(2)), [1.8, 0.0])
    assert np.allclose(est.task_model().position(np.zeros(2)), [2.0, 0.0])
    assert np.allclose(true.task_model().position(np.array([np.pi / 2, 0])), [0, 1.8])


@pytest.mark.parametrize("name, nq", [("ur5", 6), ("panda", 7), ("xarm7", 7)])
def test_example_robot_data_arms(name, nq):
    robot = tf.load_robot(name)
    assert robot.nq == nq
    task = robot.task_model()
    assert task.n_axes == 3 and np.all(np.isfinite(task.position(robot.home_q)))


def test_load_by_path(tmp_path):
    robot = tf.load_robot(str(ROBOTS_DIR / "two_link" / "two_link.urdf"), frame="tip")
    assert robot.nq == 2 and robot.frame == "tip"


def test_unknown_robot_lists_known_names():
    with pytest.raises(tf.RobotNotFoundError, match="two_link.*ur5"):
        tf.load_robot("not_a_robot")


def test_unknown_frame_lists_frames():
    with pytest.raises(tf.FrameNotFoundError, match="frames that exist: .*tip"):
        tf.load_robot("two_link", frame="hand")
    with pytest.raises(KeyError):
        tf.load_robot("two_link").task_model("hand")


def test_malformed_and_missing_urdf(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'><joint></robot>")
    with pytest.raises(tf.UrdfError, match="cannot parse URDF"):
        tf.load_robot(str(bad))
    with pytest.raises(tf.UrdfError, match="not found"):
        tf.load_robot(str(tmp_path / "missing.urdf"))


def test_estimated_needs_a_shipped_estimate():
    with pytest.raises(tf.InvalidParameterError, match="estimated"):
        tf.load_robot("ur5", estimated=True)


def test_task_with_more_axes_than_joints():
    with pytest.raises(tf.InvalidParameterError, match="only 2 joints"):
        tf.load_robot("two_link").task_model(axes="xyz")
    with pytest.raises(tf.InvalidParameterError, match="distinct names"):
        tf.load_robot("two_link").task_model(axes="xw")
