"""A tuning run is a scenario plus its result: best_gains.json reruns to the same MRSE."""

from __future__ import annotations

import json

import numpy as np
import pytest

from taskspace_fsmc.descriptions import disturbance_from, reference_from
from taskspace_fsmc.disturbances import ChallengingDisturbance, ConstantDisturbance
from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.paper import arm as paper
from taskspace_fsmc.paper.scenario import PaperScenario, paper_rollout_spec, table_gains
from taskspace_fsmc.references import CallableReference, Circle, PointToPoint, TabulatedReference
from taskspace_fsmc.tuning import (
    FSMCParameterization,
    RolloutSpec,
    TuningObjective,
    stability_bounds,
    tune,
)


@pytest.mark.parametrize("reference", [
    Circle([0.9, 0.9], 0.2, 4.0, ramp=1.0),
    PointToPoint([0.1, 0.2], [0.3, 0.1], 2.0, 0.5),
    TabulatedReference(np.linspace(0, 1, 5), np.random.default_rng(0).normal(size=(5, 2))),
])
def test_references_rebuild_from_their_description(reference):
    back = reference_from(json.loads(json.dumps(reference.describe())), 2)
    t = np.linspace(-0.1, 3.0, 37)
    for a, b in zip(reference.sample_grid(t), back.sample_grid(t), strict=True):
        np.testing.assert_array_equal(a, b)


def test_disturbances_rebuild_and_callables_are_refused():
    for d in (ConstantDisturbance([5.0, -2.0]), ChallengingDisturbance(dim=2)):
        back = disturbance_from(json.loads(json.dumps(d.describe())), 2)
        for t in (0.0, 2.5, 7.3):
            np.testing.assert_array_equal(d(t), back(t))
    with pytest.raises(InvalidParameterError, match="cannot be rebuilt"):
        reference_from(CallableReference(lambda t: np.zeros(2)).describe(), 2)
    with pytest.raises(InvalidParameterError, match="incomplete"):
        reference_from({"type": "circle", "radius_m": 1.0}, 2)


def test_best_gains_reruns_the_tuned_scenario_to_the_same_mrse():
    """The scenario recorded in best_gains.json, rebuilt, gives the tuned MRSE to 1e-9
    relative (the same rollout: only the JSON round trip of floats lies between)."""
    spec = paper_rollout_spec(PaperScenario(), "challenging", 0.5)
    objective = TuningObjective(spec, FSMCParameterization(2))
    start = table_gains(paper.TABLE_II, fuzzy=True)
    result = tune(objective, stability_bounds(objective, start), budget=16, population=8,
                  seed=1, start=start)
    document = json.loads(json.dumps(result.best_gains_json()))
    assert document["scenario"]["robot"] == "two_link"
    assert document["scenario"]["robot_urdf_sha256"]
    rebuilt = TuningObjective(RolloutSpec.from_document(document["scenario"]),
                              FSMCParameterization(2))
    again = rebuilt.evaluate(rebuilt.parameterization.encode(result.gains))
    assert again.mrse_m == pytest.approx(result.evaluation.mrse_m, rel=1e-9)


@pytest.mark.parametrize("robot, extra", [
    ("two_link", []), ("ur5", []),
    ("tests/fixtures/three_joint_arm.urdf", []),
])
def test_tune_then_simulate_gains_gives_the_same_mrse(robot, extra, tmp_path, capsys):
    """`tune` then `simulate --gains` with no other option reruns the tuned scenario: the
    same MRSE to 1e-9 relative (one rollout, the same engine, the same floats)."""
    from pathlib import Path

    from taskspace_fsmc.cli import main

    root = Path(__file__).resolve().parent.parent
    robot = str(root / robot) if robot.endswith(".urdf") else robot
    assert main(["tune", "--robot", robot, "--budget", "12", "--population", "6",
                 "--duration", "0.6", "--out", str(tmp_path / "tune"), "--no-progress",
                 *extra]) == 0
    tuned = json.loads((tmp_path / "tune" / "best_gains.json").read_text())
    assert tuned["scenario"]["robot"] == robot
    assert main(["simulate", "--gains", str(tmp_path / "tune" / "best_gains.json"),
                 "--out", str(tmp_path / "sim")]) == 0
    ran = json.loads((tmp_path / "sim" / "metrics.json").read_text())
    assert ran["mrse_m"] == pytest.approx(tuned["mrse_m"], rel=1e-9)
    assert "rerunning the scenario" in capsys.readouterr().err
