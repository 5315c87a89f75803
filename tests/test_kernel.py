"""The compiled kernel gives the Python path's trajectories, metrics and errors.

Agreement is measured per recorded field as max|kernel - python| / max|python| (a normwise
relative difference, so entries that cross zero do not blow it up) and must stay below 1e-9.
Both paths run the same Pinocchio calls in the same order; what differs is LAPACK (numpy) vs
Eigen for the small solves and summation orders, about 1e-16 per step, and the closed loop
does not amplify it: measured differences are 1e-13 or less.

SMC's sgn(s) could in principle flip where |s| is within round-off of zero at a tick and
then the runs part by a bounded amount. On the horizons below no flip happens (the measured
difference stays at 1e-14): it would need |s| < ~1e-13 m/s at one of a few thousand ticks,
while the chattering SMC's |s| at the ticks is spread over ~1e-3 m/s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from moderate import moderate_gains

import taskspace_fsmc as tf
from taskspace_fsmc.controllers import default_gains
from taskspace_fsmc.paper import arm as paper
from taskspace_fsmc.paper.scenario import PaperScenario, table_gains
from taskspace_fsmc.simulation import compiled as kernel
from taskspace_fsmc.simulation import simulate

needs_kernel = pytest.mark.skipif(not kernel.available(),
                                  reason=f"compiled kernel not built: {kernel.IMPORT_ERROR}")

TOL = 1e-9
#: with the limits acting (stops, saturation, rate limit, anti-windup): the issue's bound
LIMITS_TOL = 1e-10
FIELDS = ("q", "qd", "x", "xdot", "e", "s", "F", "F_hat", "u", "tau_null", "sigma_min",
          "damping", "disturbance", "x_d", "xdot_d", "xddot_d", "tau", "windup_offset")
IIWA = str(Path(__file__).parent / "fixtures" / "iiwa14.urdf")
IIWA_Q0 = np.array([0.0, 0.6, 0.0, -1.4, 0.0, 0.9, 0.0])
CLASSES = {"smc": tf.SlidingModeController, "fsmc": tf.FuzzySlidingModeController,
           "bl-smc": tf.BoundaryLayerSMC, "ct-pd": tf.ComputedTorquePD}


def relative_difference(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = np.max(np.abs(b)) if b.size else 0.0
    diff = np.max(np.abs(a - b)) if b.size else 0.0
    return float(diff / scale) if scale > 0 else float(diff)


def assert_same_run(plant, controller, reference, disturbance, q0, settings, tol=TOL, **kw):
    expected = simulate(plant, controller, reference, disturbance, q0=q0, settings=settings,
                        engine="python", **kw)
    got = kernel.simulate_compiled(plant, controller, reference, disturbance, q0=q0,
                                   settings=settings, **kw)
    worst = {f: relative_difference(getattr(got, f), getattr(expected, f)) for f in FIELDS}
    assert max(worst.values()) < tol, worst
    # the condition number is a diagnostic computed by another SVD: looser
    assert relative_difference(got.lambda_condition, expected.lambda_condition) < 1e-7
    np.testing.assert_array_equal(got.t, expected.t)
    assert (got.controller, got.gains, got.axes) == (expected.controller, expected.gains,
                                                     expected.axes)
    return expected, got


def paper_setup():
    scenario = PaperScenario()
    plant = tf.load_robot("two_link").task_model()
    estimate = tf.load_robot("two_link", estimated=True).task_model()
    q0, _ = scenario.initial_state()
    return scenario, plant, estimate, q0


def arm_setup(name: str):
    robot = tf.load_robot(name)
    plant = robot.task_model()
    estimate = plant.with_model(
        tf.ModelPerturbation(mass_scale=1.1, length_scale=1.01).estimated_model(robot.model))
    q0 = robot.home_q
    x0 = plant.position(q0)
    reference = tf.Circle(center=x0 + np.array([0.0, 0.05, 0.0]), radius=0.05, period=2.0,
                          plane=(1, 2), phase=-np.pi / 2, ramp=0.5)
    return plant, estimate, q0, reference


@needs_kernel
@pytest.mark.parametrize("step", ["smc", "fsmc", "ofsmc"])
def test_paper_steps_match_python(step):
    """Steps 1-3 of the paper over 3 s (Step 3 crosses the disturbance's step at t = 2 s)."""
    scenario, plant, estimate, q0 = paper_setup()
    table = paper.TABLE_III if step == "ofsmc" else paper.TABLE_II
    fuzzy = step != "smc"
    cls = tf.FuzzySlidingModeController if fuzzy else tf.SlidingModeController
    disturbance = (scenario.challenging_disturbance if step == "ofsmc"
                   else tf.ConstantDisturbance(scenario.constant_disturbance_N))
    assert_same_run(plant, cls(estimate, table_gains(table, fuzzy)), scenario.reference(),
                    disturbance, q0, tf.SimulationSettings(duration_s=3.0))


@needs_kernel
@pytest.mark.parametrize("kind", ["bl-smc", "ct-pd"])
def test_paper_arm_baselines_match_python(kind):
    scenario, plant, estimate, q0 = paper_setup()
    controller = CLASSES[kind](estimate, default_gains(kind, estimate, q0))
    assert_same_run(plant, controller, scenario.reference(), scenario.challenging_disturbance,
                    q0, tf.SimulationSettings(duration_s=1.0))


@needs_kernel
@pytest.mark.parametrize("arm", ["ur5", "panda"])
@pytest.mark.parametrize("kind", list(CLASSES))
def test_spatial_arms_match_python(arm, kind):
    """3-D position tasks; Panda is redundant, so the null-space posture torque is checked."""
    plant, estimate, q0, reference = arm_setup(arm)
    controller = CLASSES[kind](estimate, default_gains(kind, estimate, q0))
    expected, _ = assert_same_run(plant, controller, reference, tf.ConstantDisturbance([2, 2, 2]),
                                  q0, tf.SimulationSettings(duration_s=0.6))
    if arm == "panda":
        assert np.max(np.abs(expected.tau_null)) > 0


@needs_kernel
def test_limits_integrators_and_plant_effects_match_python():
    """Torque and force limits, semi-implicit Euler with substeps, friction, noise, delay."""
    scenario, plant, estimate, q0 = paper_setup()
    controller = tf.FuzzySlidingModeController(
        estimate, table_gains(paper.TABLE_II, True), torque_limit=[1300, 260],
        force_limit=[120, 1000])
    effects = tf.PlantEffects(viscous=0.3, coulomb=0.5, position_noise_m=1e-4,
                              velocity_noise=1e-3, delay_steps=2, seed=3)
    for integrator, substeps in (("rk4", 2), ("semi-implicit-euler", 3)):
        settings = tf.SimulationSettings(duration_s=1.0, integrator=integrator, substeps=substeps)
        expected, _ = assert_same_run(plant, controller, scenario.reference(),
                                      scenario.challenging_disturbance, q0, settings,
                                      plant_effects=effects)
    assert np.max(np.abs(expected.u[:, 0])) == pytest.approx(1300.0)  # the limit acted


@needs_kernel
def test_pose_task_matches_python():
    """Orientation rows: log3(R R_d^T) errors, rotation vectors in x, rotation noise."""
    robot = tf.load_robot("ur5")
    plant = robot.task_model(axes="pose")
    q0 = robot.home_q
    R0 = plant.orientation(q0)
    reference = tf.PoseReference(tf.Circle(plant.position(q0)[:3], 0.03, 2.0, plane=(1, 2),
                                           ramp=0.5), R0, plant.axes)
    controller = tf.FuzzySlidingModeController(plant, default_gains("fsmc", plant, q0))
    assert_same_run(plant, controller, reference, None, q0, tf.SimulationSettings(duration_s=0.4),
                    plant_effects=tf.PlantEffects(rotation_noise_rad=1e-4, seed=1))


@needs_kernel
def test_batch_metrics_match_compute_metrics_and_threads_agree():
    scenario, plant, estimate, q0 = paper_setup()
    base = paper.TABLE_III
    gains = [tf.FSMCGains(**{**base, "K": np.asarray(base["K"]) * f}) for f in (0.5, 1.0, 1.5)]
    settings = tf.SimulationSettings(duration_s=1.5)
    dist = scenario.challenging_disturbance
    batch = kernel.rollout_batch(plant, estimate, "fsmc", gains, scenario.reference(), dist,
                                 q0, None, settings, threads=2, settling_window=0.5)
    serial = kernel.rollout_batch(plant, estimate, "fsmc", gains, scenario.reference(), dist,
                                  q0, None, settings, threads=1, settling_window=0.5)
    assert batch == serial  # threads change nothing, to the bit
    for g, got in zip(gains, batch, strict=True):
        result = simulate(plant, tf.FuzzySlidingModeController(estimate, g),
                          scenario.reference(), dist, q0=q0, settings=settings,
                          engine="python")
        expected = tf.compute_metrics(result, settling_window=0.5).to_dict()
        assert got["ok"] and got["error"] is None
        metrics_agree(got, expected, TOL)


@needs_kernel
def test_stops_like_the_python_path():
    """A bound crossed or a singularity: same error class, time and message as simulate()."""
    scenario, plant, estimate, q0 = paper_setup()
    controller = tf.SlidingModeController(estimate, table_gains(paper.TABLE_II, False))
    # check_reference=False: the pre-run check would refuse min_singular_value=0.9 first
    for settings in (tf.SimulationSettings(duration_s=1.0, max_error=0.015),
                     tf.SimulationSettings(duration_s=1.0, min_singular_value=0.9,
                                           check_reference=False),
                     tf.SimulationSettings(duration_s=1.0, max_joint_velocity=0.3)):
        with pytest.raises(tf.SimulationError) as python_error:
            simulate(plant, controller, scenario.reference(), None, q0=q0, settings=settings,
                     engine="python")
        with pytest.raises(type(python_error.value)) as kernel_error:
            kernel.simulate_compiled(plant, controller, scenario.reference(), None, q0=q0,
                                     settings=settings)
        assert str(kernel_error.value) == str(python_error.value)
        assert kernel_error.value.time == python_error.value.time
        (entry,) = kernel.rollout_batch(plant, estimate, "smc", [controller.gains],
                                        scenario.reference(), None, q0, None, settings,
                                        settling_window=0.5)
        assert not entry["ok"] and entry["error"] == str(python_error.value)
        assert entry["error_type"] == type(python_error.value).__name__
        assert np.isnan(entry["mrse_m"])


def test_a_law_the_kernel_does_not_have_is_refused_by_name():
    class Retuned(tf.SlidingModeController):  # a subclass: its law may differ from smc's
        name = "retuned-smc"

    _, plant, estimate, _ = paper_setup()
    controller = Retuned(estimate, table_gains(paper.TABLE_II, False))
    assert not kernel.supports(plant, controller)
    with pytest.raises(tf.EngineUnavailableError, match="cannot run this set-up"):
        kernel.simulate_compiled(plant, controller, tf.Circle([0.9, 0.9], 0.2, 4.0),
                                 q0=np.array([0.5, 1.5]))


def test_falls_back_without_the_extension(monkeypatch):
    _, plant, estimate, _ = paper_setup()
    controller = tf.SlidingModeController(estimate, table_gains(paper.TABLE_II, False))
    monkeypatch.setattr(kernel, "_kernel", None)
    assert not kernel.available()
    assert not kernel.supports(plant, controller)
    assert "not built" in kernel.unsupported_reason(plant, controller)
    with pytest.raises(tf.EngineUnavailableError, match="not available"):
        kernel.rollout_batch(plant, estimate, "smc", [controller.gains], tf.Circle(
            [0.9, 0.9], 0.2, 4.0), None, np.zeros(2), None, None)


@needs_kernel
def test_supports_only_the_compiled_controllers():
    _, plant, estimate, _ = paper_setup()

    class Custom(tf.SlidingModeController):
        def switching(self, s):
            return np.tanh(s)

    gains = table_gains(paper.TABLE_II, False)
    assert kernel.supports(plant, tf.SlidingModeController(estimate, gains))
    assert not kernel.supports(plant, Custom(estimate, gains))
    assert "Custom" in kernel.unsupported_reason(plant, Custom(estimate, gains))
    assert kernel.supports(plant, tf.ComputedTorquePD)
    assert not kernel.supports(plant, Custom)


@needs_kernel
def test_simulate_uses_the_kernel_by_default_and_says_so():
    scenario, plant, estimate, q0 = paper_setup()
    controller = tf.FuzzySlidingModeController(estimate, table_gains(paper.TABLE_II, True))
    settings = tf.SimulationSettings(duration_s=0.3)
    auto = simulate(plant, controller, scenario.reference(), None, q0=q0, settings=settings)
    python = simulate(plant, controller, scenario.reference(), None, q0=q0, settings=settings,
                      engine="python")
    assert auto.engine == "compiled" and python.engine == "python"
    assert relative_difference(auto.q, python.q) < TOL
    with pytest.raises(tf.InvalidParameterError, match="engine"):
        simulate(plant, controller, scenario.reference(), None, q0=q0, settings=settings,
                 engine="fast")


def metrics_agree(got: dict, expected: dict, tol: float) -> None:
    """A kernel metrics dict against compute_metrics().to_dict(), key by key."""
    for key, value in expected.items():
        if key == "stability":
            continue
        if key == "limits":
            for k, v in value.items():
                if isinstance(v, (bool, str)) or v is None or k in ("joint_names", "violations",
                                                                      "position_units"):
                    assert got[key][k] == v, k
                    continue
                g = [np.nan if x is None else x for x in got[key][k]]
                e = [np.nan if x is None else x for x in v]
                np.testing.assert_array_equal(np.isnan(g), np.isnan(e))
                assert relative_difference(np.nan_to_num(g), np.nan_to_num(e)) < tol, k
            continue
        if key in ("convergence_time_s", "mrse_orientation_rad", "axes", "position_axes",
                   "orientation_axes", "units") or value == []:
            assert got[key] == value, key
            continue
        assert relative_difference(got[key], value) < tol, key


def iiwa_setup(effort_scale: float = 1.0):
    """The 7-DOF iiwa-like fixture: plant (effort limits scaled), estimate, reference."""
    robot = tf.load_robot(IIWA)
    model = pin.Model(robot.model)
    model.effortLimit = model.effortLimit * effort_scale
    plant = tf.TaskSpaceModel(model, robot.frame, "position")
    estimate = plant.with_model(tf.ModelPerturbation(mass_scale=1.1).estimated_model(model))
    x0 = plant.position(IIWA_Q0)
    reference = tf.Circle(center=x0 - np.array([0.0, 0.1, 0.0]), radius=0.1, period=2.0,
                          plane=(1, 2), ramp=0.3)
    return plant, estimate, reference


@needs_kernel
def test_limits_active_match_python_to_1e10():
    """Stops, effort saturation in the plant, the torque-rate limit and the anti-windup, all
    acting: the two engines agree to 1e-10 (series and metrics)."""
    plant, estimate, reference = iiwa_setup(effort_scale=0.3)
    beyond = IIWA_Q0.copy()
    beyond[3] = -3.0  # the elbow's posture 0.9 rad past its limit: it hits its stop
    posture = tf.PostureGains(posture=beyond, kp=100.0, limit_gain=0.0)
    controller = tf.FuzzySlidingModeController(
        estimate, moderate_gains(estimate, IIWA_Q0), posture=posture,
        torque_rate_limit=1000.0)
    settings = tf.SimulationSettings(duration_s=1.5)
    expected, got = assert_same_run(plant, controller, reference, tf.ConstantDisturbance([5, 5, 5]),
                                    IIWA_Q0, settings, tol=LIMITS_TOL)
    m = tf.compute_metrics(expected, settling_window=0.5)
    lim = m.limits
    assert lim.enforced
    assert max(lim.time_at_position_limit_s) > 0  # a joint was driven onto its stop
    assert max(lim.effort_limit_fraction) > 0  # the plant saturated
    assert np.any(expected.tau != expected.u)
    assert np.max(np.abs(expected.windup_offset)) > 0  # the anti-windup acted
    assert np.all(np.abs(np.diff(expected.u, axis=0)) <= 1000.0 * 1e-3 * (1 + 1e-9))
    (entry,) = kernel.rollout_batch(
        plant, estimate, "fsmc", [controller.gains], reference,
        tf.ConstantDisturbance([5, 5, 5]), IIWA_Q0, None, settings, settling_window=0.5,
        posture=posture, torque_rate_limit=1000.0)
    metrics_agree(entry, m.to_dict(), LIMITS_TOL)
    metrics_agree(tf.compute_metrics(got, settling_window=0.5).to_dict(), m.to_dict(),
                  LIMITS_TOL)


@needs_kernel
def test_ideal_plant_matches_python_and_enforces_nothing():
    plant, estimate, reference = iiwa_setup()
    beyond = IIWA_Q0.copy()
    beyond[1] = 2.8  # the shoulder's posture 0.7 rad past its limit
    controller = tf.FuzzySlidingModeController(
        estimate, moderate_gains(estimate, IIWA_Q0),
        posture=tf.PostureGains(posture=beyond, kp=100.0, limit_gain=0.0))
    x0 = plant.position(IIWA_Q0)
    reference = tf.PointToPoint(x0, x0, 1.0)  # hold the end-effector; the posture pushes
    settings = tf.SimulationSettings(duration_s=1.0, ideal_plant=True)
    expected, _ = assert_same_run(plant, controller, reference, None, IIWA_Q0, settings,
                                  tol=LIMITS_TOL)
    np.testing.assert_array_equal(expected.tau, expected.u)
    lim = tf.compute_metrics(expected, settling_window=0.5).limits
    assert not lim.enforced and not lim.within_limits
    assert min(m for m in lim.min_margin if m is not None) < 0  # beyond a limit: no stop


def test_vectorised_disturbance_samples_equal_the_calls():
    """ChallengingDisturbance.sample_grid: the kernel's stage-time samples, as the Python
    engine's per-call values (the same operations elementwise; 1e-12 N allows a libm that
    rounds a vector sin differently)."""
    from taskspace_fsmc.disturbances import ChallengingDisturbance
    from taskspace_fsmc.simulation.compiled import _stage_times, sample_disturbance

    d = ChallengingDisturbance(dim=3)
    settings = tf.SimulationSettings(duration_s=8.0)
    times = _stage_times(settings).reshape(-1)
    expected = np.array([d(t) for t in times.tolist()])
    np.testing.assert_allclose(sample_disturbance(d, settings, 3), expected, rtol=0,
                               atol=1e-12)
    assert np.ptp(expected[(times > 7.0) & (times < 7.6)]) > 40  # the burst is in the grid
