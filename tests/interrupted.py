"""A tuning objective that stops the tuner as Ctrl-C would, for the resume tests."""

from __future__ import annotations

from taskspace_fsmc.tuning import TuningObjective


class InterruptedAfter(TuningObjective):
    """Ctrl-C (KeyboardInterrupt) at the first batch that starts after ``after`` evaluations.

    The trigger is class state, not fields, so the objective's settings (which the checkpoint
    compares on resume) are those of a plain TuningObjective of the same class.
    """

    after = float("inf")
    seen = 0

    def evaluate_many(self, X, threads=1):
        if InterruptedAfter.seen >= InterruptedAfter.after:
            raise KeyboardInterrupt
        InterruptedAfter.seen += len(X)
        return super().evaluate_many(X, threads=threads)
