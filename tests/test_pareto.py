"""The Pareto front of tracking error, effort and chattering: the non-dominated filter, the
sweep of scalarisations, ``tune --pareto`` end to end, and an interrupted sweep resumed."""

from __future__ import annotations

import json

import numpy as np
import pytest

from taskspace_fsmc.errors import CheckpointMismatchError, InvalidParameterError
from taskspace_fsmc.paper import arm as paper
from taskspace_fsmc.paper.scenario import PaperScenario, paper_rollout_spec, table_gains
from taskspace_fsmc.tuning import (
    CostWeights,
    Evaluation,
    FSMCParameterization,
    non_dominated,
    pareto_front,
    stability_bounds,
    tune,
)
from taskspace_fsmc.tuning.checkpoint import read_checkpoint
from taskspace_fsmc.tuning.pareto import check_budget, scalarisations
from tests.cli_checks import assert_refused_in_one_line
from tests.test_faults import InterruptedAfter  # Ctrl-C after a number of evaluations

START = table_gains(paper.TABLE_II, fuzzy=True)
#: a tiny sweep: 3 scalarisations of 8 rollouts (population 4) of 0.3 s
SWEEP = {"runs": 3, "budget": 24, "population": 4, "seed": 1}


def dominated_brute_force(P: np.ndarray) -> np.ndarray:
    return np.array([any(np.all(P[j] <= P[i]) and np.any(P[j] < P[i])
                         for j in range(len(P)) if j != i) for i in range(len(P))], dtype=bool)


@pytest.mark.parametrize("seed", range(12))
def test_non_dominated_matches_brute_force_with_ties_and_duplicates(seed):
    rng = np.random.default_rng(seed)
    # few distinct values per column: many ties, and duplicate rows
    P = rng.integers(0, 4, size=(int(rng.integers(1, 50)), int(rng.integers(1, 4))))
    P = np.concatenate([P, P[: len(P) // 3]]).astype(float)
    keep = non_dominated(P)
    np.testing.assert_array_equal(keep, ~dominated_brute_force(P))
    # a duplicate of a kept row is kept too: equal rows do not dominate one another
    for i in np.flatnonzero(keep):
        assert keep[np.all(P == P[i], axis=1)].all()


def test_non_dominated_on_continuous_points_and_edge_cases():
    rng = np.random.default_rng(7)
    P = rng.random((300, 3))
    np.testing.assert_array_equal(non_dominated(P), ~dominated_brute_force(P))
    assert non_dominated(np.empty((0, 3))).shape == (0,)
    assert non_dominated(np.array([[1.0, 2.0, 3.0]])).tolist() == [True]
    with pytest.raises(InvalidParameterError, match="finite"):
        non_dominated(np.array([[1.0, np.nan]]))
    with pytest.raises(InvalidParameterError, match="2-D"):
        non_dominated(np.array([1.0, 2.0]))


def test_scalarisations_start_from_the_base_cost_and_spread_over_the_span():
    base = CostWeights(chattering=1e-6)
    reference = Evaluation(1e-3, 1e-3, 100.0, 2.0)
    sweep = scalarisations(7, base, reference, span=(1e-2, 1e1))
    assert sweep[0].weights == base and [s.index for s in sweep] == list(range(7))
    rel = np.array([(s.torque, s.chattering) for s in sweep[1:]])
    assert np.all((rel >= 1e-2) & (rel <= 1e1))
    assert len({tuple(r) for r in rel.round(12)}) == 6  # six distinct directions
    assert len(set(rel[:, 0])) == 6 and len(set(rel[:, 1])) == 6  # both axes covered
    for s in sweep[1:]:  # relative 1 = as large as the MRSE term at the reference
        assert s.weights.rms_torque == pytest.approx(s.torque * 1e-3 / 100.0)
        assert s.weights.chattering == pytest.approx(1e-6 + s.chattering * 1e-3 / 2.0)
        assert s.weights.mrse == base.mrse
    with pytest.raises(InvalidParameterError, match="at least 2"):
        scalarisations(1, base, reference)
    with pytest.raises(InvalidParameterError, match="failed"):
        scalarisations(3, base, Evaluation(11.0, None, None, None, "diverged"))


def test_a_budget_too_small_for_the_scalarisations_is_refused():
    check_budget(3, 24, 4)
    with pytest.raises(InvalidParameterError, match=">= 24"):
        check_budget(3, 23, 4)


def test_tune_pareto_refuses_a_budget_too_small_in_one_line(tmp_path, capsys):
    from taskspace_fsmc.cli import main

    code = main(["tune", "--pareto", "3", "--budget", "20", "--population", "4",
                 "--out", str(tmp_path / "run"), "--no-progress"])
    captured = capsys.readouterr()
    assert_refused_in_one_line(code, captured.out, captured.err,
                               ["--budget 20", "--pareto 3", "--budget >= 24"])
    assert not (tmp_path / "run" / "checkpoint.npz").exists()


def assert_front_is_the_non_dominated_set(document: dict, points: dict) -> None:
    F = np.array([row[2:5] for row in points["rows"]], dtype=float)
    front = np.array([[p["mrse_m"], p["rms_torque_Nm"], p["chattering_Nm"]]
                      for p in document["front"]])
    assert len(front) == document["front_size"] > 0
    for f in front:  # each front point is saved, and no saved point dominates it
        assert np.any(np.all(F == f, axis=1))
        assert not np.any(np.all(F <= f, axis=1) & np.any(F < f, axis=1))
    # and every saved point off the front is dominated by one on it
    on = np.array([np.any(np.all(front == row, axis=1)) for row in F])
    for row in F[~on]:
        assert np.any(np.all(front <= row, axis=1) & np.any(front < row, axis=1))


def test_tune_pareto_writes_the_front_its_points_and_the_marks(tmp_path, capsys):
    from taskspace_fsmc.cli import main

    out = tmp_path / "run"
    # the paper's cost (MRSE alone), so the default choice below is checkable from the points
    args = ["tune", "--pareto", "3", "--budget", "24", "--population", "4", "--duration", "0.3",
            "--cost", "paper", "--no-progress"]
    assert main([*args, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "non-dominated of 24 evaluated points" in printed
    document = json.loads((out / "pareto.json").read_text())
    points = json.loads((out / "pareto_points.json").read_text())
    assert len(points["rows"]) + document["failed"] == 24 == document["evaluated"] + \
        document["failed"]
    assert_front_is_the_non_dominated_set(document, points)
    assert {row[0] for row in points["rows"]} == {0, 1, 2}  # every scalarisation's points
    assert set(document["marks"]) == {"Table II", "Table III"}
    assert document["marks"]["Table II"]["gains"] == START.to_dict()
    choice = document["default_choice"]
    scal0 = [row for row in points["rows"] if row[0] == 0]
    # scalarisation 0's cost (MRSE alone here) picks the lowest MRSE of its own run
    assert choice["mrse_m"] == min(row[2] for row in scal0)
    assert json.loads((out / "best_gains.json").read_text())["mrse_m"] == choice["mrse_m"]
    assert (out / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    union = read_checkpoint(out)
    assert union.finished and union.nfev == 24
    # --resume of the finished sweep replays every run: the same front, no rollout re-run
    before = (out / "pareto.json").read_text()
    assert main(["tune", "--resume", str(out), "--no-progress"]) == 0
    assert (out / "pareto.json").read_text() == before


def test_tune_pareto_on_another_arm_marks_the_start_gains(tmp_path, capsys):
    from pathlib import Path

    from taskspace_fsmc.cli import main

    urdf = Path(__file__).parent / "fixtures" / "three_joint_arm.urdf"
    out = tmp_path / "run"
    assert main(["tune", "--robot", str(urdf), "--pareto", "2", "--budget", "16",
                 "--population", "4", "--duration", "0.3", "--no-progress",
                 "--out", str(out)]) == 0, capsys.readouterr().err
    document = json.loads((out / "pareto.json").read_text())
    assert set(document["marks"]) == {"start gains"}
    assert_front_is_the_non_dominated_set(
        document, json.loads((out / "pareto_points.json").read_text()))
    assert (out / "pareto.png").is_file()


def test_an_interrupted_sweep_resumes_to_the_uninterrupted_front(tmp_path):
    spec = paper_rollout_spec(PaperScenario(), "challenging", duration_s=0.3)
    objective = InterruptedAfter(spec, FSMCParameterization(2))
    bounds = stability_bounds(objective, START)
    InterruptedAfter.after, InterruptedAfter.seen = float("inf"), 0
    reference = pareto_front(objective, bounds, start=START, log_dir=tmp_path / "whole",
                             **SWEEP)
    # the start's rollout, run 0, then part of run 1
    InterruptedAfter.after, InterruptedAfter.seen = 14, 0
    with pytest.raises(KeyboardInterrupt):
        pareto_front(objective, bounds, start=START, log_dir=tmp_path / "cut", **SWEEP)
    saved = read_checkpoint(tmp_path / "cut")
    assert 8 <= saved.nfev < 24 and not saved.finished
    InterruptedAfter.after = float("inf")
    resumed = pareto_front(objective, bounds, start=START, resume_from=tmp_path / "cut",
                           **SWEEP)
    assert resumed.points == reference.points and resumed.front == reference.front
    assert resumed.default_choice == reference.default_choice
    assert sum(r.replayed_evaluations for r in resumed.runs) == saved.nfev
    # a sweep of other settings, or a single run's folder, is not resumed as this sweep
    with pytest.raises(CheckpointMismatchError, match="pareto"):
        pareto_front(objective, bounds, start=START, resume_from=tmp_path / "cut",
                     **{**SWEEP, "seed": 2})
    tune(objective, bounds, budget=8, population=4, start=START, log_dir=tmp_path / "single")
    with pytest.raises(CheckpointMismatchError):
        pareto_front(objective, bounds, start=START, resume_from=tmp_path / "single", **SWEEP)


def test_reproduce_step3_front_appends_its_section_and_writes_its_files(tmp_path):
    from dataclasses import replace

    from taskspace_fsmc.paper.pareto_step import add_step3_pareto
    from taskspace_fsmc.paper.scenario import TuningPlan

    scenario = replace(PaperScenario(), duration_s=0.5, settling_window_s=0.2)
    (tmp_path / "report.md").write_text("# report\n")
    assert add_step3_pareto(tmp_path, scenario, None, log=lambda _: None) == {}
    assert (tmp_path / "report.md").read_text() == "# report\n"  # no plan, no sweep
    lines: list[str] = []
    figures = add_step3_pareto(tmp_path, scenario, TuningPlan(budget=8, population=4),
                               log=lines.append)
    assert figures == {"step3_pareto": "step3_pareto.png"}
    assert (tmp_path / "step3_pareto.png").is_file()
    document = json.loads((tmp_path / "step3_pareto" / "pareto.json").read_text())
    points = json.loads((tmp_path / "step3_pareto" / "pareto_points.json").read_text())
    assert document["budget"] == 32  # the smallest sweep of 4 runs of 4 bats
    assert_front_is_the_non_dominated_set(document, points)
    report = (tmp_path / "report.md").read_text()
    assert report.startswith("# report\n")
    section = report.split("## Step 3: the Pareto front", 1)[1]
    assert "| Table II |" in section and "| Table III |" in section
    assert "default cost's choice" in section and "](step3_pareto.png)" in section
    assert f"{document['front_size']} are non-dominated" in section
