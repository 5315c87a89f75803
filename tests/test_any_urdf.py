"""Any URDF by path runs with all defaults (issue #12).

The issue's table (a hand-written 3-joint arm straight at q = 0, our two-link arm by path, a
1-DOF pendulum, example-robot-data's kinova, z1, so101 and double pendulum) runs
``simulate --robot PATH`` with every default; a generated test runs every fixed-base arm of
example-robot-data (the URDFs left out are listed with the reason, and a new URDF in a newer
example-robot-data fails ``test_every_urdf_is_an_arm_or_left_out``). The bar is the issue's:
position error after the settling window below 2 mm, torques inside the URDF's effort limits.
Marked ``slow``: the table rows through the command line (figures included, ~10 s each) and
the tuning runs; ``-m "not slow"`` leaves the rest (about a minute).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import taskspace_fsmc as tf
from taskspace_fsmc.cli import main
from taskspace_fsmc.experiment import ExperimentSpec, run_experiment, summary
from taskspace_fsmc.joints import angle_limits, to_angles, to_configuration
from taskspace_fsmc.model import orientation_error
from taskspace_fsmc.robots import ROBOTS_DIR, example_robot_data_share
from taskspace_fsmc.start import MARGIN

FIXTURES = Path(__file__).parent / "fixtures"
SHARE = example_robot_data_share()
ERD = SHARE / "example-robot-data" / "robots"
#: the issue's bar on the position error after the settling window (m)
ERROR_LIMIT_M = 2e-3

TABLE = {
    "three_joint_arm": FIXTURES / "three_joint_arm.urdf",
    "two_link_by_path": ROBOTS_DIR / "two_link" / "two_link.urdf",
    "pendulum": FIXTURES / "pendulum.urdf",
    "kinova": ERD / "kinova_description/robots/kinova.urdf",
    "z1": ERD / "z1_description/urdf/z1.urdf",
    "so101": ERD / "so_arm_description/urdf/so101.urdf",
    "double_pendulum": ERD / "double_pendulum_description/urdf/double_pendulum.urdf",
}

#: example-robot-data's arms with a fixed base and at least one actuated joint
ARMS = [
    "asr_twodof_description/urdf/TwoDofs.urdf",
    "baxter_description/urdf/baxter.urdf",
    "double_pendulum_description/urdf/double_pendulum.urdf",
    "double_pendulum_description/urdf/double_pendulum_continuous.urdf",
    "double_pendulum_description/urdf/double_pendulum_simple.urdf",
    "finger_edu_description/robots/finger_edu.urdf",
    "kinova_description/robots/kinova.urdf",
    "panda_description/urdf/panda.urdf",
    "panda_description/urdf/panda_collision.urdf",
    "so_arm_description/urdf/so100.urdf",
    "so_arm_description/urdf/so101.urdf",
    "talos_data/robots/talos_left_arm.urdf",
    "ur_description/urdf/ur3_gripper.urdf",
    "ur_description/urdf/ur3_joint_limited_robot.urdf",
    "ur_description/urdf/ur3_robot.urdf",
    "ur_description/urdf/ur5_gripper.urdf",
    "ur_description/urdf/ur5_joint_limited_robot.urdf",
    "ur_description/urdf/ur5_robot.urdf",
    "ur_description/urdf/ur10_joint_limited_robot.urdf",
    "ur_description/urdf/ur10_robot.urdf",
    "xarm_description/urdf/xarm7.urdf",
    "z1_description/urdf/z1.urdf",
]
_LEGGED = "a legged robot: its base floats (fixed to the world it is not the robot)"
_HUMANOID = "a humanoid: its base floats"
_FLYING = "an aerial robot (a flying arm's base is the drone, which floats)"
_MOBILE = "a mobile manipulator: its base moves on the floor"
#: every other URDF of example-robot-data, and why it is not a fixed-base arm
LEFT_OUT = {
    "ur_description/urdf/ur3.urdf": "Pinocchio cannot parse it (no robot name; the kinematics "
                                    "are in ur3_robot.urdf, which is tested)",
    "allegro_hand_description/urdf/allegro_left_hand.urdf":
        "a hand (four fingers, no single tool) whose link inertias no rigid body has",
    "allegro_hand_description/urdf/allegro_right_hand.urdf":
        "a hand (four fingers, no single tool) whose link inertias no rigid body has",
    "hector_description/robots/quadrotor_base.urdf": _FLYING + "; no joint that moves",
    "iris_description/robots/iris.urdf": _FLYING,
    "iris_description/robots/iris_simple.urdf": _FLYING + "; no joint that moves",
    "borinot_description/urdf/borinot_flying_arm_2.urdf": _FLYING,
    "hextilt_description/urdf/hextilt_flying_arm_5.urdf": _FLYING,
    "pr2_description/urdf/pr2.urdf": _MOBILE,
    "tiago_description/robots/tiago.urdf": _MOBILE,
    "tiago_description/robots/tiago_dual.urdf": _MOBILE,
    "tiago_description/robots/tiago_no_hand.urdf": _MOBILE,
    "tiago_pro_description/robots/tiago_pro.urdf": _MOBILE,
    "centauro_description/urdf/centauro.urdf": _LEGGED,
    "b1_description/urdf/b1-z1.urdf": _LEGGED + " (a z1 arm on a b1 quadruped)",
    "anymal_b_simple_description/robots/anymal-kinova.urdf":
        _LEGGED + " (a kinova arm on an anymal)",
    **{p: _LEGGED for p in (
        "a1_description/urdf/a1.urdf", "anymal_b_simple_description/robots/anymal.urdf",
        "anymal_c_simple_description/urdf/anymal.urdf", "b1_description/urdf/b1.urdf",
        "bolt_description/robots/bolt.urdf", "go1_description/urdf/go1.urdf",
        "go2_description/urdf/go2.urdf", "hyq_description/robots/hyq_no_sensors.urdf",
        "laikago_description/urdf/laikago.urdf", "quadruped_description/urdf/quadruped.urdf",
        "solo_description/robots/solo.urdf", "solo_description/robots/solo12.urdf")},
    **{p: _HUMANOID for p in (
        "alex_description/urdf/alex_nub_hands.urdf",
        "alex_description/urdf/alex_psyonic_hands.urdf",
        "alex_description/urdf/alex_sake_hands.urdf",
        "alexander_description/urdf/alexander_v1.lowerBodyOnly.urdf",
        "g1_description/urdf/g1_29dof_rev_1_0.urdf",
        "g1_description/urdf/g1_29dof_with_hand_rev_1_0.urdf",
        "human_description/robots/human.urdf", "icub_description/robots/icub.urdf",
        "icub_description/robots/icub_reduced.urdf", "romeo_description/urdf/romeo.urdf",
        "romeo_description/urdf/romeo_laas_small.urdf",
        "romeo_description/urdf/romeo_small.urdf",
        "simple_humanoid_description/urdf/simple_humanoid.urdf",
        "simple_humanoid_description/urdf/simple_humanoid_classical.urdf",
        "talos_data/robots/talos_full_v2.urdf", "talos_data/robots/talos_full_v2_box.urdf",
        "talos_data/robots/talos_reduced.urdf", "talos_data/robots/talos_reduced_box.urdf",
        "talos_data/robots/talos_reduced_corrected.urdf")},
}


def check_run(document: dict) -> None:
    """The issue's bar: every position axis below 2 mm after settling, torques in limits."""
    errors = document["max_abs_error_after_settling_m"]
    assert errors and max(errors) < ERROR_LIMIT_M, (document["robot"], errors)
    assert document["effort"]["within_limits"], document["effort"]


@pytest.mark.slow
@pytest.mark.parametrize("name", TABLE)
def test_issue_table_runs_simulate_with_all_defaults(name, tmp_path, capsys):
    code = main(["simulate", "--robot", str(TABLE[name]), "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "Traceback" not in err
    check_run(json.loads((tmp_path / "metrics.json").read_text()))
    assert "start: chosen" in out  # the summary line says how the start was found


def test_every_urdf_is_an_arm_or_left_out():
    found = sorted(str(p.relative_to(ERD)) for p in ERD.rglob("*.urdf"))
    listed = set(ARMS) | set(LEFT_OUT)
    assert not set(ARMS) & set(LEFT_OUT)
    assert [p for p in found if p not in listed] == [], "classify the new URDFs"


@pytest.mark.parametrize("relative", ARMS)
def test_every_fixed_base_arm_of_example_robot_data_tracks(relative):
    """2.5 s simulated (1 s settling) with the compiled kernel where it is built."""
    outcome = run_experiment(ExperimentSpec(robot=str(ERD / relative), duration_s=2.5))
    document = summary(outcome)
    check_run(document)
    assert document["start"]["how"] == "chosen"


@pytest.mark.parametrize("relative", [p for p in LEFT_OUT if "humanoid" in LEFT_OUT[p]][:1])
def test_a_left_out_robot_still_loads(relative):
    """Left out of the arm test is not refused: a humanoid loads as a fixed-base tree."""
    assert tf.load_robot(str(ERD / relative)).model.nv > 0


# -- the task that fits the arm ---------------------------------------------------------------

@pytest.mark.parametrize("path, frame, axes", [
    (FIXTURES / "three_joint_arm.urdf", "tool", ("x", "z", "ry")),
    (ROBOTS_DIR / "two_link" / "two_link.urdf", "tip", ("x", "z")),
    (ERD / "double_pendulum_description/urdf/double_pendulum.urdf", "joint2_com", ("y", "z")),
    (ERD / "ur_description/urdf/ur5_robot.urdf", "tool0", ("x", "y", "z")),
    (ERD / "panda_description/urdf/panda.urdf", "panda_hand_tcp", ("x", "y", "z")),
])
def test_default_frame_and_axes_come_from_the_arm(path, frame, axes):
    robot = tf.load_robot(str(path))
    assert (robot.frame, robot.task_axes) == (frame, axes)


def test_a_one_joint_arm_gets_a_one_axis_task():
    robot = tf.load_robot(str(FIXTURES / "pendulum.urdf"))
    assert len(robot.task_axes) == 1 and robot.task_axes[0] in ("x", "z")
    J = robot.task_model().jacobian(np.array([0.4]))
    assert J.shape == (1, 1)  # Pinocchio gives a 1-joint arm's Jacobian as (6,): reshaped


@pytest.mark.parametrize("path, task, fragments", [
    (FIXTURES / "pendulum.urdf", "x,z", ["has 2 axes", "only 1 joints", "can move along x, z"]),
    (FIXTURES / "three_joint_arm.urdf", "x,y,z", ["cannot move along y", "x, z, ry"]),
    (FIXTURES / "three_joint_arm.urdf", "x,z,rz", ["cannot move along rz", "x, z, ry"]),
])
def test_impossible_tasks_are_refused_before_the_run(path, task, fragments, tmp_path, capsys):
    code = main(["simulate", "--robot", str(path), "--task", task, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "TaskAxesError" in err
    for fragment in fragments:
        assert fragment in err, err
    assert not (tmp_path / "metrics.json").exists()


def test_partial_orientation_task_on_a_planar_arm_runs(tmp_path):
    outcome = run_experiment(ExperimentSpec(robot=str(FIXTURES / "three_joint_arm.urdf"),
                                            task="x,z,ry", duration_s=2.5))
    document = summary(outcome)
    check_run(document)
    assert document["axes"] == ["x", "z", "ry"]
    # the tool's pitch is held at its start: 2 mrad, the position bar over a 1 m lever
    assert max(document["max_abs_error_after_settling_rad"]) < 2e-3


def test_partial_orientation_task_on_ur5_runs():
    outcome = run_experiment(ExperimentSpec(robot="ur5", task="x,y,z,rz", duration_s=2.5))
    document = summary(outcome)
    check_run(document)
    assert document["axes"] == ["x", "y", "z", "rz"]
    assert max(document["max_abs_error_after_settling_rad"]) < 2e-3


def _fd_rate(task, q, qd, R_d, rows, h=1e-6):
    """Central difference of the selected rows of log3(R(q(t)) R_d^T) along q + t qd."""
    def e(t):
        return orientation_error(task.orientation(pin.integrate(task.model, q, t * qd)), R_d,
                                 rows)
    return (e(h) - e(-h)) / (2 * h)


def test_orientation_error_rate_is_exact_about_a_fixed_axis(rng):
    """Planar arm, task x, z, ry: e_ry = theta - theta_d, its rate omega_y exactly (FD rtol
    1e-6 with central steps of 1e-6, as in test_model.py)."""
    task = tf.load_robot(str(FIXTURES / "three_joint_arm.urdf")).task_model(axes="x,z,ry")
    for _ in range(5):
        q, qd = rng.uniform(-1.5, 1.5, 3), rng.normal(size=3)
        R_d = task.orientation(rng.uniform(-1.5, 1.5, 3))
        rate = task.measure(q, qd).velocity[4]
        fd = _fd_rate(task, q, qd, R_d, [1])
        assert abs(fd[0] - rate) <= 1e-6 * max(abs(rate), 1.0)


def test_orientation_error_rate_of_a_rotation_subset(rng):
    """UR5, task x, y, z, rz. The FD rate of the rz row of log3(R R_d^T) is the rz row of
    J_l^-1(e) omega (Pinocchio's Jlog3(E) E^T omega, E = R R_d^T; FD rtol 1e-6), and
    omega_z, the rate the controller uses, within |e| |omega| / 2 (first order in |e|;
    checked with a 10 % margin and 1e-6 for the FD error)."""
    task = tf.load_robot("ur5").task_model(axes="x,y,z,rz")
    home = tf.load_robot("ur5").home_q
    for scale in (0.02, 0.2, 0.6):
        q, qd = home + rng.uniform(-0.5, 0.5, 6), rng.normal(size=6)
        R_d = task.orientation(q) @ pin.exp3(rng.normal(size=3) * scale / np.sqrt(3))
        E = task.orientation(q) @ R_d.T
        omega = task.measure(q, qd).velocity[3:]
        exact = pin.Jlog3(E) @ E.T @ omega
        fd = _fd_rate(task, q, qd, R_d, [2])
        assert abs(fd[0] - exact[2]) <= 1e-6 * max(abs(exact[2]), 1.0)
        e = pin.log3(E)
        bound = 0.5 * np.linalg.norm(e) * np.linalg.norm(omega) * 1.1 + 1e-6
        assert abs(fd[0] - omega[2]) <= bound


# -- joints as users write them ----------------------------------------------------------------

def test_continuous_joints_take_one_angle():
    robot = tf.load_robot(str(TABLE["kinova"]))
    assert robot.model.nq == 9 and robot.model.nv == 6 and len(robot.joint_names) == 6
    angles = np.array([0.1, 2.0, 1.0, -3.0, 0.5, 3.1])
    q = robot.configuration(angles)
    assert q.shape == (9,)
    assert np.allclose(to_angles(robot.model, q), angles, atol=1e-12)
    with pytest.raises(tf.ShapeError, match="continuous joints take one angle each"):
        robot.configuration(np.zeros(9))


def test_q0_by_angle_on_the_command_line(tmp_path, capsys):
    q0 = "0.2,2.6,1.2,-1.0,0.8,0.3"
    code = main(["inspect", "--robot", str(TABLE["kinova"]), "--q", q0, "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and np.allclose(out["q"], [float(v) for v in q0.split(",")])


def test_mimic_joints_are_locked_with_their_leader():
    robot = tf.load_robot(str(ERD / "panda_description/urdf/panda.urdf"))
    assert robot.model.nv == 7
    assert robot.locked_joints == {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}
    held = tf.load_robot(str(ERD / "panda_description/urdf/panda.urdf"),
                         locked_joints={"panda_finger_joint1": 0.02})
    assert held.locked_joints["panda_finger_joint2"] == pytest.approx(0.02)  # multiplier 1


def test_a_mimic_joint_on_the_task_chain_is_refused():
    with pytest.raises(tf.UrdfError, match="mimics 'panda_finger_joint1'.*--lock"):
        tf.load_robot(str(ERD / "panda_description/urdf/panda.urdf"), frame="panda_leftfinger")


def test_lock_on_the_command_line(tmp_path, capsys):
    code = main(["inspect", "--robot", str(FIXTURES / "three_joint_arm.urdf"), "--lock",
                 "wrist=0.3", "--q", "0.1,0.2", "--axes", "x,z", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["joints"] == ["shoulder", "elbow"]
    assert out["locked_joints"] == {"wrist": 0.3}


@pytest.mark.parametrize("locks, fragment", [
    ({"knee": 0.1}, "joints that can be locked: elbow, shoulder, wrist"),
    ({"wrist": 3.0}, "outside its limits [-2.8, 2.8]"),
])
def test_bad_locks_are_refused(locks, fragment):
    with pytest.raises(tf.InvalidParameterError, match=fragment.replace("[", r"\[")):
        tf.load_robot(str(FIXTURES / "three_joint_arm.urdf"), locked_joints=locks)


@pytest.mark.parametrize("kind", ["floating", "planar"])
def test_a_free_base_is_refused(kind, tmp_path):
    text = (FIXTURES / "three_joint_arm.urdf").read_text().replace(
        '<link name="base"/>', '<link name="world"/><link name="base"/><joint name="free" '
        f'type="{kind}"><parent link="world"/><child link="base"/></joint>')
    path = tmp_path / "free.urdf"
    path.write_text(text)
    with pytest.raises(tf.UrdfError, match=f"'free' is {kind}.*needs a fixed base"):
        tf.load_robot(str(path))


# -- URDFs Pinocchio accepts are accepted ------------------------------------------------------

def test_an_empty_material_name_is_accepted():
    robot = tf.load_robot(str(TABLE["double_pendulum"]))
    assert robot.model.nv == 2


def test_a_missing_material_name_is_refused_with_its_line(tmp_path):
    path = tmp_path / "m.urdf"
    path.write_text((FIXTURES / "pendulum.urdf").read_text().replace(
        '<link name="base"/>',
        '<link name="base"><visual><geometry><box size="1 1 1"/></geometry>\n'
        '<material/></visual></link>'))
    with pytest.raises(tf.UrdfError, match=r"line 5: link 'base' <visual> <material> has no "
                                           "name attribute"):
        tf.load_robot(str(path))


@pytest.mark.parametrize("inertia, problem", [
    ('ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.01"', "triangle inequality"),
    ('ixx="0.02" ixy="0.05" ixz="0" iyy="0.02" iyz="0" izz="0.01"', "positive semi-definite"),
])
def test_impossible_inertias_are_named_with_an_opt_in(inertia, problem, tmp_path):
    path = tmp_path / "bad_inertia.urdf"
    path.write_text((FIXTURES / "pendulum.urdf").read_text().replace(
        'ixx="0.021" ixy="0" ixz="0" iyy="0.021" iyz="0" izz="0.0005"', inertia))
    with pytest.raises(tf.NonPhysicalInertiaError, match=f"line 9: link 'rod' <inertia> "
                                                         f".*{problem}"):
        tf.load_robot(str(path))
    assert tf.load_robot(str(path), allow_nonphysical_inertia=True).model.nv == 1


@pytest.mark.filterwarnings("error")
def test_an_inertia_near_the_float_range_is_named_without_overflow(tmp_path):
    """Found by the URDF fuzz family: moments of 1e308 overflowed the check's tolerance."""
    path = tmp_path / "huge_inertia.urdf"
    path.write_text((FIXTURES / "pendulum.urdf").read_text().replace(
        'ixx="0.021" ixy="0" ixz="0"', 'ixx="0.021" ixy="0" ixz="-1e308"'))
    with pytest.raises(tf.NonPhysicalInertiaError, match="positive semi-definite"):
        tf.load_robot(str(path))


def test_a_point_mass_is_a_possible_inertia():
    """The paper's arm: point masses, zero inertia (positive semi-definite, the limit case)."""
    assert tf.load_robot(str(TABLE["two_link_by_path"])).model.nv == 2


# -- the start configuration -----------------------------------------------------------------

def test_the_chosen_start_is_deterministic_and_inside_the_limits():
    spec = ExperimentSpec(robot=str(FIXTURES / "three_joint_arm.urdf"), duration_s=2.5)
    from taskspace_fsmc.experiment import prepare

    starts = [prepare(spec).start for _ in range(2)]
    assert np.array_equal(starts[0].q, starts[1].q)
    model = tf.load_robot(spec.robot).model
    lower, upper = angle_limits(model)
    pad = MARGIN * (upper - lower)
    a = to_angles(model, starts[0].q)
    assert np.all(a >= lower + pad - 1e-12) and np.all(a <= upper - pad + 1e-12)
    assert starts[0].path_ok and starts[0].sigma_min > 0.05  # m/rad: far from q = 0's 0
    straight = tf.load_robot(spec.robot).task_model()
    assert straight.smallest_singular_value(straight.jacobian(np.zeros(3))) < 1e-9


def test_a_given_q0_is_used_as_given():
    outcome = run_experiment(ExperimentSpec(robot=str(FIXTURES / "pendulum.urdf"),
                                            q0=(1.2,), duration_s=1.5, settling_window_s=0.5))
    assert outcome.start.how == "given"
    assert outcome.result.q[0] == pytest.approx(to_configuration(outcome.robot.model, [1.2]))


def test_limits_that_cannot_hold_the_push_are_said_up_front(tmp_path, capsys):
    weak = tmp_path / "weak.urdf"  # at q = 1.2 rad gravity alone needs 2.28 N m at the hinge
    weak.write_text((FIXTURES / "pendulum.urdf").read_text().replace('effort="30"',
                                                                       'effort="2.0"'))
    from taskspace_fsmc.experiment import prepare

    notes = prepare(ExperimentSpec(robot=str(weak), q0=(1.2,), duration_s=1.5,
                                   settling_window_s=0.5)).notes  # before the run starts
    # gravity 2.28 N m plus the 5 N push on a 0.5 m rod (2.33 N m) against 2 N m: 231 %
    assert any("effort limits are too low" in n and "231%" in n for n in notes), notes
    # the run: the saturated plant lets the pendulum fall, which the run reports in one line
    # after the note, not in a traceback
    code = main(["simulate", "--robot", str(weak), "--q0", "1.2", "--duration", "1.5",
                 "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code != 0 and "Traceback" not in err
    lines = err.strip().splitlines()
    assert "effort limits are too low" in lines[0] and "231%" in lines[0], lines
    assert len(lines) == 2 and "Error: " in lines[1], lines


@pytest.mark.slow
@pytest.mark.parametrize("path", [FIXTURES / "three_joint_arm.urdf", FIXTURES / "pendulum.urdf"])
def test_tune_runs_on_an_arm_by_path(path, tmp_path, capsys):
    code = main(["tune", "--robot", str(path), "--budget", "60", "--out", str(tmp_path),
                 "--no-progress"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert (tmp_path / "best_gains.json").is_file()


@pytest.mark.parametrize("robot, task", [(str(FIXTURES / "three_joint_arm.urdf"), "x,z,ry"),
                                         ("ur5", "x,y,z,rz")])
def test_compiled_kernel_computes_partial_orientation_tasks_as_python(robot, task):
    """Both engines take the same rows of log3(R R_d^T); the runs agree to 1e-9 m/rad (the
    same double-precision operations in another order; measured ~1e-15)."""
    from taskspace_fsmc.controllers import controller_class
    from taskspace_fsmc.experiment import build_disturbance, prepare
    from taskspace_fsmc.simulation import compiled

    if not compiled.available():
        pytest.skip("the compiled kernel is not built")
    setup = prepare(ExperimentSpec(robot=robot, task=task, duration_s=1.0,
                                   settling_window_s=0.5))
    plant = setup.plant
    runs = [tf.simulate(plant, controller_class("fsmc")(setup.estimate, setup.gains),
                        setup.reference, build_disturbance(setup.spec, plant), q0=setup.start.q,
                        settings=tf.SimulationSettings(duration_s=1.0), engine=engine)
            for engine in ("python", "compiled")]
    assert np.max(np.abs(runs[0].e - runs[1].e)) < 1e-9


def test_the_python_engine_holds_the_posture_of_continuous_joints():
    """kinova: three continuous joints (nq 9, nv 6) on a redundant arm. The posture error is
    the configuration difference (an angle per continuous joint), so the Python engine runs
    and agrees with the compiled one."""
    from taskspace_fsmc.controllers.registry import controller_class
    from taskspace_fsmc.experiment import (
        build_disturbance,
        controller_limits,
        prepare,
        simulation_settings,
    )

    spec = ExperimentSpec(robot=str(TABLE["kinova"]), duration_s=0.3, settling_window_s=0.1)
    setup = prepare(spec)
    assert setup.plant.nq == 9 and setup.plant.nv == 6
    runs = {}
    for engine in ("python", "compiled"):
        controller = controller_class(spec.controller)(
            setup.estimate, setup.gains, **controller_limits(setup.spec, setup.robot))
        runs[engine] = tf.simulate(setup.plant, controller, setup.reference,
                                   build_disturbance(setup.spec, setup.plant),
                                   q0=setup.start.q, settings=simulation_settings(setup.spec),
                                   engine=engine)
    scale = np.max(np.abs(runs["compiled"].tau))
    np.testing.assert_allclose(runs["python"].tau, runs["compiled"].tau, rtol=0,
                               atol=1e-9 * scale)
