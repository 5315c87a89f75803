"""Tuning that survives faults: failing objectives, killed workers, a killed tuner resumed.

Every run is compared with an undisturbed one of the same seed: same points, same costs,
same best gains, bit for bit (floats compared with ==).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from interrupted import InterruptedAfter

from taskspace_fsmc.errors import (
    CheckpointMismatchError,
    CheckpointNotFoundError,
    ResumeMismatchError,
    WorkerLostError,
)
from taskspace_fsmc.paper import arm as paper
from taskspace_fsmc.paper.scenario import PaperScenario, paper_rollout_spec, table_gains
from taskspace_fsmc.tuning import (
    PENALTY,
    Evaluation,
    FSMCParameterization,
    TuningObjective,
    stability_bounds,
    tune,
)
from taskspace_fsmc.tuning.checkpoint import checkpoint_path, read_checkpoint
from taskspace_fsmc.tuning.executors import ProcessExecutor

DURATION = 1.0  # s of simulated motion per rollout
BUDGET, POPULATION, SEED = 80, 8, 5
START = table_gains(paper.TABLE_II, fuzzy=True)


@pytest.fixture(scope="module")
def spec():
    return paper_rollout_spec(PaperScenario(), "challenging", duration_s=DURATION)


@pytest.fixture(scope="module")
def bounds(spec):
    return stability_bounds(TuningObjective(spec, FSMCParameterization(2)), START)


def run(objective, bounds, **kw):
    return tune(objective, bounds, budget=BUDGET, population=POPULATION, seed=SEED, start=START,
                **kw)


@pytest.fixture(scope="module")
def undisturbed(spec, bounds):
    return run(TuningObjective(spec, FSMCParameterization(2)), bounds)


def history(result):
    return [(r.iteration, r.nfev, r.best_cost, r.pr1, r.pr2) for r in result.iterations]


def assert_same_run(result, reference):
    assert result.gains.to_dict() == reference.gains.to_dict()
    assert result.cost == reference.cost and result.nfev == reference.nfev
    assert result.evaluation == reference.evaluation
    assert history(result) == history(reference)


# -- objectives with faults ------------------------------------------------------------------
def _kind(x: np.ndarray) -> int:
    """A deterministic fault pattern: 0 raises, 1 gives NaN, anything else is fine."""
    return int(x[0] * 1e3) % 6


class Faulty(TuningObjective):
    """Raises for some points (for the whole batch they are in) and gives NaN for others."""

    def evaluate_many(self, X, threads=1):
        if any(_kind(x) == 0 for x in X):
            raise ValueError("this objective cannot evaluate that point")
        out = super().evaluate_many(X, threads=threads)
        return [Evaluation(float("nan"), None, None, None) if _kind(x) == 1 else e
                for x, e in zip(X, out, strict=True)]


_CALLS = 0  # evaluations run in this process


class KillsItsWorker(TuningObjective):
    """Kills the worker process it runs in once, at that worker's ``after``-th evaluation.

    The marker file, created with O_EXCL, makes it happen once over all workers; the
    tuning process itself is never killed.
    """

    def __init__(self, spec, marker: Path, after: int):
        super().__init__(spec, FSMCParameterization(2))
        self.marker, self.after, self.parent = str(marker), after, os.getpid()

    def evaluate_many(self, X, threads=1):
        global _CALLS
        _CALLS += len(X)
        if os.getpid() != self.parent and _CALLS >= self.after:
            try:
                os.close(os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            except FileExistsError:
                pass
            else:
                os.kill(os.getpid(), signal.SIGKILL)
        return super().evaluate_many(X, threads=threads)


def test_failing_objective_is_penalised_with_its_reason_and_the_run_goes_on(spec, bounds,
                                                                         tmp_path):
    res = run(Faulty(spec, FSMCParameterization(2)), bounds, log_dir=tmp_path)
    assert res.nfev == BUDGET and res.cost < PENALTY and res.evaluation.failure is None
    reasons = {f.reason.split(" (at ")[0] for f in res.failed_evaluations}
    assert reasons == {"raised ValueError: this objective cannot evaluate that point",
                       "cost was NaN"}
    assert res.failures == len(res.failed_evaluations) >= 5
    for f in res.failed_evaluations:
        assert f.cost == PENALTY + 1 and _kind(np.array(f.x)) in (0, 1)
    logged = [json.loads(line) for line in (tmp_path / "failures.jsonl").read_text().splitlines()]
    assert [(d["evaluation"], d["x"], d["reason"]) for d in logged] == [
        (f.evaluation, f.x, f.reason) for f in res.failed_evaluations]
    checkpoint = read_checkpoint(tmp_path)
    assert sum(e.failure is not None for e in checkpoint.entries) == res.failures


def test_a_killed_worker_process_loses_no_evaluation(spec, bounds, undisturbed, tmp_path):
    pool = ProcessExecutor(2)
    try:
        res = run(KillsItsWorker(spec, tmp_path / "killed", after=BUDGET // 4), bounds,
                  executor=pool)
    finally:
        pool.close()
    assert (tmp_path / "killed").exists() and pool.restarts >= 1
    assert_same_run(res, undisturbed)


def _kill_own_worker(_item):
    os.kill(os.getpid(), signal.SIGKILL)


def test_workers_that_keep_dying_end_in_a_named_error():
    pool = ProcessExecutor(2, max_restarts=1)
    try:
        with pytest.raises(WorkerLostError, match="max_restarts=1"):
            pool.map(_kill_own_worker, range(3))
        assert pool.restarts == 1
        assert pool.map(abs, [-1, 2, -3]) == [1, 2, 3]  # the pool works again
    finally:
        pool.close()


def test_a_lost_dask_worker_loses_no_evaluation(spec, bounds, undisturbed, tmp_path):
    """allowed-failures=0: the scheduler gives up on the killed worker's tasks at once
    (KilledWorker), so the executor's own resubmission is what saves them."""
    dask = pytest.importorskip("dask")
    pytest.importorskip("dask.distributed")
    from taskspace_fsmc.tuning.executors import DaskExecutor

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        ex = DaskExecutor(None, workers=2)
    try:
        res = run(KillsItsWorker(spec, tmp_path / "killed", after=BUDGET // 4), bounds,
                  executor=ex)
    finally:
        ex.close()
    assert (tmp_path / "killed").exists() and ex.retries >= 1
    assert_same_run(res, undisturbed)


# -- checkpoint and resume -------------------------------------------------------------------
def test_resuming_a_finished_run_evaluates_nothing_and_gives_its_result(
        spec, bounds, undisturbed, tmp_path, monkeypatch):
    objective = TuningObjective(spec, FSMCParameterization(2))
    first = run(objective, bounds, log_dir=tmp_path)
    assert_same_run(first, undisturbed)
    assert read_checkpoint(tmp_path).finished
    calls = []
    monkeypatch.setattr(TuningObjective, "evaluate_many",
                        lambda self, X, threads=1: calls.append(X) or [])
    again = run(TuningObjective(spec, FSMCParameterization(2)), bounds, resume_from=tmp_path)
    assert calls == [] and again.replayed_evaluations == BUDGET
    assert_same_run(again, first)
    assert [r.elapsed_s for r in again.iterations] == [r.elapsed_s for r in first.iterations]


def test_resume_refuses_another_run_or_a_changed_journal(spec, bounds, tmp_path):
    objective = TuningObjective(spec, FSMCParameterization(2))
    tune(objective, bounds, budget=20, population=POPULATION, seed=SEED, log_dir=tmp_path)
    with pytest.raises(CheckpointMismatchError, match=r"budget \(checkpoint 20, given 30\)"):
        tune(objective, bounds, budget=30, population=POPULATION, seed=SEED,
             resume_from=tmp_path)
    with pytest.raises(CheckpointMismatchError, match="seed"):
        tune(objective, bounds, budget=20, population=POPULATION, seed=SEED + 1,
             resume_from=tmp_path)
    with pytest.raises(CheckpointNotFoundError, match="no tuning checkpoint"):
        tune(objective, bounds, budget=20, resume_from=tmp_path / "empty")
    checkpoint = read_checkpoint(tmp_path)
    checkpoint.batches[0][0, 0] = np.nextafter(checkpoint.batches[0][0, 0], np.inf)
    checkpoint.write(tmp_path)
    with pytest.raises(ResumeMismatchError, match="batch 1 asks for other points"):
        tune(objective, bounds, budget=20, population=POPULATION, seed=SEED,
             resume_from=tmp_path)


CLI_ARGS = ["tune", "--budget", "96", "--population", "8", "--duration", "1", "--seed", "2",
            "--no-progress"]
#: the command line, with a pause per batch so that the run is still going when it is killed
#: (patched where the tuning loop looks it up: run.py imports it by name; 0.3 s a batch
#: leaves the test about 2 s between the second iteration and the end of the run)
SLOW_CLI = ("import sys, time; import taskspace_fsmc.tuning.run as t; live = t.safe_evaluations; "
            "t.safe_evaluations = lambda *a, **k: (time.sleep(0.3), live(*a, **k))[1]; "
            "from taskspace_fsmc.cli import main; sys.exit(main(sys.argv[1:]))")


@pytest.fixture(scope="module")
def cli_reference(tmp_path_factory):
    from taskspace_fsmc.cli import main

    out = tmp_path_factory.mktemp("uninterrupted")
    assert main(CLI_ARGS + ["--out", str(out)]) == 0
    return out


def outputs(folder: Path) -> dict:
    checkpoint = read_checkpoint(folder)
    tuning = json.loads((folder / "tuning.json").read_text())
    return {
        "best_gains": json.loads((folder / "best_gains.json").read_text()),
        "nfev": tuning["nfev"], "message": tuning["message"],
        "iterations": [{k: v for k, v in json.loads(line).items() if k != "elapsed_s"}
                       for line in (folder / "iterations.jsonl").read_text().splitlines()],
        "failures": (folder / "failures.jsonl").read_text(),
        "X": np.concatenate(checkpoint.batches).tolist(),
        "costs": [e.cost for e in checkpoint.entries],
    }


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT], ids=["kill-9", "ctrl-c"])
def test_a_killed_tuning_run_resumes_to_the_uninterrupted_result(sig, cli_reference, tmp_path,
                                                                  capsys):
    from taskspace_fsmc.cli import main

    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", SLOW_CLI, *CLI_ARGS, "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if checkpoint_path(out).is_file() and len(read_checkpoint(out).iterations) >= 2:
            break
        time.sleep(0.01)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    saved = read_checkpoint(out)
    assert 0 < saved.nfev < 96 and not saved.finished
    if sig == signal.SIGKILL:
        assert proc.returncode == -signal.SIGKILL
    else:
        assert proc.returncode == 130, err
        last = err.strip().splitlines()[-1]
        assert last == (f"taskspace-fsmc: interrupted; {saved.nfev} evaluations are saved in "
                        f"{checkpoint_path(out)}; continue with: taskspace-fsmc tune --resume "
                        f"{out}")
    assert not (out / "best_gains.json").exists()
    # starting the same command again would discard the saved work: refused, unless asked
    assert main([*CLI_ARGS, "--out", str(out)]) == 2
    refused = capsys.readouterr().err.strip()
    assert "CheckpointExistsError" in refused and f"tune --resume {out}" in refused
    assert "--overwrite" in refused and len(refused.splitlines()) == 1
    assert read_checkpoint(out).nfev == saved.nfev
    assert main(["tune", "--resume", str(out), "--no-progress"]) == 0
    assert f"{saved.nfev} replayed from the checkpoint" in capsys.readouterr().out
    assert outputs(out) == outputs(cli_reference)


def test_cli_resume_refuses_conflicting_settings_and_empty_folders(cli_reference, tmp_path,
                                                                   capsys):
    from taskspace_fsmc.cli import main

    assert main(["tune", "--resume", str(cli_reference), "--seed", "3"]) == 2
    err = capsys.readouterr().err
    assert "CheckpointMismatchError" in err and "--seed 3 (the run has 2)" in err
    assert main(["tune", "--resume", str(tmp_path)]) == 2
    assert "CheckpointNotFoundError" in capsys.readouterr().err
    assert main(["tune", "--budget", "8"]) == 2
    assert "--out DIR is required" in capsys.readouterr().err


def test_a_run_interrupted_in_samba_polish_resumes_to_the_same_result(spec, bounds, tmp_path):
    # 150 evaluations: the swarm gets 120, SAMBA's L-BFGS-B polish the last 30 (8 parameters:
    # batches of 9 points); the interruption falls in the polish, whose line search must be
    # replayed exactly for the points to match the journal
    # the paper's variant: one swarm round then the polish, the layout this test interrupts
    kw = {"budget": 150, "population": POPULATION, "seed": SEED, "start": START,
          "variant": "paper"}
    reference = tune(TuningObjective(spec, FSMCParameterization(2)), bounds, **kw)
    swarm = 120
    assert "swarm 120, L-BFGS-B polish 27 evaluations" in reference.message
    InterruptedAfter.after, InterruptedAfter.seen = swarm + 9, 0
    with pytest.raises(KeyboardInterrupt):
        tune(InterruptedAfter(spec, FSMCParameterization(2)), bounds, log_dir=tmp_path, **kw)
    saved = read_checkpoint(tmp_path)
    assert swarm < saved.nfev < reference.nfev and not saved.finished
    InterruptedAfter.after = float("inf")
    resumed = tune(InterruptedAfter(spec, FSMCParameterization(2)), bounds, log_dir=tmp_path,
                   resume_from=tmp_path, **kw)
    assert resumed.replayed_evaluations == saved.nfev
    assert_same_run(resumed, reference)
