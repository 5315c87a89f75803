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
from taskspace_fsmc.tuning import COSTS, CostWeights, FSMCParameterization, cost_weights
from taskspace_fsmc.tuning.problem import TuningObjective, _limit_penalty, stability_bounds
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


def test_default_cost_is_mrse_plus_chattering_and_saturation_of_the_rollout(spec):
    start = table_gains(paper.TABLE_II, fuzzy=True)
    # K five times Table II's: the paper arm's joint 1 saturates on ~2 % of the ticks
    hard = replace(start, K=np.asarray(start.K) * 5, lam=np.asarray(start.lam) * 4)
    objective = TuningObjective(spec, FSMCParameterization(2), cost_weights("default"))
    m = objective._plans()[0].run([hard])[0]
    saturated = np.mean(m["limits"]["effort_limit_fraction"])
    assert saturated > 0.005  # the case tests the term, so it must be there
    w = COSTS["default"]
    expected = (m["mrse_m"] + w.chattering * np.mean(m["chattering_index"])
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
    by_default = TuningObjective(spec, p, cost_weights("default"))
    assert by_paper(x_hard) < by_paper(x_start)  # lower MRSE: the paper's cost takes them
    assert by_default(x_hard) > by_default(x_start)


def test_limit_penalty_counts_saturated_ticks_and_time_on_a_stop():
    w = CostWeights(effort_saturation=2.0, joint_limit=3.0)
    limits = {"effort_limit_fraction": [0.1, 0.0], "time_at_position_limit_s": [0.0, 0.5]}
    # 2 * mean(0.1, 0) + 3 * mean(0, 0.5) / 2 s
    assert _limit_penalty(w, limits, 2.0) == pytest.approx(0.1 + 0.375, rel=1e-15)
    assert _limit_penalty(w, None, 2.0) == 0.0
    assert _limit_penalty(CostWeights(), limits, 2.0) == 0.0


def test_tuning_result_records_the_cost_name(spec):
    objective = TuningObjective(spec, FSMCParameterization(2), cost_weights("default"))
    bounds = stability_bounds(objective, table_gains(paper.TABLE_II, fuzzy=True))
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
         "--budget", "400", "--population", "4", "--duration", "0.3", "--tol", "1e9",
         "--out", str(out), "--no-progress"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    tuning = json.loads((out / "tuning.json").read_text())
    # a tolerance of 1e9 relative: the run stops after its first window of 20 iterations
    assert tuning["message"].startswith("converged") and tuning["nfev"] < 400
