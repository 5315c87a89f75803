"""Issue 15 point 2: the named costs; the default one penalises chattering and limits."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from taskspace_fsmc.errors import BudgetWarning, InvalidParameterError
from taskspace_fsmc.paper import arm as paper
from taskspace_fsmc.paper.scenario import PaperScenario, paper_rollout_spec, table_gains
from taskspace_fsmc.tuning import (
    COSTS,
    CostReference,
    CostWeights,
    FSMCParameterization,
    RolloutSpec,
    cost_weights,
)
from taskspace_fsmc.tuning.problem import (
    StabilityBounds,
    TuningObjective,
    _limit_penalty,
    stability_bounds,
)
from taskspace_fsmc.tuning.run import tune

SHORT = 0.3  # s
ARM = Path(__file__).parent / "fixtures" / "three_joint_arm.urdf"


@pytest.fixture(scope="module")
def spec():
    return paper_rollout_spec(PaperScenario(), "challenging", duration_s=SHORT)


def test_paper_cost_is_mrse_alone_and_the_library_default():
    # the paper's reproduction and TuningObjective(weights=None) tune on the same cost
    assert cost_weights("paper") == CostWeights() and CostWeights().name == "paper"
    assert cost_weights("default").name == "default"
    assert CostWeights(chattering=5e-4).name == "custom"
    with pytest.raises(InvalidParameterError, match="default"):
        cost_weights("deployable")


def test_default_cost_is_mrse_plus_chattering_growth_and_saturation_of_the_rollout(spec):
    start = table_gains(paper.TABLE_II, fuzzy=True)
    # K five times Table II's: the paper arm's joint 1 saturates on ~2 % of the ticks
    hard = replace(start, K=np.asarray(start.K) * 5, lam=np.asarray(start.lam) * 4)
    objective = TuningObjective(spec, FSMCParameterization(2), cost_weights("default"),
                                reference_gains=start)
    m0 = objective._plans()[0].run([start])[0]
    assert objective.reference == CostReference(m0["mrse_m"], tuple(m0["chattering_index"]))
    m = objective._plans()[0].run([hard])[0]
    saturated = np.mean(m["limits"]["effort_limit_fraction"])
    assert saturated > 0.005  # the case tests the term, so it must be there
    growth = max(np.divide(m["chattering_index"], m0["chattering_index"])) - 1
    assert growth > 1  # and the chattering term too
    w = COSTS["default"]
    expected = (m["mrse_m"] + w.chattering_growth * m0["mrse_m"] * growth
                + w.effort_saturation * saturated
                + w.joint_limit * np.mean(m["limits"]["time_at_position_limit_s"]) / SHORT)
    x = objective.parameterization.encode(hard)
    assert objective.evaluate(x).cost == pytest.approx(expected, rel=1e-12)


def test_default_cost_ranks_chattering_saturating_gains_worse_where_the_paper_cost_prefers_them(
        spec):
    start = table_gains(paper.TABLE_II, fuzzy=True)
    hard = replace(start, K=np.asarray(start.K) * 20, lam=np.asarray(start.lam) * 4)
    p = FSMCParameterization(2)
    x_start, x_hard = p.encode(start), p.encode(hard)
    by_paper = TuningObjective(spec, p, cost_weights("paper"))
    by_default = TuningObjective(spec, p, cost_weights("default"), reference_gains=start)
    assert by_paper(x_hard) < by_paper(x_start)  # lower MRSE: the paper's cost takes them
    assert by_default(x_hard) > by_default(x_start)


def test_limit_penalty_counts_saturated_ticks_and_time_on_a_stop():
    w = CostWeights(effort_saturation=2.0, joint_limit=3.0)
    limits = {"effort_limit_fraction": [0.1, 0.0], "time_at_position_limit_s": [0.0, 0.5]}
    # 2 * mean(0.1, 0) + 3 * mean(0, 0.5) / 2 s
    assert _limit_penalty(w, limits, 2.0) == pytest.approx(0.1 + 0.375, rel=1e-15)
    assert _limit_penalty(w, None, 2.0) == 0.0
    assert _limit_penalty(CostWeights(), limits, 2.0) == 0.0


def test_chattering_growth_is_the_worst_joints_ratio_over_one_with_a_floor():
    ref = CostReference(1e-3, (2.0, 0.5, 0.0))
    # joint 3's zero reference is measured against 1e-3 of the largest (2e-3 N m)
    assert ref.chattering_growth([2.0, 0.5, 0.0]) == 0.0
    assert ref.chattering_growth([1.0, 0.25, 0.0]) == 0.0  # less chattering earns nothing
    assert ref.chattering_growth([3.0, 0.5, 0.0]) == pytest.approx(0.5, rel=1e-15)
    assert ref.chattering_growth([2.0, 2.0, 0.0]) == pytest.approx(3.0, rel=1e-15)
    assert ref.chattering_growth([2.0, 0.5, 0.02]) == pytest.approx(9.0, rel=1e-12)


def test_a_growth_weight_needs_reference_gains_that_track(spec):
    p = FSMCParameterization(2)
    with pytest.raises(InvalidParameterError, match="reference_gains"):
        TuningObjective(spec, p, cost_weights("default"))
    # the library's own default is the paper's cost, which needs none
    assert TuningObjective(spec, p).weights == cost_weights("paper")
    # lam and A of 1e5 on a 1 ms step: the rollout diverges at t = 0.17 s
    diverging = replace(table_gains(paper.TABLE_II, fuzzy=True), lam=np.full(2, 1e5),
                        A=np.eye(2) * 1e5)
    with pytest.raises(InvalidParameterError, match="reference gains' rollout fails"):
        TuningObjective(spec, p, cost_weights("default"), reference_gains=diverging)


def test_binding_bounds_name_the_side_value_and_source():
    box = StabilityBounds([0.0], [0.0], 1.2, low=np.array([1.0, 10.0, 0.0]),
                          high=np.array([2.0, 20.0, 1.0]),
                          low_from_stability=np.array([False, True, False]))
    names = ["lam1", "K1", "gamma1"]
    # within 1 % of the width: 1.995 of [1, 2] and 10.05 of [10, 20]; 0.02 of [0, 1] is not
    assert box.binding(names, np.array([1.995, 10.05, 0.02])) == [
        {"name": "lam1", "side": "high", "value": 2.0, "x": 1.995, "source": "search box"},
        {"name": "K1", "side": "low", "value": 10.0, "x": 10.05,
         "source": "stability conditions"}]
    assert box.binding(names, np.array([1.5, 15.0, 0.5])) == []


def test_the_stability_box_holds_a_coupled_start_it_would_have_clipped():
    from taskspace_fsmc.experiment import ExperimentSpec, tuning_setup
    from taskspace_fsmc.tuning import GainBounds

    rollout, start, _ = tuning_setup(ExperimentSpec(robot=str(ARM), disturbance="constant",
                                                    duration_s=SHORT, settling_window_s=0.1))
    p = FSMCParameterization(3, full_A=True)
    objective = TuningObjective(rollout, p)
    user = GainBounds.around(start)
    bounds = stability_bounds(objective, start, user=user)
    x = p.encode(start)
    assert np.all(bounds.low <= x) and np.all(x <= bounds.high)
    # the case tests the widening: the user's box alone leaves a Cholesky diagonal out
    assert np.any(x < np.sqrt(user.A[0]))


def test_tuning_result_records_the_cost_name(spec):
    start = table_gains(paper.TABLE_II, fuzzy=True)
    objective = TuningObjective(spec, FSMCParameterization(2), cost_weights("default"),
                                reference_gains=start)
    bounds = stability_bounds(objective, start)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BudgetWarning)
        result = tune(objective, bounds, budget=8, population=4, polish=0)
    doc = result.best_gains_json()
    assert doc["cost_name"] == "default"
    assert doc["cost_weights"]["effort_saturation"] == COSTS["default"].effort_saturation


@pytest.mark.parametrize("cost", ["default", "paper"])
def test_cli_tune_records_its_cost_and_notes_a_small_budget(cost, tmp_path):
    out = tmp_path / "tune"
    run = subprocess.run(
        [sys.executable, "-m", "taskspace_fsmc.cli", "tune", "--robot", str(ARM),
         "--budget", "8", "--population", "4", "--duration", "0.3", "--cost", cost,
         "--out", str(out), "--no-progress"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    notes = [line for line in run.stderr.splitlines() if line.startswith("note: the budget")]
    assert len(notes) == 1 and "polish" in notes[0]
    tuning = json.loads((out / "tuning.json").read_text())
    assert tuning["cost"] == cost and tuning["cost_name"] == cost
    assert json.loads((out / "best_gains.json").read_text())["cost_name"] == cost
    assert tuning["weights"] == vars(cost_weights(cost))


def test_cli_tune_tol_stops_before_the_budget(tmp_path):
    out = tmp_path / "tune"
    run = subprocess.run(
        [sys.executable, "-m", "taskspace_fsmc.cli", "tune", "--robot", str(ARM),
         "--budget", "1000", "--population", "4", "--duration", "0.3", "--tol", "1e9",
         "--out", str(out), "--no-progress"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    tuning = json.loads((out / "tuning.json").read_text())
    # a tolerance of 1e9 relative: the run stops after its first window of 20 iterations,
    # inside the swarm's share of the budget (40 % of 1000: about 100 iterations of 4 bats)
    assert tuning["message"].startswith("converged") and tuning["nfev"] < 1000


def _tune_and_compare(robot: str, budget: int, out: Path) -> tuple[dict, dict]:
    """``tune`` (default cost) on ``robot``; then the start gains' reference and the tuned
    gains' metrics, rerun on the scenario best_gains.json records."""
    from taskspace_fsmc.controllers import FSMCGains

    run = subprocess.run(
        [sys.executable, "-m", "taskspace_fsmc.cli", "tune", "--robot", robot,
         "--budget", str(budget), "--duration", "1", "--out", str(out), "--no-progress"],
        capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    tuning = json.loads((out / "tuning.json").read_text())
    assert "binding_bounds" in tuning and "bound" in run.stdout
    doc = json.loads((out / "best_gains.json").read_text())
    tuned = FSMCGains.from_dict(doc["gains"])
    objective = TuningObjective(RolloutSpec.from_document(doc["scenario"]),
                                FSMCParameterization(len(tuned.lam), full_A=True))
    return tuning["start_reference"], objective._per_plant_metrics([tuned])[0][0]


# the 3-joint arm's start gains are nearly MRSE-optimal for a 1 s run: at 100 rollouts
# SAMBA finds nothing better that does not chatter more, at 400 it does
@pytest.mark.parametrize(("robot", "budget"), [("two_link", 60), (str(ARM), 400)])
def test_default_cost_tunes_gains_to_deploy(robot, budget, tmp_path):
    """Issue 15 point 2's target: lower MRSE than the start gains, every joint's chattering
    within 10 times theirs, and inside every limit of the URDF."""
    start, tuned = _tune_and_compare(robot, budget, tmp_path / "tune")
    assert tuned["ok"]
    assert tuned["mrse_m"] < start["mrse_m"]
    assert np.all(np.array(tuned["chattering_index"])
                  <= 10 * np.array(start["chattering_Nm"]))
    assert tuned["limits"]["within_limits"], tuned["limits"]["violations"]
