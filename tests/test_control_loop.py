"""ControlLoop: the controller per tick, as a user drives it from their own loop.

Checked: it computes what simulate's controller computes (bit for bit on the same states), it
builds what `simulate --robot R` builds, every safety case raises its named error on both
engines (Python and compiled), and it drives a plant that is not ours (MuJoCo) to
sub-millimetre tracking. The two engines' agreement: tests/test_tick_compiled.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from drive import drive_our_plant

import taskspace_fsmc as tf
from taskspace_fsmc import experiment
from taskspace_fsmc.errors import NonFiniteResultError
from taskspace_fsmc.simulation import compiled


def two_link_loop(**options):
    return tf.ControlLoop.from_defaults("two_link", **options)


@pytest.fixture(params=["python", "compiled"])
def engine(request):
    """Each safety case runs on both engines: the same named error from each."""
    if request.param == "compiled" and not compiled.available():
        pytest.skip("compiled kernel not built")
    return request.param


def test_the_loop_computes_what_simulate_computes():
    """Driving our own plant through the loop reproduces simulate's run to round-off.

    The measurement is the true arm's (as simulate's sensor), so the two differ only in who
    calls the controller; 1e-12 relative allows for nothing but that."""
    loop = two_link_loop(duration_s=1.0, settling_window_s=0.5)
    spec = experiment.ExperimentSpec(robot="two_link", duration_s=1.0, settling_window_s=0.5)
    outcome = experiment.run_experiment(spec)
    us = drive_our_plant(loop, spec, outcome)
    np.testing.assert_allclose(us, outcome.result.u, rtol=1e-12, atol=1e-9)
    assert loop.command is not None and np.array_equal(loop.command.u, us[-1])


def test_from_defaults_builds_what_simulate_builds():
    spec = experiment.ExperimentSpec(robot="ur5", duration_s=2.0)
    outcome = experiment.run_experiment(spec)
    loop = tf.ControlLoop.from_defaults("ur5", duration_s=2.0)
    np.testing.assert_array_equal(loop.q0, outcome.result.q[0])
    assert loop.controller.gains.to_dict() == outcome.result.gains
    assert loop.reference.describe() == outcome.result.reference
    np.testing.assert_array_equal(loop.reference.sample(0.7).x, outcome.result.x_d[700])
    assert loop.dt == spec.dt_s and loop.joint_names[0] == "shoulder_pan_joint"
    assert len(loop.joint_names) == 6


@pytest.mark.parametrize("bad", [
    {"q": [np.nan, 1.0]}, {"qd": [0.0, np.inf]}, {"t": np.nan}, {"t": True}, {"q": [0.1]},
    {"measurement": tf.TaskMeasurement(np.array([0.9, 0.0, np.nan]), np.eye(3), np.zeros(6))},
    {"measurement": "here"},
])
def test_non_finite_or_misshapen_input_raises(bad, engine):
    loop = two_link_loop(engine=engine)
    loop.reset()
    args = {"q": loop.q0, "qd": np.zeros(2), "t": 0.0, **bad}
    with pytest.raises(tf.ControlLoopInputError):
        loop(args["q"], args["qd"], args["t"], measurement=args.get("measurement"))


def test_task_measurement_checks_its_parts():
    with pytest.raises(tf.ControlLoopInputError, match="shape"):
        tf.task_measurement([1.0, 2.0])
    with pytest.raises(tf.ControlLoopInputError, match="rotation matrix"):
        tf.task_measurement([0, 0, 0], rotation=2 * np.eye(3))
    m = tf.task_measurement([0.1, 0.2, 0.3], twist=[1.0, 0.0, 0.0])
    np.testing.assert_array_equal(m.velocity, [1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(m.rotation, np.eye(3))


@pytest.mark.parametrize("times, match", [
    ((0.0, -0.001), "backwards"), ((0.0, 0.0), "repeats"), ((0.0, 0.5), "jumped")])
def test_stale_repeated_or_late_ticks_raise(times, match, engine):
    loop = two_link_loop(engine=engine)
    loop.reset()
    loop(loop.q0, np.zeros(2), times[0])
    with pytest.raises(tf.TickTimingError, match=match):
        loop(loop.q0, np.zeros(2), times[1])
    loop.reset()  # a new run may start anywhere
    loop(loop.q0, np.zeros(2), times[1])


def test_torque_clamp_and_rate_limit_hold(engine):
    """The state jumps between two configurations every tick, so the law asks for torque
    jumps of hundreds of N m per tick; the limited loop moves by at most rate * dt."""
    rate, clamp = 50.0, 20.0  # N m/s, N m
    states = [np.array([0.5, 1.5708]), np.array([0.55, 1.52])]

    def torques(loop):
        loop.reset()
        return np.array([loop(states[k % 2], np.zeros(2), k * loop.dt) for k in range(40)])

    free = torques(two_link_loop(engine=engine))
    assert np.abs(np.diff(free, axis=0)).max() > 100 * rate * 1e-3  # what the law asks
    limited = torques(two_link_loop(torque_rate_limit=rate, engine=engine))
    # the step is exact up to the round-off of subtracting torques of this size
    slack = 4 * np.finfo(float).eps * np.abs(limited).max()
    assert np.abs(np.diff(limited, axis=0)).max() <= rate * 1e-3 + slack
    clamped = torques(two_link_loop(torque_limit=clamp, engine=engine))
    assert np.abs(clamped).max() <= clamp and np.abs(free).max() > clamp


def test_reset_forgets_the_posture_of_the_previous_run(engine):
    loop = tf.ControlLoop.from_defaults("panda", duration_s=2.0, engine=engine)
    qa = loop.q0
    qb = qa + 0.1
    loop.reset()
    loop(qa, np.zeros(7), 0.0)
    loop.reset()
    after_reset = loop(qb, np.zeros(7), 0.0).copy()
    fresh = tf.ControlLoop.from_defaults("panda", duration_s=2.0, engine=engine)
    fresh.reset()
    np.testing.assert_allclose(after_reset, fresh(qb, np.zeros(7), 0.0), rtol=1e-12)
    loop(qa, np.zeros(7), 0.001)  # no reset: the posture captured at qb pulls qa back
    assert loop.command is not None and np.abs(loop.command.tau_null).max() > 0


def test_drives_mujoco_on_panda_to_sub_millimetre_tracking():
    """5 s on the Panda in MuJoCo with the URDF's limits on, through the loop alone."""
    pytest.importorskip("mujoco")
    from taskspace_fsmc.simulation.mujoco_plant import MujocoPlant

    loop = tf.ControlLoop.from_defaults("panda", duration_s=5.0)
    robot = tf.load_robot("panda")
    plant_model = robot.task_model()
    spec = experiment.ExperimentSpec(robot="panda", duration_s=5.0)
    mj = MujocoPlant(robot.urdf_path, plant_model, experiment.build_disturbance(spec,
                                                                                plant_model))
    assert mj.mapped["limits"] and any(v for v in mj.mapped["joint_range"].values())
    q, qd = loop.q0.copy(), np.zeros(7)
    loop.reset()
    errors = []
    for k in range(5001):
        t = k * loop.dt
        tau = loop(q, qd, t, measurement=plant_model.measure(q, qd))
        errors.append(np.linalg.norm(loop.command.e))
        q, qd = mj.step(t, q, qd, tau, loop.dt, "rk4")
    lower, upper = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    assert max(errors[1000:]) < 1e-3  # m, after the 1 s settling window
    assert np.all(q >= lower - 1e-6) and np.all(q <= upper + 1e-6)


def test_an_overflowing_command_raises(engine):
    """Gains so large that the task force overflows: a named error, never a NaN torque."""
    from dataclasses import replace

    base = two_link_loop()
    gains = replace(base.controller.gains, K=np.full(2, 1e308), lam=np.full(2, 1e308))
    ctrl = type(base.controller)(base.controller.model, gains)
    loop = tf.ControlLoop(ctrl, base.reference, engine=engine)
    loop.reset()
    with pytest.raises(NonFiniteResultError), np.errstate(over="ignore", invalid="ignore"):
        loop(base.q0 + 0.1, np.ones(2), 0.0)


def test_the_loop_is_called_with_the_time_after_a_raise(engine):
    """A refused tick changes nothing: the next good tick is computed as if it never came."""
    loop, clean = two_link_loop(engine=engine), two_link_loop(engine=engine)
    sensed = tf.task_measurement([0.9, 0.1, 0.0])
    loop.reset()
    clean.reset()
    loop(loop.q0, np.zeros(2), 0.0)
    clean(loop.q0, np.zeros(2), 0.0)
    with pytest.raises(tf.TickTimingError):
        loop(loop.q0, np.zeros(2), 0.0, measurement=sensed)
    np.testing.assert_array_equal(loop(loop.q0, np.zeros(2), 0.001),
                                  clean(loop.q0, np.zeros(2), 0.001))


@pytest.mark.parametrize("script", ["your_robot_loop.py", "mujoco_loop.py"])
def test_examples_run(script):
    import subprocess
    import sys
    from pathlib import Path

    if script == "mujoco_loop.py":
        pytest.importorskip("mujoco")
    path = Path(__file__).resolve().parent.parent / "examples" / script
    run = subprocess.run([sys.executable, str(path)], capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    mm = float(run.stdout.split("error")[-1].split()[-2])
    assert mm < 1.0, run.stdout  # tracks below a millimetre
