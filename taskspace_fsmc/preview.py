"""The configurations a redundant arm goes through under the controllers, before the run.

A redundant arm's joints are not fixed by the task: the controllers realise the task's
motion through the dynamically consistent inverse (the motion of least kinetic energy, which
swings light wrist joints far) and hold the rest with the null-space posture, so the arm
drifts along its self-motion. Inverse kinematics (workspace.follow_reference) takes the
Euclidean least-norm path instead and misses that drift: on the xArm7's 10 cm circle the
wrist roll leaves the IK path by 1.5 rad, where the task inertia is five times lighter in
one direction, and gains sized on the IK path made the sliding loop's discrete rate
dt lambda_max(D_x^-1 G) reach 2 (a sign-alternating divergence).

The preview runs the reference on the controller's own model with the computed-torque PD
and the default posture (controllers.baselines, controllers.base): its task error stays
below a millimetre, so its null-space motion is that of any task-space controller tracking
the same reference with the same posture, *when the controller's model is the plant*: on
the xArm7's default 4 s FSMC run with a perfect estimate, the run's joints stay within
17 mrad of the preview's (2 mrad at the end). With the command line's default estimate
(link masses x 1.1) they leave it by up to 2.7 rad mid-run (t = 2.0 s) and come back within
0.11 rad by the end: the estimate's dynamically consistent projector is not the plant's, so
part of the task force moves the plant's null space, which the posture pulls back only
slowly. The preview is the motion the gains are sized on, not a prediction of a mismatched
run's joints.
"""

from __future__ import annotations

import numpy as np

from taskspace_fsmc.controllers.baselines import ComputedTorquePD
from taskspace_fsmc.errors import TaskspaceFsmcError
from taskspace_fsmc.model import TaskSpaceModel
from taskspace_fsmc.references import Reference
from taskspace_fsmc.simulation import SimulationSettings, simulate

#: the preview's control period (s) and integrator: its PD (40 1/s) on its own model (exact
#: cancellation) is slow next to 4 ms, and semi-implicit Euler at 4 ms costs a third of RK4 at
#: 2 ms for configurations within 4 mrad of RK4's at 2 ms (60 s runs: xArm7 3.7, Panda 1.2,
#: UR10 0.7, UR5 0.2 mrad): far inside the preview's own distance from a controller's run
PREVIEW_DT_S = 4e-3
PREVIEW_INTEGRATOR = "semi-implicit-euler"
#: configurations kept along the preview
PREVIEW_SAMPLES = 40


def preview_configurations(model: TaskSpaceModel, reference: Reference, q0: np.ndarray,
                           duration_s: float) -> list[np.ndarray]:
    """``PREVIEW_SAMPLES`` configurations, evenly spaced in time, of ``model`` following
    ``reference`` from ``q0`` for ``duration_s`` under the computed-torque PD with the
    default posture (no disturbance, no limits). Empty for an arm that is not redundant (its
    joints follow from the task: the IK path has them) and where the preview cannot follow
    the reference (it stops at a singularity, or diverges)."""
    if not model.is_redundant:
        return []
    q0 = np.asarray(q0, dtype=float)
    controller = ComputedTorquePD(model, ComputedTorquePD.default_gains(model, q0))
    dt = min(PREVIEW_DT_S, duration_s)
    settings = SimulationSettings(duration_s=duration_s, dt_s=dt, ideal_plant=True,
                                  check_reference=False, integrator=PREVIEW_INTEGRATOR)
    try:
        result = simulate(model, controller, reference, q0=q0, settings=settings)
    except TaskspaceFsmcError:  # the run's own checks will say what is wrong
        return []
    picks = np.linspace(0, len(result.t) - 1, PREVIEW_SAMPLES + 1).round().astype(int)[1:]
    return [np.array(result.q[k]) for k in picks]
