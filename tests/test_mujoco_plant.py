"""MuJoCo as a second plant (issue 14): with equal physics it is our plant.

With the URDF's limits off in both (``ideal_plant`` for ours, ``mujoco_limits=False`` for
MuJoCo's compile of the same URDF), MuJoCo's RK4 and ours integrate the same rigid-body
dynamics under the same controller, so the closed loops agree on the tracking error to what
the two implementations' rounding and MuJoCo's own inertia handling leave: the issue's bound
is 10 um; measured over these 1.5 s runs, 0.002 um (UR5), 0.006 um (Panda), 0.27 um (xArm7),
against tracking errors of 26, 40 and 350 um.
"""

from __future__ import annotations

import numpy as np
import pytest

from taskspace_fsmc.experiment import ExperimentSpec, run_experiment

pytest.importorskip("mujoco")


@pytest.mark.parametrize("arm", ["ur5", "panda", "xarm7"])
def test_with_limits_off_mujoco_tracks_as_our_plant_does(arm):
    def run(plant: str):
        spec = ExperimentSpec(robot=arm, duration_s=1.5, settling_window_s=0.5, plant=plant,
                              ideal_plant=True, mujoco_limits=False)
        return run_experiment(spec).result

    ours, theirs = run("pinocchio"), run("mujoco")
    assert ours.e.shape == theirs.e.shape
    gap = np.max(np.linalg.norm(ours.e - theirs.e, axis=1))
    assert gap < 10e-6, f"{arm}: the tracking errors differ by {gap * 1e6:.2f} um"
    # the runs are not trivially equal: the arm moved and the error was not zero
    assert np.ptp(ours.x, axis=0).max() > 0.01
    assert np.max(np.linalg.norm(ours.e, axis=1)) > 100 * max(gap, 1e-9)
