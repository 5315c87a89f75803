"""Our own plant driven through a ControlLoop, as a user's loop would drive theirs."""

from __future__ import annotations

import numpy as np

from taskspace_fsmc import experiment
from taskspace_fsmc.simulation.python_loop import Plant


def drive_our_plant(loop, spec: experiment.ExperimentSpec,
                    outcome: experiment.ExperimentOutcome) -> np.ndarray:
    """The torques of ``loop`` over ``outcome``'s run, stepping its true arm (RK4) and
    measuring it as simulate's sensor does: (N + 1, nv)."""
    plant_model = outcome.plant
    plant = Plant(plant_model, experiment.build_disturbance(spec, plant_model))
    q, qd = loop.q0.copy(), np.zeros(plant_model.nv)
    loop.reset()
    us = []
    for k in range(outcome.result.t.size):
        t = k * loop.dt
        us.append(loop(q, qd, t, measurement=plant_model.measure(q, qd)))
        q, qd = plant.step(t, q, qd, us[-1], loop.dt, "rk4")
    return np.array(us)
