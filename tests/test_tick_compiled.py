"""ControlLoop's compiled engine: one C++ call per tick, the same answers as the Python tick.

Checked: on two_link and the Panda (redundant: posture and joint-limit avoidance), for every
controller with a compiled law, the compiled tick equals the Python tick to 1e-12 relative
over a few hundred ticks with the torque, force and rate limits clipping (anti-windup acts);
a reference the kernel does not sample itself goes through Python's sample; a whole run of
our plant driven through the compiled tick matches simulate(engine="compiled"); the engine
choice refuses what it cannot run. The safety cases run on both engines in
tests/test_control_loop.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from drive import drive_our_plant

import taskspace_fsmc as tf
from taskspace_fsmc import experiment
from taskspace_fsmc.controllers import CONTROLLERS, FuzzySlidingModeController
from taskspace_fsmc.simulation import compiled

pytestmark = pytest.mark.skipif(not compiled.available(), reason="compiled kernel not built")

#: the controllers the kernel compiles (all four registered ones today)
COMPILED = sorted(name for name, cls in CONTROLLERS.items()
                  if compiled.supports_controller(cls))

#: relative agreement of the two engines: the same operations, so round-off only (the
#: Python path goes through numpy's LU where the kernel uses Cholesky and a fixed-size
#: eigensolver; measured differences are below 1e-13)
RTOL = 1e-12


def twin_loops(robot: str, controller: str, reference=None, **limits):
    """A Python and a compiled loop around two controllers built alike (each holds state)."""
    base = tf.ControlLoop.from_defaults(robot, controller=controller, engine="python")
    cls = type(base.controller)
    reference = reference if reference is not None else base.reference

    def make(engine: str) -> tf.ControlLoop:
        ctrl = cls(base.controller.model, base.controller.gains, **limits)
        return tf.ControlLoop(ctrl, reference, dt=base.dt, engine=engine,
                              torque_rate_limit=limits.get("torque_rate_limit"))

    return make("python"), make("compiled"), base.q0


def wandering_states(q0: np.ndarray, ticks: int, toward_limit: tuple[int, float] | None = None):
    """Smooth state sequences around q0; with toward_limit (joint, position) one joint drifts
    to that position, into its limit-avoidance zone."""
    k = np.arange(ticks)[:, None]
    phase = np.arange(q0.size)[None, :]
    q = q0 + 0.08 * np.sin(0.013 * k + phase)
    qd = 0.6 * np.cos(0.021 * k + 0.7 * phase)
    if toward_limit is not None:
        j, target = toward_limit
        q[:, j] = q0[j] + (target - q0[j]) * np.minimum(k[:, 0] / (0.7 * ticks), 1.0)
    return q, qd


def assert_same_command(py: tf.ControlLoop, cc: tf.ControlLoop) -> None:
    a, b = py.command, cc.command
    assert a is not None and b is not None
    for field in ("u", "F", "s", "e", "edot", "F_hat", "tau_null", "windup_offset"):
        x, y = getattr(a, field), getattr(b, field)
        scale = max(np.abs(x).max(), 1e-300)
        np.testing.assert_allclose(y, x, rtol=RTOL, atol=RTOL * scale, err_msg=field)
    assert a.clipped == b.clipped
    np.testing.assert_allclose(b.sigma_min, a.sigma_min, rtol=RTOL)
    np.testing.assert_allclose(b.damping, a.damping, rtol=RTOL, atol=1e-300)


@pytest.mark.parametrize("controller", COMPILED)
@pytest.mark.parametrize("robot", ["two_link", "panda"])
def test_compiled_tick_equals_python_tick(robot, controller):
    """300 ticks with every limit active: the torque clamp and the controller's rate limit
    clip (so the anti-windup offset grows and bleeds back), the loop's own rate limit acts,
    and on the Panda one joint runs into its joint-limit zone."""
    free, _, q0 = twin_loops(robot, controller)
    toward = None
    if robot == "panda":
        upper = free.controller.model.model.upperPositionLimit
        toward = (3, upper[3] - 0.02)  # the elbow, 0.02 rad from its stop
    qs, qds = wandering_states(q0, 300, toward)

    # limits that bind on part of the run only, so both anti-windup branches run: the force
    # limit from the free run, then the clamp on about a third of the ticks and the rate
    # limit on a few, from the run with the force limit
    forces = []
    free.reset()
    for k, (q, qd) in enumerate(zip(qs, qds, strict=True)):
        free(q, qd, k * free.dt)
        forces.append(np.abs(free.command.F).max())
    force_limit = np.percentile(forces, 30)
    bounded, _, _ = twin_loops(robot, controller, force_limit=force_limit)
    bounded.reset()
    u = np.array([bounded(q, qd, k * bounded.dt)
                  for k, (q, qd) in enumerate(zip(qs, qds, strict=True))])
    rate = np.percentile(np.abs(np.diff(u, axis=0)).max(axis=1), 95) / free.dt
    clamp = np.percentile(np.abs(u).max(axis=1), 70)
    py, cc, _ = twin_loops(robot, controller, torque_limit=clamp, force_limit=force_limit,
                           torque_rate_limit=rate)
    assert (py.engine, cc.engine) == ("python", "compiled")
    py.reset()
    cc.reset()
    clipped = forced = limit_push = 0
    for k, (q, qd) in enumerate(zip(qs, qds, strict=True)):
        t = k * py.dt
        np.testing.assert_allclose(cc(q, qd, t), py(q, qd, t), rtol=RTOL,
                                   atol=RTOL * np.abs(py.command.u).max())
        assert_same_command(py, cc)
        clipped += py.command.clipped
        forced += bool(np.any(np.abs(py.command.F) == force_limit))
        if robot == "panda":
            limit_push += np.abs(py.controller.limit_acceleration(q, qd)).max() > 0
    assert 0 < clipped < 300 and forced > 0  # the limits acted, and not on every tick
    assert robot == "two_link" or limit_push > 0


def test_user_measurement_and_a_sampled_reference_match_too():
    """The user's sensed end-effector, and a reference only Python samples (tabulated)."""
    base = tf.ControlLoop.from_defaults("two_link", engine="python")
    t_grid = np.linspace(0.0, 1.0, 11)
    x0 = base.reference.sample(0.0).x
    table = tf.TabulatedReference(t_grid, x0 + 0.05 * np.c_[np.sin(t_grid), t_grid ** 2])
    py, cc, q0 = twin_loops("two_link", "fsmc", reference=table)
    assert not cc._tick_samples_reference
    qs, qds = wandering_states(q0, 200)
    py.reset()
    cc.reset()
    for k, (q, qd) in enumerate(zip(qs, qds, strict=True)):
        sensed = tf.task_measurement(py.controller.model.measure(q, qd).position + 1e-4,
                                     twist=[0.01, 0.0, 0.0])
        t = k * py.dt
        np.testing.assert_allclose(cc(q, qd, t, measurement=sensed),
                                   py(q, qd, t, measurement=sensed), rtol=RTOL)
        assert_same_command(py, cc)


@pytest.mark.parametrize("robot, seconds", [("two_link", 1.0), ("panda", 0.5)])
def test_a_run_through_the_compiled_tick_matches_simulate_compiled(robot, seconds):
    """Our plant stepped in Python, the compiled tick as its controller, the true arm's
    measurement as simulate's sensor: the torques of simulate(engine="compiled")."""
    spec = experiment.ExperimentSpec(robot=robot, duration_s=seconds, settling_window_s=0.2)
    outcome = experiment.run_experiment(spec)
    assert outcome.result.engine == "compiled"
    loop = tf.ControlLoop.from_defaults(robot, duration_s=seconds, settling_window_s=0.2,
                                        engine="compiled")
    u = drive_our_plant(loop, spec, outcome)
    np.testing.assert_allclose(u, outcome.result.u, rtol=1e-9,
                               atol=1e-9 * np.abs(outcome.result.u).max())


def test_engine_choice():
    class Retuned(FuzzySlidingModeController):  # a subclass: its law may differ
        name = "retuned"

    base = tf.ControlLoop.from_defaults("two_link")
    assert base.engine == "compiled"
    ctrl = Retuned(base.controller.model, base.controller.gains)
    assert tf.ControlLoop(ctrl, base.reference).engine == "python"
    with pytest.raises(tf.EngineUnavailableError, match="no compiled law"):
        tf.ControlLoop(ctrl, base.reference, engine="compiled")
    with pytest.raises(tf.InvalidParameterError, match="not known"):
        tf.ControlLoop(ctrl, base.reference, engine="fast")
    # called directly, the compiled tick refuses with the same named error
    with pytest.raises(tf.EngineUnavailableError, match="no compiled law"):
        compiled.control_tick(ctrl, base.reference, dt=1e-3, max_gap_periods=10.0,
                              torque_limit=None, torque_rate_limit=None)


def test_no_command_before_the_first_tick():
    loop = tf.ControlLoop.from_defaults("two_link", engine="compiled")
    assert loop.command is None
    with pytest.raises(RuntimeError, match="no tick"):
        loop._tick.command()  # the extension refuses too (it has no command to give)
    loop(loop.q0, np.zeros(2), 0.0)
    assert loop.command is not None and loop.command.u.shape == (2,)
    loop.reset()
    assert loop.command is None


def test_lists_integer_and_strided_states_give_the_same_torque():
    """The compiled tick reads float64 arrays in place and converts anything else first."""
    loop = tf.ControlLoop.from_defaults("panda", engine="compiled")
    q = np.round(loop.q0, 1)
    states = [(q, np.zeros(7)), (q.tolist(), [0] * 7), (q, np.zeros(7, dtype=int)),
              (np.repeat(q, 2)[::2], np.zeros(14)[::2])]
    torques = []
    for qs, qds in states:
        loop.reset()
        torques.append(loop(qs, qds, 0.0))
    for tau in torques[1:]:
        np.testing.assert_array_equal(tau, torques[0])


@pytest.mark.parametrize("robot, options", [
    ("ur5", {"task": "pose"}),                                    # PoseReference(Circle)
    ("panda", {"trajectory": "point-to-point", "duration_s": 1.0,
               "settling_window_s": 0.5}),                            # PointToPoint
])
def test_pose_and_point_to_point_references_are_sampled_in_cpp_alike(robot, options):
    py = tf.ControlLoop.from_defaults(robot, engine="python", **options)
    cc = tf.ControlLoop.from_defaults(robot, engine="compiled", **options)
    assert cc._tick_samples_reference  # the C++ sampler, not Python's
    qs, qds = wandering_states(py.q0, 400)
    py.reset()
    cc.reset()
    for k, (q, qd) in enumerate(zip(qs, qds, strict=True)):
        t = k * py.dt  # through t0 = 0.2 s of the point-to-point move
        np.testing.assert_allclose(cc(q, qd, t), py(q, qd, t), rtol=RTOL,
                                   atol=RTOL * np.abs(py.command.u).max())
        assert_same_command(py, cc)
