"""The compiled run on a worker thread: work beside it, its errors, and stopping it.

simulation/beside.py runs the kernel on a thread so that the reference check runs meanwhile
and a signal reaches the caller during a long run. These tests hold its promises: the
sequential order of errors (the work beside the run wins), and a run told to stop ends early
with the status ``cancelled``, from an exception beside it and from Ctrl-C while waiting.
"""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

import taskspace_fsmc as tf
from taskspace_fsmc.paper import arm as paper
from taskspace_fsmc.paper.scenario import PaperScenario, table_gains
from taskspace_fsmc.simulation import compiled as kernel
from taskspace_fsmc.simulation.beside import run_beside

needs_kernel = pytest.mark.skipif(not kernel.available(),
                                  reason=f"compiled kernel not built: {kernel.IMPORT_ERROR}")


def wait_for_stop(stop: np.ndarray) -> str:
    """A stand-in for the kernel: returns once the flag is set (at most 30 s)."""
    deadline = time.monotonic() + 30.0
    while stop[0] == 0 and time.monotonic() < deadline:
        time.sleep(0.001)
    return "stopped" if stop[0] else "not stopped"


def test_the_result_of_the_run_comes_back_after_the_work_beside_it():
    seen = []
    assert run_beside(lambda stop: ("ran", int(stop[0])), lambda: seen.append("beside")) == (
        "ran", 0)
    assert seen == ["beside"]
    assert run_beside(lambda stop: 7) == 7


def test_an_error_of_the_run_reaches_the_caller():
    def fails(stop):
        raise ValueError("the run's own error")

    with pytest.raises(ValueError, match="the run's own error"):
        run_beside(fails, lambda: None)


def test_the_error_beside_the_run_wins_and_stops_it():
    outcome = []

    def run(stop):
        outcome.append(wait_for_stop(stop))
        raise RuntimeError("the run's error, which the check's must hide")

    def check():
        raise tf.WorkspaceError("the check's error")

    with pytest.raises(tf.WorkspaceError, match="the check's error"):
        run_beside(run, check)
    assert outcome == ["stopped"]  # and run_beside waited for the run to end


class RecordingProblem:
    """The kernel's Problem, recording the status array of its last run."""

    def __init__(self, real):
        self.real = real
        self.status: np.ndarray | None = None

    def run(self, *args):
        self.real.run(*args)
        self.status = np.array(args[-4])  # ..., series, metrics, status, snapshot, threads, stop


def long_plan(duration_s: float = 120.0) -> tuple[kernel.RolloutPlan, RecordingProblem]:
    """A plan of the paper's arm whose one rollout takes about a second or more."""
    scenario = PaperScenario()
    plant = tf.load_robot("two_link").task_model()
    estimate = tf.load_robot("two_link", estimated=True).task_model()
    q0, _ = scenario.initial_state()
    plan = kernel.RolloutPlan(plant, estimate, "fsmc", scenario.reference(), None, q0,
                              settings=tf.SimulationSettings(duration_s=duration_s))
    spy = RecordingProblem(plan.problem)
    plan.problem = spy  # type: ignore[assignment]  # the same run(), recorded
    return plan, spy


def assert_cancelled_early(spy: RecordingProblem, n_steps: int) -> None:
    assert spy.status is not None
    code, tick = (int(v) for v in spy.status[0])
    assert kernel._kernel.STATUS[code] == "cancelled"
    assert 0 <= tick < n_steps and tick % 256 == 0  # stopped at a check, long before the end


@needs_kernel
def test_a_failing_check_stops_the_compiled_run():
    plan, spy = long_plan()

    def check():
        raise tf.WorkspaceError("the reference leaves the workspace")

    with pytest.raises(tf.WorkspaceError, match="leaves the workspace"):
        plan.run([table_gains(paper.TABLE_III, fuzzy=True)], beside=check)
    assert_cancelled_early(spy, plan.settings.n_steps)


@needs_kernel
def test_the_compiled_run_stops_on_ctrl_c():
    plan, spy = long_plan()
    timer = threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGINT))
    try:
        with pytest.raises(KeyboardInterrupt):
            plan.run([table_gains(paper.TABLE_III, fuzzy=True)], beside=timer.start)
            time.sleep(10)  # the run ended first: the signal lands here, and the assert fails
    finally:
        timer.cancel()
        timer.join()
    assert_cancelled_early(spy, plan.settings.n_steps)


@needs_kernel
def test_a_run_beside_nothing_is_the_run_alone():
    plan, _ = long_plan(duration_s=2.0)
    gains = [table_gains(paper.TABLE_III, fuzzy=True)]
    assert plan.run(gains, beside=lambda: None) == plan.run(gains)
