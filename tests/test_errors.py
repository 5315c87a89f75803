"""Every user error of issue #7 point 1, through the API and through the command line.

One table per route. API rows: a call, the exception class it must raise, and fragments the
message must hold: what was wrong (the bad value) and what is allowed. CLI rows: arguments
that must exit with status 2 and exactly one line on stderr (file-descriptor level, so
native code printing to stderr would fail the test), holding the fragments and no traceback.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_checks import assert_refused_in_one_line

import taskspace_fsmc as tf
from taskspace_fsmc.cli import main
from taskspace_fsmc.paper import arm as paper
from taskspace_fsmc.robots import ROBOTS_DIR, load_robot

TWO_LINK_URDF = (ROBOTS_DIR / "two_link" / "two_link.urdf").read_text()
GAINS = dict(lam=[50, 100], K=[100, 200], A=[[90, 0], [0, 100]])
# sigma_min(J) of the two-link arm is 0.006 (< 0.01) 0.05 mm inside its full reach of 1.8 m
NEAR_STRETCHED = 1.79995 * np.array([np.cos(0.3), np.sin(0.3)])
START = np.array([1.2, 0.3])


def urdf_variant(old: str, new: str, count: int = 1) -> str:
    assert old in TWO_LINK_URDF, old  # the edit must apply, or the row tests nothing
    return TWO_LINK_URDF.replace(old, new, count)


URDFS = {
    "truncated.urdf": TWO_LINK_URDF[:700],
    "not_numeric.urdf": urdf_variant('value="10.0"', 'value="abc"'),
    "nan_mass.urdf": urdf_variant('value="10.0"', 'value="nan"'),
    "bad_origin.urdf": urdf_variant('<origin xyz="1.0 0 0" rpy="0 0 0"/>\n    <axis',
                                    '<origin xyz="1.0 0" rpy="0 0 0"/>\n    <axis'),
    "unknown_parent.urdf": urdf_variant('<parent link="link1"/>', '<parent link="nolink"/>'),
    "bad_joint_type.urdf": urdf_variant('type="revolute"', 'type="hinge"'),
    # passes the text check; Pinocchio's parser rejects it (safety_controller needs k_velocity)
    "parser_only.urdf": urdf_variant('<axis xyz="0 -1 0"/>',
                                     '<axis xyz="0 -1 0"/><safety_controller/>'),
    "fixed_only.urdf": '<robot name="r"><link name="a"/><link name="b"/><joint name="j" '
                       'type="fixed"><parent link="a"/><child link="b"/></joint></robot>',
}


@pytest.fixture()
def files(tmp_path):
    """The bad URDFs, gains, uncertainty and trajectory files the tables refer to."""
    for name, text in URDFS.items():
        (tmp_path / name).write_text(text)

    def gains(name, data):
        (tmp_path / name).write_text(json.dumps(data))

    gains("negative_K.json", {"controller": "fsmc", "gains": {**GAINS, "K": [-1, 200]}})
    gains("not_pd_A.json", {"controller": "fsmc", "gains": {**GAINS, "A": [[1, 0], [0, -1]]}})
    gains("text_lam.json", {"controller": "fsmc", "gains": {**GAINS, "lam": "abc"}})
    gains("no_K.json", {"controller": "fsmc", "gains": {"lam": [1, 1], "A": [1, 1]}})
    gains("list.json", [1, 2, 3])
    gains("huge_K.json", {"controller": "fsmc", "gains": {**GAINS, "K": [1e9, 1e9]}})
    gains("nan_gamma.json", {"controller": "fsmc", "gains": {**GAINS, "gamma1": float("nan")}})
    (tmp_path / "text_mass.json").write_text(json.dumps({"model": {"mass_scale": "heavy"}}))
    (tmp_path / "bad_delay.json").write_text(json.dumps({"plant": {"delay_steps": 1.5}}))
    t = np.linspace(0.0, 1.0, 11)
    q_home = load_robot("two_link").home_q
    p0 = load_robot("two_link").task_model().position(q_home)
    line = p0 + np.outer(t, NEAR_STRETCHED - p0)  # from the home tip to near full reach
    np.savetxt(tmp_path / "to_singular.csv", np.column_stack([t, line]), delimiter=",")
    (tmp_path / "not_numbers.csv").write_text("t,x,z\n0,a,b\n1,c,d\n")
    return tmp_path


def two_link_setup():
    plant = load_robot("two_link").task_model()
    estimate = load_robot("two_link", estimated=True).task_model()
    return plant, tf.FuzzySlidingModeController(estimate, tf.FSMCGains(**GAINS))


def run_line(goal, settings=None, controller=None):
    """Simulate a minimum-jerk line on the two-link arm from START to ``goal``."""
    plant, default = two_link_setup()
    q0 = paper.inverse_kinematics(paper.TRUE_PARAMETERS, START)
    tf.simulate(plant, controller or default, tf.PointToPoint(START, goal, duration=1.0),
                q0=q0, settings=settings or tf.SimulationSettings(duration_s=1.5))


def huge_gain_run():
    plant, _ = two_link_setup()
    ctrl = tf.FuzzySlidingModeController(plant, tf.FSMCGains(lam=[50, 100], K=[1e9, 1e9],
                                                             A=[1, 1]))
    # an ideal plant: the URDF's 2000 N m effort limit would saturate the torque and stop it
    run_line(START + [0.05, 0.0], controller=ctrl,
             settings=tf.SimulationSettings(duration_s=1.5, ideal_plant=True))


def circle_run(**circle):
    plant, ctrl = two_link_setup()
    tf.simulate(plant, ctrl, tf.Circle(**circle), q0=np.array([0.3, 1.2]),
                settings=tf.SimulationSettings(duration_s=0.5))


API_CASES = {
    # missing or malformed URDF: the parser's message and the line kept
    "urdf missing": (lambda d: load_robot(d / "missing.urdf"), tf.UrdfError,
                     ["missing.urdf", "does not exist", "pass the path of a .urdf"]),
    "urdf is a folder": (lambda d: load_robot(d.as_posix() + "/"), tf.RobotNotFoundError,
                         ["no robot named", "Known names", "two_link"]),
    "urdf truncated": (lambda d: load_robot(d / "truncated.urdf"), tf.UrdfError,
                       ["line 14, column 5", "unclosed token", "well-formed XML"]),
    "urdf not numeric": (lambda d: load_robot(d / "not_numeric.urdf"), tf.UrdfError,
                         ["line 19", "link 'link1'", "value='abc'", "one finite number"]),
    "urdf nan": (lambda d: load_robot(d / "nan_mass.urdf"), tf.UrdfError,
                 ["line 19", "value='nan'", "not finite"]),
    "urdf vector length": (lambda d: load_robot(d / "bad_origin.urdf"), tf.UrdfError,
                           ["line 26", "xyz='1.0 0'", "3 finite numbers"]),
    "urdf unknown link": (lambda d: load_robot(d / "unknown_parent.urdf"), tf.UrdfError,
                          ["line 24", "'nolink' is not defined", "links that exist: base_link"]),
    "urdf joint type": (lambda d: load_robot(d / "bad_joint_type.urdf"), tf.UrdfError,
                        ["line 9", "'hinge'", "allowed: revolute, continuous"]),
    "urdf parser only": (lambda d: load_robot(d / "parser_only.urdf"), tf.UrdfError,
                         ["line 9", "no k_velocity", "joint [joint1]", "Pinocchio's URDF parser"]),
    "urdf nothing moves": (lambda d: load_robot(d / "fixed_only.urdf"), tf.UrdfError,
                           ["no joint that moves", "at least one revolute"]),
    "unknown robot": (lambda d: load_robot("nowhere"), tf.RobotNotFoundError,
                      ["'nowhere'", "Known names: two_link", "ur5"]),
    "no estimate": (lambda d: load_robot("ur5", estimated=True), tf.InvalidParameterError,
                    ["'ur5' ships no estimated model", "two_link"]),
    # unknown frame: the frames that exist listed
    "unknown frame": (lambda d: load_robot("two_link", frame="hand"), tf.FrameNotFoundError,
                      ["'hand'", "frames that exist", "link2", "tip"]),
    "unknown frame (task)": (lambda d: load_robot("ur5").task_model("hand"),
                             tf.FrameNotFoundError, ["'hand'", "frames that exist", "tool0"]),
    # more axes than joints; bad axis names
    "axes > joints": (lambda d: load_robot("two_link").task_model(axes="xyz"),
                      tf.InvalidParameterError, ["3 axes", "only 2 joints", "at most 2 axes"]),
    "pose on 2 joints": (lambda d: load_robot("two_link").task_model(axes="pose"),
                         tf.InvalidParameterError, ["6 axes", "only 2 joints"]),
    "axis name": (lambda d: load_robot("two_link").task_model(axes="xq"),
                  tf.InvalidParameterError, ["'xq'", "distinct names among x, y, z, rx"]),
    # shapes
    "q shape": (lambda d: load_robot("two_link").task_model().check_state(np.zeros(3)),
                tf.ShapeError, ["q must have shape (2,)", "got (3,)"]),
    "qd shape": (lambda d: load_robot("ur5").task_model().check_state(np.zeros(6), np.zeros(2)),
                 tf.ShapeError, ["qd must have shape (6,)", "got (2,)"]),
    "gain shape": (lambda d: tf.SlidingGains(lam=[1, 1], K=[1, 1, 1], A=[1, 1]), tf.ShapeError,
                   ["K must have shape (2,)", "got (3,)"]),
    "A shape": (lambda d: tf.SlidingGains(lam=[1, 1], K=[1, 1], A=np.eye(3)), tf.ShapeError,
                ["A must have shape (2, 2)", "(2,) for a diagonal", "got (3, 3)"]),
    "gains vs task": (lambda d: tf.FuzzySlidingModeController(
        load_robot("ur5").task_model(), tf.FSMCGains(**GAINS)), tf.ShapeError,
        ["FSMCGains has 2 axes", "has 3"]),
    "reference vs task": (lambda d: circle_run(center=[0.9, 0.0, 0.9], radius=0.1, period=4),
                          tf.ShapeError, ["reference has 3 axes", "('x', 'z') has 2"]),
    # non-finite numbers in states, gains, references, disturbances, uncertainty
    "q nan": (lambda d: load_robot("two_link").task_model().check_state(np.array([np.nan, 1])),
              tf.InvalidParameterError, ["q must be finite", "nan"]),
    "qd inf": (lambda d: load_robot("two_link").task_model().check_state(
        np.zeros(2), np.array([0, np.inf])), tf.InvalidParameterError, ["qd must be finite"]),
    "gain nan": (lambda d: tf.FSMCGains(**{**GAINS, "K": [np.nan, 1]}),
                 tf.InvalidParameterError, ["K must be finite and > 0", "nan"]),
    "A inf": (lambda d: tf.SlidingGains(lam=[1, 1], K=[1, 1], A=[np.inf, 1]),
              tf.InvalidParameterError, ["A must be finite", "inf"]),
    "gain text": (lambda d: tf.FSMCGains(**{**GAINS, "lam": "fast"}), tf.InvalidParameterError,
                  ["lam must be a number or an array of numbers", "'fast'"]),
    "circle center nan": (lambda d: tf.Circle([np.nan, 0.9], 0.1, 4.0),
                          tf.InvalidParameterError, ["center must be finite", "nan"]),
    "circle radius inf": (lambda d: tf.Circle([0.9, 0.9], np.inf, 4.0),
                          tf.InvalidParameterError, ["radius must be finite", "inf"]),
    "circle period 0": (lambda d: tf.Circle([0.9, 0.9], 0.1, 0.0), tf.InvalidParameterError,
                        ["radius and period must be finite and > 0", "period=0"]),
    "line goal inf": (lambda d: tf.PointToPoint([0, 0], [np.inf, 0], 1.0),
                      tf.InvalidParameterError, ["goal must be finite", "inf"]),
    "line duration nan": (lambda d: tf.PointToPoint([0, 0], [1, 0], np.nan),
                          tf.InvalidParameterError, ["duration must be finite", "nan"]),
    "callable ref nan": (lambda d: tf.CallableReference(lambda t: (
        np.array([np.nan, 0.0]), np.zeros(2), np.zeros(2))).sample(0.0),
        tf.InvalidParameterError, ["x_d must be finite", "nan"]),
    "disturbance nan": (lambda d: tf.ConstantDisturbance([np.nan, 1.0]),
                        tf.InvalidParameterError, ["value must be a finite vector", "nan"]),
    "uncertainty nan": (lambda d: tf.ModelPerturbation(mass_scale=np.nan),
                        tf.InvalidParameterError, ["mass_scale must be finite and > 0", "nan"]),
    "uncertainty text": (lambda d: tf.ModelPerturbation.from_dict({"mass_scale": "heavy"}),
                         tf.InvalidParameterError, ["mass_scale must be a number", "'heavy'"]),
    "uncertainty not a dict": (lambda d: tf.PlantEffects.from_dict([1]),
                               tf.InvalidParameterError, ["JSON object", "viscous", "list"]),
    # dt and duration
    "dt 0": (lambda d: tf.SimulationSettings(dt_s=0), tf.InvalidParameterError,
             ["dt_s must be finite and > 0", "got 0"]),
    "dt nan": (lambda d: tf.SimulationSettings(dt_s=np.nan), tf.InvalidParameterError,
               ["dt_s must be finite and > 0", "nan"]),
    "duration -1": (lambda d: tf.SimulationSettings(duration_s=-1), tf.InvalidParameterError,
                    ["duration_s must be finite and > 0", "got -1"]),
    "duration text": (lambda d: tf.SimulationSettings(duration_s="10"), tf.InvalidParameterError,
                      ["duration_s must be a number", "'10'"]),
    "dt > duration": (lambda d: tf.SimulationSettings(dt_s=2.0, duration_s=1.0),
                      tf.InvalidParameterError, ["dt_s (2.0 s) must not exceed duration_s"]),
    "experiment dt 0": (lambda d: _spec(dt_s=0.0), tf.InvalidParameterError,
                        ["dt_s must be finite and > 0", "got 0.0"]),
    "experiment duration inf": (lambda d: _spec(duration_s=np.inf), tf.InvalidParameterError,
                                ["duration_s must be finite and > 0", "inf"]),
    # gains outside their ranges
    "K negative": (lambda d: tf.FSMCGains(**{**GAINS, "K": [-1, 200]}),
                   tf.InvalidParameterError, ["K must be finite and > 0 on every axis", "-1"]),
    "lam 0": (lambda d: tf.SlidingGains(lam=[0, 1], K=[1, 1], A=[1, 1]),
              tf.InvalidParameterError, ["lam must be finite and > 0", "0."]),
    "A not PD": (lambda d: tf.SlidingGains(lam=[1, 1], K=[1, 1], A=[[1, 0], [0, -1]]),
                 tf.InvalidParameterError, ["A must be positive definite", "eigenvalue -1"]),
    "gamma 0": (lambda d: tf.FSMCGains(**GAINS, gamma1=0.0), tf.InvalidParameterError,
                ["gamma1 must be finite and > 0", "got 0.0"]),
    "gamma vector": (lambda d: tf.FSMCGains(**GAINS, gamma2=[1, 2]), tf.ShapeError,
                     ["gamma2 must be a single number", "shape (2,)"]),
    "gain names": (lambda d: tf.FSMCGains.from_dict({**GAINS, "Kp": 1}),
                   tf.InvalidParameterError, ["unknown gain names ['Kp']", "allowed"]),
    "gains missing": (lambda d: tf.FSMCGains.from_dict({"lam": [1, 1]}),
                      tf.InvalidParameterError, ["lack ['K', 'A']", "required"]),
    "torque limit": (lambda d: tf.SlidingModeController(
        load_robot("two_link").task_model(), tf.SlidingGains(**GAINS), torque_limit=-1),
        tf.InvalidParameterError, ["torque_limit must be > 0", "-1"]),
    # the trajectory, checked before the run: workspace and singularity, time and place
    "beyond reach": (lambda d: run_line([1.85, 0.0]), tf.WorkspaceError,
                     ["leaves the workspace at t = 0.", "(x, z) = (1.8", "beyond the arm's "
                      "reach of 1.8 m", "0.2 m <= distance <= 1.8 m", "check_reference=False"]),
    "inside the hole": (lambda d: run_line([0.1, 0.05]), tf.WorkspaceError,
                        ["leaves the workspace at t = 0.", "nearer than the 0.2 m"]),
    "ur5 beyond reach": (lambda d: _ur5_line([2.0, 0.0, 0.5]), tf.WorkspaceError,
                         ["(x, y, z) = (", "beyond the arm's reach of 1.24 m",
                          "sum of the link lengths"]),
    "near singular": (lambda d: run_line(NEAR_STRETCHED), tf.TrajectorySingularError,
                      ["singular configuration at t = 0.", "at point (x, z) = (1.72",
                       "sigma_min(J) = ", "< min_singular_value = 0.01",
                       "check_reference=False"]),
    # ... and the run-time checks, which stay for what the pre-run check does not see
    "runtime singular": (lambda d: run_line([1.85, 0.0], tf.SimulationSettings(
        duration_s=1.5, max_error=10, check_reference=False)), tf.SingularConfigurationError,
        ["singular configuration at t = ", "sigma_min(J) = ", "< 0.01", "at q = ["]),
    "diverged": (lambda d: huge_gain_run(), tf.SimulationDivergedError,
                 ["diverged at t = 0.0", "exceeds max_joint_velocity = 100"]),
    "engine": (lambda d: tf.simulate(*two_link_setup(), tf.Circle([0.9, 0.9], 0.1, 4.0),
                                     q0=np.array([0.3, 1.2]), engine="gpu"),
               tf.InvalidParameterError, ["engine 'gpu' is not known", "auto"]),
    # experiment inputs
    "csv missing": (lambda d: _run_spec(trajectory=str(d / "nope.csv")),
                    tf.InvalidParameterError, ["cannot read trajectory CSV", "nope.csv",
                                               "No such file", "circle, point-to-point"]),
    "csv not numbers": (lambda d: _run_spec(trajectory=str(d / "not_numbers.csv")),
                        tf.InvalidParameterError, ["cannot read trajectory CSV",
                                                   "comma-separated numbers"]),
    "controller name": (lambda d: _spec(controller="pid"), tf.InvalidParameterError,
                        ["controller 'pid' is not known", "fsmc"]),
}


def _spec(**kwargs):
    from taskspace_fsmc.experiment import ExperimentSpec

    return ExperimentSpec(**kwargs)


def _run_spec(**kwargs):
    from taskspace_fsmc.experiment import run_experiment

    return run_experiment(_spec(duration_s=0.5, settling_window_s=0.2, **kwargs))


def _ur5_line(goal):
    robot = load_robot("ur5")
    plant = robot.task_model()
    start = plant.position(robot.home_q)
    ctrl = tf.FuzzySlidingModeController(plant, tf.FSMCGains(lam=[1] * 3, K=[1] * 3, A=[1] * 3))
    tf.simulate(plant, ctrl, tf.PointToPoint(start, goal, 1.0), q0=robot.home_q,
                settings=tf.SimulationSettings(duration_s=1.0))


@pytest.mark.parametrize("case", list(API_CASES))
def test_api_error(case, files):
    call, kind, fragments = API_CASES[case]
    with pytest.raises(kind) as info:
        call(files)
    assert isinstance(info.value, tf.TaskspaceFsmcError)
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    assert "\n" not in message  # the command line shows the first line only


def test_errors_derive_from_the_matching_builtins():
    assert issubclass(tf.InvalidParameterError, ValueError)
    assert issubclass(tf.UrdfError, ValueError)
    assert issubclass(tf.FrameNotFoundError, KeyError)
    assert issubclass(tf.RobotNotFoundError, LookupError)
    assert issubclass(tf.SimulationError, RuntimeError)
    for cls in (tf.WorkspaceError, tf.TrajectorySingularError):
        assert issubclass(cls, tf.TrajectoryError) and issubclass(cls, tf.InvalidParameterError)


def test_trajectory_errors_carry_time_and_point():
    with pytest.raises(tf.WorkspaceError) as info:
        run_line([1.85, 0.0])
    err = info.value
    assert 0 < err.time < 1.0
    assert np.linalg.norm(err.point) > 1.8 and f"t = {err.time:.4f} s" in str(err)
    with pytest.raises(tf.TrajectorySingularError) as info:
        run_line(NEAR_STRETCHED)
    assert 0 < info.value.time <= 1.5
    assert np.linalg.norm(info.value.point) > 1.79


def test_reference_check_keeps_good_runs_and_can_be_turned_off():
    # the paper's circle passes (|sin q2| >= 0.94 along it), and a bad line runs when asked
    from taskspace_fsmc.paper.scenario import PaperScenario
    from taskspace_fsmc.workspace import check_reference

    scenario = PaperScenario()
    plant = load_robot("two_link").task_model()
    check_reference(plant, scenario.reference(), scenario.initial_state()[0], 10.0, 1e-3, 1e-2)
    run_line([1.79, 0.0], tf.SimulationSettings(duration_s=1.5, max_error=10,
                                                min_singular_value=None,
                                                check_reference=False))


CLI_CASES = {
    "urdf missing": (["inspect", "--robot", "{d}/missing.urdf", "--q", "0,0"],
                     ["UrdfError", "missing.urdf", "does not exist"]),
    "urdf truncated": (["inspect", "--robot", "{d}/truncated.urdf", "--q", "0,0"],
                       ["UrdfError", "line 14, column 5", "unclosed token"]),
    "urdf not numeric": (["simulate", "--robot", "{d}/not_numeric.urdf", "--out", "{d}/o"],
                         ["line 19", "value='abc'", "one finite number"]),
    "urdf parser only": (["inspect", "--robot", "{d}/parser_only.urdf", "--q", "0,0"],
                         ["line 9", "no k_velocity", "Pinocchio's URDF parser"]),
    "unknown robot": (["inspect", "--robot", "nowhere", "--q", "0"],
                      ["RobotNotFoundError", "'nowhere'", "Known names"]),
    "unknown frame": (["simulate", "--frame", "hand", "--out", "{d}/o"],
                      ["FrameNotFoundError", "frames that exist", "tip"]),
    "axes > joints": (["inspect", "--robot", "two_link", "--axes", "xyz", "--q", "0,1"],
                      ["3 axes", "only 2 joints", "at most 2"]),
    "task axes": (["simulate", "--task", "x,q", "--out", "{d}/o"], ["task axes", "distinct"]),
    "q shape": (["inspect", "--robot", "two_link", "--q", "0.3"],
                ["ShapeError", "q must have shape (2,)", "got (1,)"]),
    "q0 shape": (["simulate", "--q0", "0.1,0.2,0.3", "--out", "{d}/o"],
                 ["q must have shape (2,)", "got (3,)"]),
    "q nan": (["inspect", "--robot", "two_link", "--q", "0.3,nan"], ["finite", "'0.3,nan'"]),
    "q text": (["inspect", "--robot", "two_link", "--q", "0.3,abc"],
               ["comma-separated numbers", "'0.3,abc'"]),
    "dt 0": (["simulate", "--dt", "0", "--out", "{d}/o"], ["dt_s must be finite and > 0"]),
    "duration -1": (["simulate", "--duration", "-1", "--out", "{d}/o"],
                    ["duration_s must be finite and > 0", "-1"]),
    "duration nan": (["simulate", "--duration", "nan", "--out", "{d}/o"],
                     ["duration_s must be finite and > 0", "nan"]),
    "radius inf": (["simulate", "--radius", "inf", "--out", "{d}/o"],
                   ["radius_m must be finite and > 0", "inf"]),
    "reproduce duration": (["reproduce", "--out", "{d}/o", "--duration", "0"],
                           ["--duration must be", "settling window"]),
    "tune duration": (["tune", "--duration", "-1", "--out", "{d}/o", "--no-progress"],
                      ["duration_s must be finite and > 0", "-1"]),
    "tune budget": (["tune", "--budget", "0", "--out", "{d}/o"],
                    ["--budget must be a whole number >= 1", "got 0"]),
    "gains negative": (["simulate", "--gains", "{d}/negative_K.json", "--out", "{d}/o"],
                       ["K must be finite and > 0", "-1"]),
    "gains not PD": (["simulate", "--gains", "{d}/not_pd_A.json", "--out", "{d}/o"],
                     ["A must be positive definite", "eigenvalue -1"]),
    "gains nan": (["simulate", "--gains", "{d}/nan_gamma.json", "--out", "{d}/o"],
                  ["nan_gamma.json", "NaN is not a JSON number"]),
    "gains text": (["simulate", "--gains", "{d}/text_lam.json", "--out", "{d}/o"],
                   ["lam must be a number", "'abc'"]),
    "gains missing": (["simulate", "--gains", "{d}/no_K.json", "--out", "{d}/o"],
                      ["lack ['K']", "required"]),
    "gains a list": (["simulate", "--gains", "{d}/list.json", "--out", "{d}/o"],
                     ["must hold a JSON object"]),
    "uncertainty text": (["simulate", "--uncertainty", "{d}/text_mass.json", "--out", "{d}/o"],
                         ["mass_scale must be a number", "'heavy'"]),
    "uncertainty delay": (["simulate", "--uncertainty", "{d}/bad_delay.json", "--out", "{d}/o"],
                          ["delay_steps must be an integer >= 0", "1.5"]),
    "csv missing": (["simulate", "--trajectory", "{d}/nope.csv", "--out", "{d}/o"],
                    ["cannot read trajectory CSV", "No such file"]),
    "workspace": (["simulate", "--radius", "1.0", "--duration", "1", "--out", "{d}/o"],
                  ["WorkspaceError", "leaves the workspace at t = ", "(x, z) = (",
                   "beyond the arm's reach of 1.8 m", "--no-reference-check"]),
    "singular": (["simulate", "--trajectory", "{d}/to_singular.csv", "--duration", "1.5",
                  "--out", "{d}/o"],
                 ["TrajectorySingularError", "singular configuration at t = ",
                  "sigma_min(J) = ", "--no-reference-check"]),
    "singular at run time": (["simulate", "--trajectory", "{d}/to_singular.csv", "--duration",
                              "1.5", "--no-reference-check", "--out", "{d}/o"],
                             ["SingularConfigurationError", "singular configuration at t = "]),
    "diverged": (["simulate", "--gains", "{d}/huge_K.json", "--duration", "1",
                  "--ideal-plant", "--out", "{d}/o"],
                 ["SimulationDivergedError", "diverged at t = ", "max_joint_velocity"]),
    "bad option": (["simulate", "--controller", "pid", "--out", "{d}/o"], ["invalid choice"]),
}


@pytest.mark.parametrize("case", list(CLI_CASES))
def test_cli_error(case, files, capfd):
    argv, fragments = CLI_CASES[case]
    code = main([a.replace("{d}", str(files)) for a in argv])
    out, err = capfd.readouterr()
    assert_refused_in_one_line(code, out, err, fragments)
    assert not (files / "o" / "metrics.json").exists()


@pytest.mark.skipif(shutil.which("taskspace-fsmc", path=str(Path(sys.executable).parent))
                    is None, reason="console script not installed")
@pytest.mark.parametrize("case", ["urdf parser only", "workspace"])
def test_console_script_prints_one_line(case, files):
    exe = shutil.which("taskspace-fsmc", path=str(Path(sys.executable).parent))
    argv, fragments = CLI_CASES[case]
    proc = subprocess.run([exe, *[a.replace("{d}", str(files)) for a in argv]],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert all(f in proc.stderr for f in fragments), proc.stderr
