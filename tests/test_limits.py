"""Results that hold on a real plant: the URDF's limits in the plant, the controller, the metrics.

The acceptance cases of issue 13: on a 7-DOF iiwa-like fixture (tests/fixtures/iiwa14.urdf),
the Panda, the UR5, the xArm7 and the two-link arm, the default experiment (10 cm circle,
estimate 10 % heavy, 5 N) with the limits enforced keeps every joint inside its limits and
tracks to better than 1 mm after settling; a posture beyond a joint's limit drives the joint
onto its stop, which holds exactly (documented penetration: 0) and is reported.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from moderate import moderate_gains

import taskspace_fsmc as tf
from taskspace_fsmc.experiment import ExperimentSpec, run_experiment
from taskspace_fsmc.limits import JointLimits, apply_stops

FIXTURES = Path(__file__).parent / "fixtures"
IIWA = str(FIXTURES / "iiwa14.urdf")
IIWA_Q0 = (0.0, 0.6, 0.0, -1.4, 0.0, 0.9, 0.0)
#: the arms of the issue's acceptance list, with their start (None: the robot's home)
ARMS = {"iiwa14": (IIWA, IIWA_Q0), "panda": ("panda", None), "ur5": ("ur5", None),
        "xarm7": ("xarm7", None), "two_link": ("two_link", None)}


def test_limits_are_read_from_the_urdf():
    limits = JointLimits.from_model(tf.load_robot(IIWA).model)
    assert limits.names == tuple(f"iiwa_joint_{j}" for j in range(1, 8))
    np.testing.assert_allclose(limits.upper, [2.96706, 2.0944, 2.96706, 2.0944, 2.96706,
                                              2.0944, 3.05433])
    np.testing.assert_allclose(limits.lower, -limits.upper)
    np.testing.assert_allclose(limits.effort, [320, 320, 176, 176, 110, 40, 40])
    assert np.all(np.isfinite(limits.velocity))
    assert limits.to_dict()["position_upper"][5] == pytest.approx(2.0944)


def test_the_pandas_fingers_are_locked():
    """The fingers ([0, 0.04] m) are not joints of our Panda: they cannot leave their range."""
    robot = tf.load_robot("panda")
    assert robot.model.nq == robot.model.nv == 7
    assert not any("finger" in name for name in robot.model.names)
    assert all(not np.isnan(v) for v in JointLimits.from_model(robot.model).upper)


def test_stop_clamps_and_removes_the_outward_velocity_by_an_impulse():
    robot = tf.load_robot(IIWA)
    model, data = robot.model, robot.model.createData()
    limits = JointLimits.from_model(model)
    q = np.array(IIWA_Q0)
    q[5] = 2.2  # beyond joint 6's upper limit 2.0944
    qd = np.array([0.1, -0.2, 0.3, 0.1, -0.1, 0.8, 0.2])
    q2, qd2 = apply_stops(model, data, limits, q, qd)
    assert q2[5] == limits.upper[5] and qd2[5] == 0.0
    np.testing.assert_array_equal(np.delete(q2, 5), np.delete(q, 5))
    # the impulse acts on joint 6 only: M (qd+ - qd) = -S^T lambda
    M = pin.crba(model, data, q2)
    M = np.triu(M) + np.triu(M, 1).T
    impulse = M @ (qd2 - qd)
    assert impulse[5] < 0
    assert np.max(np.abs(np.delete(impulse, 5))) < 1e-9 * abs(impulse[5])
    # a joint on its stop moving inward, or inside its range, is left alone
    qd[5] = -0.8
    q3, qd3 = apply_stops(model, data, limits, q, qd)
    assert q3[5] == limits.upper[5]
    np.testing.assert_array_equal(qd3, qd)


def test_the_per_step_fast_paths_agree_with_the_clamps_they_skip():
    """apply_stops and saturate test the common case (every joint inside, every torque within
    its limit) on floats and then return their input; elsewhere they clamp. Checked on an arm
    whose first joint has no stop, so the stops' configuration indices are not 0, 1, 2, ..."""
    robot = tf.load_robot(IIWA)
    model = pin.Model(robot.model)
    model.lowerPositionLimit[0], model.upperPositionLimit[0] = -1e30, 1e30  # no stop
    data, limits = model.createData(), JointLimits.from_model(model)
    assert [i for _, i, _, _ in limits.stops] == [1, 2, 3, 4, 5, 6]
    rng = np.random.default_rng(5)
    qd = np.zeros(7)
    for _ in range(200):
        q = rng.uniform(-1.2, 1.2, 7) * np.r_[10.0, limits.upper[1:]]
        q2, qd2 = apply_stops(model, data, limits, q, qd)
        np.testing.assert_array_equal(q2[1:], np.clip(q[1:], limits.lower[1:],
                                                      limits.upper[1:]))
        assert q2[0] == q[0]
        inside = np.all((limits.lower[1:] < q[1:]) & (q[1:] < limits.upper[1:]))
        assert (q2 is q) == inside
        u = rng.uniform(-1.2, 1.2, 7) * limits.effort
        tau = limits.saturate(u)
        np.testing.assert_array_equal(tau, np.clip(u, -limits.effort, limits.effort))
        assert (tau is u) == bool(np.all(np.abs(u) <= limits.effort))
    at_limit = limits.effort.copy()
    assert limits.saturate(at_limit) is at_limit  # on the limit is within it


@pytest.mark.parametrize("engine", ["python", "auto"])
def test_unreachable_posture_stops_hold_and_the_time_on_the_stop_is_reported(engine):
    """A posture beyond joint 2's limit: the null space drives it onto its stop, which holds."""
    robot = tf.load_robot(IIWA)
    plant = robot.task_model()
    q0 = np.array(IIWA_Q0)
    beyond = q0.copy()
    beyond[1] = 2.8  # 0.7 rad past the 2.0944 rad limit
    controller = tf.FuzzySlidingModeController(
        plant, moderate_gains(plant, q0),
        posture=tf.PostureGains(posture=beyond, kp=100.0, limit_gain=0.0),
        torque_limit=robot.effort_limits)
    x0 = plant.position(q0)
    reference = tf.PointToPoint(x0, x0, duration=1.0)  # hold the end-effector still
    result = tf.simulate(plant, controller, reference, q0=q0,
                         settings=tf.SimulationSettings(duration_s=2.0), engine=engine)
    limits = result.joint_limits
    assert np.all(result.q <= limits.upper) and np.all(result.q >= limits.lower)  # 0 penetration
    on_stop = result.q[:, 1] == limits.upper[1]
    assert on_stop.sum() > 1000  # it reached the stop and rests on it
    lim = tf.compute_metrics(result, settling_window=1.0).limits
    assert lim.time_at_position_limit_s[1] == pytest.approx(on_stop.sum() * 1e-3)
    assert lim.min_margin_upper[1] == 0.0 and not lim.within_limits
    assert any("iiwa_joint_2" in v and "upper position limit" in v for v in lim.violations)
    # the task still holds, within the stop's reaction on the rest of the arm
    assert np.max(np.abs(result.e[result.t >= 1.0])) < 5e-3
    # the same on an ideal plant goes beyond the limit
    ideal = tf.simulate(plant, controller, reference, q0=q0, engine=engine,
                        settings=tf.SimulationSettings(duration_s=2.0, ideal_plant=True))
    assert ideal.q[:, 1].max() > limits.upper[1] + 0.2
    # with the joint-limit avoidance on (the default) and the default posture stiffness, the
    # null space keeps the shoulder off its stop (the posture still asks for the impossible,
    # so other joints may reach theirs: the stops hold them)
    avoiding = tf.FuzzySlidingModeController(
        plant, controller.gains, posture=tf.PostureGains(posture=beyond),
        torque_limit=robot.effort_limits)
    kept = tf.simulate(plant, avoiding, reference, q0=q0, engine=engine,
                       settings=tf.SimulationSettings(duration_s=2.0))
    lim = tf.compute_metrics(kept, settling_window=1.0).limits
    assert lim.time_at_position_limit_s[1] == 0 and 0 < lim.min_margin_upper[1] < 0.3
    assert np.all(kept.q <= limits.upper) and np.all(kept.q >= limits.lower)


def test_effort_saturates_in_the_plant_whatever_the_command():
    robot = tf.load_robot("two_link")
    plant = robot.task_model()
    model = pin.Model(robot.model)
    model.effortLimit = np.array([300.0, 60.0])
    weak = tf.TaskSpaceModel(model, robot.frame, plant.axes)
    estimate = tf.load_robot("two_link", estimated=True).task_model()
    from taskspace_fsmc.paper.scenario import PaperScenario

    scenario = PaperScenario()
    q0, _ = scenario.initial_state()
    controller = tf.FuzzySlidingModeController(
        estimate, tf.FuzzySlidingModeController.default_gains(estimate, q0))
    result = tf.simulate(weak, controller, scenario.reference(), q0=q0,
                         settings=tf.SimulationSettings(duration_s=1.0), engine="python")
    assert np.max(np.abs(result.u[:, 1])) > 60.0  # asked for more ...
    assert np.max(np.abs(result.tau[:, 1])) == 60.0  # ... got the limit
    np.testing.assert_array_equal(result.tau, np.clip(result.u, -model.effortLimit,
                                                      model.effortLimit))
    lim = tf.compute_metrics(result, settling_window=0.5).limits
    assert lim.effort_limit_fraction[1] > 0 and not lim.within_limits


def test_start_beyond_a_limit_is_refused():
    plant = tf.load_robot(IIWA).task_model()
    q0 = np.array(IIWA_Q0)
    q0[3] = -2.5
    controller = tf.FuzzySlidingModeController(plant, tf.FSMCGains(lam=[20] * 3, K=[10] * 3,
                                                                    A=[30] * 3))
    with pytest.raises(tf.InvalidParameterError, match="iiwa_joint_4.*lower position limit"):
        tf.simulate(plant, controller, tf.PointToPoint(plant.position(q0), plant.position(q0),
                                                       1.0), q0=q0,
                    settings=tf.SimulationSettings(duration_s=0.1))


def test_non_redundant_task_beyond_a_limit_is_reported_before_the_run():
    """The two-link arm with its elbow limited below what the circle needs: time, joint, limit."""
    from taskspace_fsmc.paper.scenario import PaperScenario

    robot = tf.load_robot("two_link")
    model = pin.Model(robot.model)
    scenario = PaperScenario()
    q0, _ = scenario.initial_state()
    model.upperPositionLimit = np.array([6.2832, q0[1] + 0.05])
    plant = tf.TaskSpaceModel(model, robot.frame, robot.task_axes)
    controller = tf.FuzzySlidingModeController(
        plant, tf.FuzzySlidingModeController.default_gains(plant, q0))
    with pytest.raises(tf.JointLimitError) as info:
        tf.simulate(plant, controller, scenario.reference(), q0=q0,
                    settings=tf.SimulationSettings(duration_s=4.0))
    err = info.value
    assert err.joint == "joint2" or err.joint.endswith("2")
    assert err.limit == pytest.approx(q0[1] + 0.05)
    assert 0 < err.time < 4.0 and f"t = {err.time:.4f} s" in str(err)
    # an ideal plant has no stops to run into: no such check
    tf.simulate(plant, controller, scenario.reference(), q0=q0,
                settings=tf.SimulationSettings(duration_s=0.2, ideal_plant=True))


def test_null_space_posture_compensates_gravity():
    """Holding the end-effector still, the h term keeps the redundant arm's posture."""
    robot = tf.load_robot(IIWA)
    plant = robot.task_model()
    q0 = np.array(IIWA_Q0)
    x0 = plant.position(q0)
    drift = {}
    for compensate in (True, False):
        controller = tf.FuzzySlidingModeController(
            plant, moderate_gains(plant, q0),
            posture=tf.PostureGains(compensate=compensate, limit_gain=0.0))
        result = tf.simulate(plant, controller, tf.PointToPoint(x0, x0, 1.0), q0=q0,
                             settings=tf.SimulationSettings(duration_s=1.0, ideal_plant=True))
        drift[compensate] = np.max(np.abs(result.q - q0))
    assert drift[True] < 0.02 < drift[False]


def test_limit_avoidance_pushes_away_from_a_limit():
    plant = tf.load_robot(IIWA).task_model()
    controller = tf.FuzzySlidingModeController(plant, tf.FSMCGains(lam=[20] * 3, K=[10] * 3,
                                                                    A=[30] * 3))
    q = np.array(IIWA_Q0)
    assert np.all(controller.limit_acceleration(q) == 0)  # far from every limit
    accelerations = []
    for distance in (0.25, 0.1, 0.01, -0.1):  # to joint 6's upper limit
        q[5] = 2.0944 - distance
        a = controller.limit_acceleration(q)
        assert np.count_nonzero(a) == 1 and a[5] < 0
        accelerations.append(-a[5])
    assert accelerations == sorted(accelerations)  # grows toward the limit, bounded beyond
    assert accelerations[-1] == pytest.approx(19 * controller.posture.limit_gain)


def test_torque_rate_limit_and_anti_windup():
    """The rate limit bounds the command's steps; the offset is zero unless the command clips."""
    robot = tf.load_robot(IIWA)
    plant = robot.task_model()
    q0 = np.array(IIWA_Q0)
    x0 = plant.position(q0)
    reference = tf.PointToPoint(x0, x0 + np.array([0.0, 0.15, -0.1]), duration=0.6, t0=0.1)
    gains = tf.FuzzySlidingModeController.default_gains(plant, q0)
    free = tf.simulate(plant, tf.FuzzySlidingModeController(plant, gains), reference, q0=q0,
                       settings=tf.SimulationSettings(duration_s=1.5))
    assert np.all(free.windup_offset == 0)
    rate = 50.0  # N m/s: the free run's peak is 121 N m/s on joint 2
    limited = tf.simulate(plant, tf.FuzzySlidingModeController(
        plant, gains, torque_rate_limit=rate), reference, q0=q0,
        settings=tf.SimulationSettings(duration_s=1.5))
    steps = np.abs(np.diff(limited.u, axis=0))
    assert steps.max() <= rate * 1e-3 * (1 + 1e-9)
    assert np.abs(limited.windup_offset).max() > 0
    lim = tf.compute_metrics(limited, settling_window=1.0).limits
    assert lim.torque_rate_limit_Nm_s == [rate] * 7
    assert max(lim.peak_torque_rate_Nm_s) <= rate * (1 + 1e-9)


def test_paper_runs_are_the_same_on_the_ideal_plant():
    """The paper arm's URDF limits (+-6.2832 rad, 2000 N m) never act in the paper's steps."""
    from taskspace_fsmc.paper import arm as paper
    from taskspace_fsmc.paper.scenario import PaperScenario, table_gains

    scenario = PaperScenario()
    plant = tf.load_robot("two_link").task_model()
    estimate = tf.load_robot("two_link", estimated=True).task_model()
    q0, _ = scenario.initial_state()
    for cls, table, fuzzy, dist in (
            (tf.SlidingModeController, paper.TABLE_II, False,
             tf.ConstantDisturbance(scenario.constant_disturbance_N)),
            (tf.FuzzySlidingModeController, paper.TABLE_III, True,
             scenario.challenging_disturbance)):
        runs = [tf.simulate(plant, cls(estimate, table_gains(table, fuzzy)),
                            scenario.reference(), dist, q0=q0,
                            settings=tf.SimulationSettings(duration_s=scenario.duration_s,
                                                           ideal_plant=ideal))
                for ideal in (False, True)]
        np.testing.assert_array_equal(runs[0].q, runs[1].q)
        np.testing.assert_array_equal(runs[0].u, runs[1].u)
        lim = tf.compute_metrics(runs[0]).limits
        assert lim.within_limits, lim.violations


def acceptance(name: str, **spec):
    robot, q0 = ARMS[name]
    outcome = run_experiment(ExperimentSpec(
        robot=robot, q0=q0, duration_s=4.0, perturbation=tf.ModelPerturbation(mass_scale=1.1),
        **spec))
    return outcome, outcome.metrics


@pytest.mark.parametrize("name", list(ARMS))
def test_default_experiment_keeps_every_limit_and_tracks(name):
    """The issue's acceptance at the default 1 kHz: limits enforced, no joint beyond its limit,
    error < 1 mm (the xArm7 diverged here while the default gains were sized on the IK path
    alone: controllers/defaults.py, preview.py)."""
    outcome, m = acceptance(name)
    lim = m.limits
    assert lim.enforced and lim.within_limits, lim.violations
    assert min(v for v in lim.min_margin if v is not None) > 0
    assert sum(lim.time_at_position_limit_s) == 0 and max(lim.effort_limit_fraction) == 0
    assert max(m.max_abs_error_after_settling_m) < 1e-3
    limits = outcome.result.joint_limits
    x = limits.positions(outcome.result.q)[:, limits.has_position_limit]
    assert np.all(x > limits.lower[limits.has_position_limit])
    assert np.all(x < limits.upper[limits.has_position_limit])


def sliding_loop_rate(model, gains, configurations, dt=1e-3) -> float:
    """max over ``configurations`` of dt lambda_max(D_x^-1 (A + 2 K / gamma)): the discrete
    sliding loop's fastest eigenvalue per tick (it diverges, sign alternating, near 2)."""
    G = np.asarray(gains.A) + np.diag(2.0 * np.asarray(gains.K) / gains.gamma1)
    return max(dt * float(np.max(np.abs(np.linalg.eigvals(np.linalg.solve(
        model.evaluate(q, np.zeros(model.nv)).D_x, G))))) for q in configurations)


def test_default_gains_keep_the_sliding_loop_rate_where_the_xarm7_goes():
    """The xArm7's wrist drifts along its self-motion ~1.5 rad off the inverse-kinematics path,
    to a task inertia five times lighter in one direction. The defaults bound the loop rate
    at 0.6 on the estimate over the IK path and the preview (taskspace_fsmc.preview); on the
    plant (10 % lighter) along the run it stays below 0.7. Sized on the IK path alone, the
    same run's configurations take it past 1.5 (it diverged at 2)."""
    from taskspace_fsmc.controllers.defaults import sliding_scales
    from taskspace_fsmc.experiment import prepare
    from taskspace_fsmc.workspace import follow_reference

    outcome, m = acceptance("xarm7")
    setup = prepare(outcome.spec)
    visited = outcome.result.q[::20]
    assert sliding_loop_rate(outcome.plant, setup.gains, visited) < 0.7
    ik_path = follow_reference(setup.plant, setup.reference, setup.start.q, 4.0)[1::3]
    ik_only = sliding_scales(setup.estimate, setup.start.q, 1e-3, ik_path,
                             outcome.robot.effort_limits)
    ik_gains = tf.FSMCGains(lam=ik_only.lam, K=ik_only.K, A=ik_only.A,
                            gamma1=ik_only.boundary, gamma2=ik_only.boundary)
    assert sliding_loop_rate(outcome.plant, ik_gains, visited) > 1.5


def test_the_preview_follows_the_reference_on_redundant_arms_only():
    from taskspace_fsmc.experiment import prepare
    from taskspace_fsmc.preview import PREVIEW_SAMPLES, preview_configurations

    setup = prepare(ExperimentSpec(robot="xarm7", duration_s=4.0))
    configurations = preview_configurations(setup.estimate, setup.reference, setup.start.q,
                                            4.0)
    assert len(configurations) == PREVIEW_SAMPLES
    times = np.linspace(0.0, 4.0, PREVIEW_SAMPLES + 1)[1:]
    rest = np.zeros(setup.estimate.nv)
    for t, q in zip(times, configurations, strict=True):  # tracked to < 1 mm (PD 20 rad/s)
        e, _ = setup.estimate.error(setup.estimate.measure(q, rest), setup.reference.sample(t))
        assert np.linalg.norm(e) < 1e-3, (t, e)
    drift = max(np.max(np.abs(q - setup.start.q)) for q in configurations)
    assert drift > 0.5  # the self-motion that the inverse-kinematics path does not show
    planar = prepare(ExperimentSpec(robot="two_link", duration_s=2.0))  # 2 joints, 2 axes
    assert preview_configurations(planar.estimate, planar.reference, planar.start.q,
                                  2.0) == []


def test_simulate_writes_the_timeseries_and_reports_limits(tmp_path, capsys):
    from taskspace_fsmc.cli import main

    out = tmp_path / "run"
    assert main(["simulate", "--robot", IIWA, "--q0", ",".join(map(str, IIWA_Q0)),
                 "--duration", "1.0", "--torque-rate-limit", "1000", "--out", str(out)]) == 0
    line = capsys.readouterr().out
    assert "within limits: True" in line and "smallest position margin" in line
    assert "timeseries.npz" in line
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["within_limits"] is True and doc["limits"]["enforced"] is True
    assert doc["limits"]["torque_rate_limit_Nm_s"] == [1000.0] * 7
    data = np.load(out / "timeseries.npz")
    for key in ("t", "q", "qd", "x", "x_d", "e", "u", "tau", "joint_names", "axes", "units"):
        assert key in data.files, key
    assert data["q"].shape == (1001, 7) and data["x"].shape == (1001, 3)
    assert list(data["joint_names"]) == [f"iiwa_joint_{j}" for j in range(1, 8)]
    assert list(data["axes"]) == ["x", "y", "z"]
    assert np.all(np.abs(np.diff(data["u"], axis=0)) <= 1.0 * (1 + 1e-9))
    assert (out / "joints.png").is_file() and (out / "torques.png").is_file()
    assert not list(out.glob(".*.tmp"))
    ideal = tmp_path / "ideal"
    assert main(["simulate", "--robot", IIWA, "--q0", ",".join(map(str, IIWA_Q0)),
                 "--duration", "0.5", "--ideal-plant", "--out", str(ideal)]) == 0
    assert "ideal plant" in capsys.readouterr().out
    assert json.loads((ideal / "metrics.json").read_text())["limits"]["enforced"] is False
