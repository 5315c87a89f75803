"""The compiled run on a worker thread: its result, its errors, and stopping it.

simulation/interruptible.py runs the kernel on a thread so that a signal reaches the caller
during a long run. These tests hold its promises: the run's result and exception come back,
and a run told to stop (an exception while the caller waits: Ctrl-C, the command line's
SIGTERM) ends early with the status ``cancelled``.
"""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

import taskspace_fsmc as tf
from taskspace_fsmc.lifecycle import Terminated, termination_as_interrupt
from taskspace_fsmc.paper import arm as paper
from taskspace_fsmc.paper.scenario import PaperScenario, table_gains
from taskspace_fsmc.simulation import compiled as kernel
from taskspace_fsmc.simulation.interruptible import run_interruptibly

needs_kernel = pytest.mark.skipif(not kernel.available(),
                                  reason=f"compiled kernel not built: {kernel.IMPORT_ERROR}")


def wait_for_stop(stop: np.ndarray) -> str:
    """A stand-in for the kernel: returns once the flag is set (at most 30 s)."""
    deadline = time.monotonic() + 30.0
    while stop[0] == 0 and time.monotonic() < deadline:
        time.sleep(0.001)
    return "stopped" if stop[0] else "not stopped"


def test_the_result_of_the_run_comes_back():
    assert run_interruptibly(lambda stop: ("ran", int(stop[0]))) == ("ran", 0)
    assert run_interruptibly(lambda stop: 7) == 7


def test_an_error_of_the_run_reaches_the_caller():
    def fails(stop):
        raise ValueError("the run's own error")

    with pytest.raises(ValueError, match="the run's own error"):
        run_interruptibly(fails)


def interrupt_soon(how: signal.Signals = signal.SIGINT) -> threading.Timer:
    """A timer that sends ``how`` to this process 0.2 s after it is started."""
    return threading.Timer(0.2, os.kill, (os.getpid(), how))


def test_an_interrupt_while_waiting_wins_and_stops_the_run():
    outcome = []

    def run(stop):
        outcome.append(wait_for_stop(stop))
        raise RuntimeError("the run's error, which the interrupt must hide")

    timer = interrupt_soon()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            run_interruptibly(run)
    finally:
        timer.join()
    assert outcome == ["stopped"]  # and run_interruptibly waited for the run to end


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
def test_sigterm_in_the_command_line_stops_the_compiled_run():
    plan, spy = long_plan()
    timer = interrupt_soon(signal.SIGTERM)
    with termination_as_interrupt():  # as the command line runs: SIGTERM raises Terminated
        timer.start()
        try:
            with pytest.raises(Terminated):
                plan.run([table_gains(paper.TABLE_III, fuzzy=True)])
                time.sleep(10)  # the run ended first: the signal lands here, the assert fails
        finally:
            timer.cancel()
            timer.join()
    assert_cancelled_early(spy, plan.settings.n_steps)


@needs_kernel
def test_the_compiled_run_stops_on_ctrl_c():
    plan, spy = long_plan()
    timer = interrupt_soon()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            plan.run([table_gains(paper.TABLE_III, fuzzy=True)])
            time.sleep(10)  # the run ended first: the signal lands here, and the assert fails
    finally:
        timer.cancel()
        timer.join()
    assert_cancelled_early(spy, plan.settings.n_steps)


@pytest.mark.parametrize("exc", [Terminated(signal.SIGTERM), KeyboardInterrupt()])
def test_an_interruption_python_can_only_report_is_delivered_again(exc, capsys):
    """A signal that lands in a weakref callback (or a __del__) raises there, where Python
    only prints "Exception ignored" and goes on (the fuzz test's random SIGHUP found one):
    inside termination_as_interrupt it is sent again and reaches the code."""
    import weakref

    class Thing:
        pass

    def callback(_ref):
        raise exc

    with pytest.raises(KeyboardInterrupt) as caught:
        with termination_as_interrupt():
            thing = Thing()
            ref = weakref.ref(thing, callback)
            del thing  # the callback raises where the exception cannot propagate
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline:  # the re-sent signal is handled here
                time.sleep(0.001)
    assert ref() is None
    assert type(caught.value) is type(exc)
    if isinstance(exc, Terminated):
        assert caught.value.signum == signal.SIGTERM
    assert "Exception ignored" not in capsys.readouterr().err
    assert signal.getsignal(signal.SIGTERM) is not None  # the handlers are restored
