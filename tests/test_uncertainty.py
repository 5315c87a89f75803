"""Model perturbations and plant-only effects: documented, seeded, repeatable."""

from __future__ import annotations

import numpy as np
import pytest

import taskspace_fsmc as tf
from taskspace_fsmc.uncertainty import ModelPerturbation, PlantEffects, write_perturbed_urdf


def total_mass(model):
    return sum(model.inertias[j].mass for j in range(1, model.njoints))


def test_mass_and_length_scaling():
    robot = tf.load_robot("ur5")
    est = ModelPerturbation(mass_scale=1.1, length_scale=1.05).estimated_model(robot.model)
    assert total_mass(est) == pytest.approx(1.1 * total_mass(robot.model))
    for j in range(1, robot.model.njoints):
        assert np.allclose(est.jointPlacements[j].translation,
                           1.05 * robot.model.jointPlacements[j].translation)
    assert total_mass(robot.model) == pytest.approx(total_mass(tf.load_robot("ur5").model))


def test_jitter_and_com_shift_are_seeded():
    model = tf.load_robot("panda").model
    a = ModelPerturbation(mass_jitter=0.2, com_shift_m=0.01, seed=3).estimated_model(model)
    b = ModelPerturbation(mass_jitter=0.2, com_shift_m=0.01, seed=3).estimated_model(model)
    c = ModelPerturbation(mass_jitter=0.2, com_shift_m=0.01, seed=4).estimated_model(model)
    masses = lambda m: np.array([m.inertias[j].mass for j in range(1, m.njoints)])  # noqa
    assert np.array_equal(masses(a), masses(b)) and not np.array_equal(masses(a), masses(c))
    shift = [np.linalg.norm(a.inertias[j].lever - model.inertias[j].lever)
             for j in range(1, model.njoints) if model.inertias[j].mass > 0]
    assert np.allclose(shift, 0.01)


def test_payload_is_in_the_true_model_only():
    robot = tf.load_robot("ur5")
    p = ModelPerturbation(payload_kg=2.0)
    true = p.true_model(robot.model, robot.frame)
    assert total_mass(true) == pytest.approx(total_mass(robot.model) + 2.0)
    assert total_mass(p.estimated_model(robot.model)) == pytest.approx(total_mass(robot.model))


@pytest.mark.parametrize("kwargs", [dict(mass_scale=0), dict(mass_jitter=1.0),
                                    dict(length_scale=-1), dict(payload_kg=-1)])
def test_bad_perturbations(kwargs):
    with pytest.raises(tf.InvalidParameterError):
        ModelPerturbation(**kwargs)
    with pytest.raises(tf.InvalidParameterError, match="unknown uncertainty keys"):
        ModelPerturbation.from_dict({"mass": 1.1})


def test_perturbed_urdf_loads_with_the_scaled_masses(tmp_path):
    robot = tf.load_robot("ur5")
    out = write_perturbed_urdf(robot.urdf_path, ModelPerturbation(mass_scale=1.2),
                               tmp_path / "ur5_est.urdf")
    est = tf.load_robot(str(out))
    assert total_mass(est.model) == pytest.approx(1.2 * total_mass(robot.model), rel=1e-6)


def run_two_link(effects):
    from taskspace_fsmc.paper import arm as paper
    from taskspace_fsmc.paper.scenario import PaperScenario, table_gains

    sc = PaperScenario()
    plant = tf.load_robot("two_link").task_model()
    est = tf.load_robot("two_link", estimated=True).task_model()
    ctrl = tf.FuzzySlidingModeController(est, table_gains(paper.TABLE_II, fuzzy=True))
    q0, _ = sc.initial_state()
    return tf.simulate(plant, ctrl, sc.reference(), q0=q0, plant_effects=effects,
                       settings=tf.SimulationSettings(duration_s=0.5))


def test_friction_noise_delay_change_the_run_and_repeat_exactly():
    clean = run_two_link(None)
    effects = PlantEffects(viscous=2.0, coulomb=3.0, position_noise_m=1e-4,
                           velocity_noise=1e-3, delay_steps=2, seed=7)
    a, b = run_two_link(effects), run_two_link(effects)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.u, b.u)
    assert not np.allclose(a.u, clean.u)
    c = run_two_link(PlantEffects(position_noise_m=1e-4, seed=8))
    assert not np.array_equal(c.u, run_two_link(PlantEffects(position_noise_m=1e-4, seed=9)).u)


def test_friction_torque_and_validation():
    eff = PlantEffects(viscous=2.0, coulomb=3.0, coulomb_velocity=0.01)
    qd = np.array([-1.0, 0.0, 1.0])
    assert np.allclose(eff.friction_torque(qd), [2 + 3, 0, -2 - 3], atol=1e-9)
    with pytest.raises(tf.InvalidParameterError, match="delay_steps"):
        PlantEffects(delay_steps=1.5)
    with pytest.raises(tf.InvalidParameterError, match="coulomb_velocity"):
        PlantEffects(coulomb_velocity=0)


def test_delay_holds_the_oldest_sample():
    from taskspace_fsmc.model import TaskMeasurement

    sensor = PlantEffects(delay_steps=2).sensor()
    seen = [sensor(TaskMeasurement(np.full(3, k), np.eye(3), np.zeros(6))).position[0]
            for k in range(6)]
    assert seen == [0, 0, 0, 1, 2, 3]
