"""simulate(): one closed-loop run, on the compiled kernel when it can, else in Python."""

from __future__ import annotations

from typing import Any

import numpy as np

from taskspace_fsmc import resources
from taskspace_fsmc.controllers.base import TaskSpaceController
from taskspace_fsmc.disturbances import Disturbance
from taskspace_fsmc.errors import InvalidParameterError, ShapeError
from taskspace_fsmc.limits import JointLimits
from taskspace_fsmc.model import TaskSpaceModel
from taskspace_fsmc.references import Reference
from taskspace_fsmc.simulation import compiled
from taskspace_fsmc.simulation.python_loop import simulate_python
from taskspace_fsmc.simulation.settings import (
    ENGINES,
    SimulationResult,
    SimulationSettings,
    check_start_within_limits,
)
from taskspace_fsmc.uncertainty import PlantEffects


def simulate(
    plant_model: TaskSpaceModel,
    controller: TaskSpaceController,
    reference: Reference,
    disturbance: Disturbance | None = None,
    *,
    q0: np.ndarray,
    qd0: np.ndarray | None = None,
    settings: SimulationSettings | None = None,
    plant_effects: PlantEffects | None = None,
    progress: bool = False,
    engine: str = "auto",
    plant: Any = None,
) -> SimulationResult:
    """Run the closed loop and return its time series.

    Args:
        plant_model: the true arm seen through the task frame and axes.
        controller: any :class:`TaskSpaceController` (it holds the estimated model).
        reference: the desired trajectory, with as many axes as the task.
        disturbance: task-space force on the plant (default none).
        q0, qd0: initial joint state (rad, rad/s; qd0 defaults to rest).
        settings: duration, rates, integrator and stop criteria.
        plant_effects: friction in the plant, noise and delay on the measurement.
        progress: show a progress bar (tqdm) on stderr (Python engine; compiled runs take
            milliseconds).
        engine: "auto" (default) runs the compiled kernel when it is built and supports the
            set-up (the four controllers of taskspace_fsmc.controllers), else this module's
            Python loop; "python" forces the Python loop (the readable reference); "compiled"
            requires the kernel. Both give the same trajectories (tests/test_kernel.py);
            ``result.engine`` says which ran.
        plant: another integrator of the arm with :class:`~.python_loop.Plant`'s ``step``,
            e.g. :class:`~taskspace_fsmc.simulation.mujoco_plant.MujocoPlant`; it runs on
            the Python engine (None: ours).

    Raises:
        SimulationDivergedError: a non-finite state or torque, or a bound exceeded; the
            message says when and which quantity.
        SingularConfigurationError: sigma_min(J) fell below its bound.
        WorkspaceError, TrajectorySingularError, JointLimitError: found before the run
            (unless ``settings.check_reference`` is False): the reference leaves the arm's
            reach, or following it passes a singular configuration or (a plant with limits)
            drives a joint beyond its position limit; the message gives time and point.
        InvalidParameterError: q0 is beyond a position limit of a plant with limits.

    Unless ``settings.ideal_plant``, the plant enforces the URDF's limits
    (:mod:`taskspace_fsmc.limits`).
    """
    if engine not in ENGINES:
        raise InvalidParameterError(f"engine {engine!r} is not known; choose one of {ENGINES}")
    settings = settings or SimulationSettings()
    n_axes = plant_model.n_axes
    # issue 16: a run too long to record is refused before anything is allocated
    resources.check_simulation(settings.duration_s, settings.dt_s, plant_model.nq,
                               plant_model.nv, n_axes)
    plant_model.check_state(np.asarray(q0, dtype=float), qd0)
    if reference.dim != n_axes:
        raise ShapeError(f"reference has {reference.dim} axes but the task {plant_model.axes} "
                         f"has {n_axes}")
    if not settings.ideal_plant:
        check_start_within_limits(JointLimits.from_model(plant_model.model),
                                  np.asarray(q0, dtype=float))
    if settings.check_reference:
        from taskspace_fsmc.workspace import check_reference

        check_reference(plant_model, reference, np.asarray(q0, dtype=float), settings.duration_s,
                        settings.dt_s, settings.min_singular_value,
                        joint_limits=not settings.ideal_plant)
    if plant is not None and engine == "compiled":
        raise InvalidParameterError("engine='compiled' integrates our own plant only; another "
                                    "plant runs on engine='python' or 'auto'")
    if engine != "python" and plant is None:
        reason = compiled.unsupported_reason(plant_model, controller, plant_effects)
        if reason is None:
            return compiled.simulate_compiled(plant_model, controller, reference, disturbance,
                                              q0=q0, qd0=qd0, settings=settings,
                                              plant_effects=plant_effects)
        if engine == "compiled":
            raise InvalidParameterError(f"engine='compiled' cannot run this set-up: {reason}")
    if controller.model.n_axes != n_axes:
        raise ShapeError(f"controller's task has {controller.model.n_axes} axes, the plant's "
                         f"{n_axes}")
    return simulate_python(plant_model, controller, reference, disturbance, q0=q0, qd0=qd0,
                           settings=settings, plant_effects=plant_effects, progress=progress,
                           plant=plant)
