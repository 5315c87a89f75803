"""tune(..., optimizer=...) and tune --optimizer: every optimizer on the real problem with
the same budget, the checkpoint and resume (issue 15.4)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from interrupted import InterruptedAfter

from taskspace_fsmc.errors import CheckpointMismatchError
from taskspace_fsmc.paper import arm as paper
from taskspace_fsmc.paper.scenario import PaperScenario, paper_rollout_spec, table_gains
from taskspace_fsmc.tuning import FSMCParameterization, TuningObjective, stability_bounds, tune
from taskspace_fsmc.tuning.checkpoint import read_checkpoint

DURATION = 0.3  # s: the run's mechanics need only a short rollout
START = table_gains(paper.TABLE_II, fuzzy=True)
KW = {"budget": 60, "population": 8, "seed": 4, "start": START}


@pytest.fixture(scope="module")
def spec():
    return paper_rollout_spec(PaperScenario(), "challenging", duration_s=DURATION)


@pytest.fixture(scope="module")
def bounds(spec):
    return stability_bounds(TuningObjective(spec, FSMCParameterization(2)), START)


def history(result):
    return [(r.iteration, r.nfev, r.best_cost) for r in result.iterations]


@pytest.mark.parametrize("optimizer", ["bat", "cmaes", "de", "random"])
def test_an_interrupted_run_resumes_to_the_uninterrupted_result(optimizer, spec, bounds,
                                                                tmp_path):
    reference = tune(InterruptedAfter(spec, FSMCParameterization(2)), bounds,
                     optimizer=optimizer, **KW)
    assert reference.nfev == KW["budget"] and reference.optimizer == optimizer
    InterruptedAfter.after, InterruptedAfter.seen = 30, 0
    with pytest.raises(KeyboardInterrupt):
        tune(InterruptedAfter(spec, FSMCParameterization(2)), bounds, log_dir=tmp_path,
             optimizer=optimizer, **KW)
    saved = read_checkpoint(tmp_path)
    assert 0 < saved.nfev < KW["budget"] and not saved.finished
    InterruptedAfter.after = float("inf")
    resumed = tune(InterruptedAfter(spec, FSMCParameterization(2)), bounds, log_dir=tmp_path,
                   resume_from=tmp_path, optimizer=optimizer, **KW)
    assert resumed.replayed_evaluations == saved.nfev
    assert resumed.gains.to_dict() == reference.gains.to_dict()
    assert resumed.cost == reference.cost and resumed.evaluation == reference.evaluation
    assert history(resumed) == history(reference)
    assert resumed.best_gains_json()["optimizer"] == optimizer


def test_resuming_with_another_optimizer_is_refused_naming_both(spec, bounds, tmp_path):
    objective = TuningObjective(spec, FSMCParameterization(2))
    tune(objective, bounds, log_dir=tmp_path, optimizer="random", **{**KW, "budget": 16})
    with pytest.raises(CheckpointMismatchError, match="optimizer random, not cmaes"):
        tune(objective, bounds, resume_from=tmp_path, optimizer="cmaes", **KW)
    with pytest.raises(CheckpointMismatchError, match="optimizer random, not samba"):
        tune(objective, bounds, resume_from=tmp_path, **KW)


def test_an_unknown_optimizer_name_lists_the_known_ones(spec, bounds):
    with pytest.raises(Exception, match="choose one of samba, bat, cmaes, de, random"):
        tune(TuningObjective(spec, FSMCParameterization(2)), bounds, optimizer="pso", **KW)


def test_tune_command_records_the_optimizer_and_refuses_another_on_resume(tmp_path, capsys):
    from taskspace_fsmc.cli import main

    out = tmp_path / "run"
    assert main(["tune", "--optimizer", "de", "--budget", "12", "--population", "6",
                 "--duration", str(DURATION), "--no-progress", "--out", str(out)]) == 0
    best = json.loads((out / "best_gains.json").read_text())
    run = json.loads((out / "tuning.json").read_text())
    assert best["optimizer"] == run["optimizer"] == "de" and best["nfev"] == 12
    capsys.readouterr()
    assert main(["tune", "--resume", str(out), "--optimizer", "cmaes"]) == 2
    assert "--optimizer cmaes (the run has de)" in capsys.readouterr().err


def test_every_optimizer_improves_on_the_start_within_the_same_budget(spec, bounds):
    start_cost = TuningObjective(spec, FSMCParameterization(2))(
        np.clip(FSMCParameterization(2).encode(START), bounds.low, bounds.high))
    for optimizer in ("samba", "bat", "cmaes", "de", "random"):
        result = tune(TuningObjective(spec, FSMCParameterization(2)), bounds,
                      optimizer=optimizer, **KW)
        assert result.nfev == KW["budget"]
        assert result.cost <= start_cost  # the start is evaluated, so never worse
        x = FSMCParameterization(2).encode(result.gains)
        assert np.all((bounds.low - 1e-12 <= x) & (x <= bounds.high + 1e-12))
