"""The compiled closed loop: whole rollouts in C++ (``taskspace_fsmc._kernel``), same answers.

The extension (cpp/kernel.cpp, built by the package's own build) runs the loop of
:func:`taskspace_fsmc.simulation.simulate` step for step: zero-order-hold control at ``dt``, the
plant by RK4 or semi-implicit Euler with ``substeps``, the disturbance applied as
u - J_true^T T_dx(t) at each stage time, friction, sensor noise and delay, and the control
laws of the registered controllers that name one (``kernel_law``), with force, torque and
torque-rate limits, the saturation-aware switching, the null-space posture of redundant arms
(gravity-compensated, with joint-limit avoidance), and the plant's limits of
:mod:`taskspace_fsmc.limits` (effort saturation, rigid stops; ``JOINT_LIMIT_FIELDS`` rows).
The layout of every array that crosses over is the extension's own (:class:`Layout`). Python does
what is generic: the models are handed over with ``model.saveToString()``, the reference is sampled
on the control grid and the disturbance at the integrator's stage times (the very float times
the Python path uses), the sensor noise is drawn from the same seeded generator. The kernel then
returns the metrics (running sums, memory independent of the duration) or the full time series.

Two entry points:

* :func:`simulate_compiled` has the signature of :func:`~taskspace_fsmc.simulation.simulate`
  and returns a :class:`~taskspace_fsmc.simulation.SimulationResult` (raising the same errors);
* :func:`rollout_batch` runs one scenario for a batch of gain sets, spread over threads with
  the GIL released, and returns metrics dicts (or results).

When the extension is missing, :func:`available` is False and callers use the Python path.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from taskspace_fsmc.controllers import (
    CONTROLLERS,
    PostureGains,
    TaskSpaceController,
    controller_class,
)
from taskspace_fsmc.disturbances import ConstantDisturbance, Disturbance, NoDisturbance
from taskspace_fsmc.errors import (
    EngineUnavailableError,
    InvalidParameterError,
    ShapeError,
    SimulationError,
)
from taskspace_fsmc.limits import JointLimits
from taskspace_fsmc.metrics import Metrics, by_unit, is_orientation, limit_metrics
from taskspace_fsmc.model import TaskSpaceModel
from taskspace_fsmc.references import Reference
from taskspace_fsmc.simulation.interruptible import run_interruptibly
from taskspace_fsmc.simulation.settings import (
    SimulationResult,
    SimulationSettings,
    check_start_within_limits,
    check_step,
    singular_error,
)
from taskspace_fsmc.uncertainty import PlantEffects

try:  # pinocchio first: it loads libpinocchio_default.so that the extension links to
    import pinocchio  # noqa: F401

    from taskspace_fsmc import _kernel  # type: ignore[attr-defined]

    IMPORT_ERROR: str | None = None
except ImportError as exc:  # not built, or built against another Pinocchio
    _kernel = None
    IMPORT_ERROR = f"{type(exc).__name__}: {exc}"



class Layout:
    """Offsets of the named fields of one row of a kernel array, for one problem's sizes.

    The fields and their sizes come from the extension (``_kernel.SERIES_FIELDS`` and the
    like: name and one of "1", "nq", "nv", "n", "n*n"), so the layout is written once, in
    cpp/kernel.cpp.
    """

    def __init__(self, fields: Sequence[tuple[str, str]], nq: int, nv: int, n: int):
        sizes = {"1": 1, "nq": nq, "nv": nv, "n": n, "n*n": n * n}
        self.slices: dict[str, slice] = {}
        at = 0
        for name, size in fields:
            self.slices[name] = slice(at, at + sizes[size])
            at += sizes[size]
        self.width = at

    def __getitem__(self, name: str) -> slice:
        return self.slices[name]


def laws() -> tuple[str, ...]:
    """The control laws the extension compiles (empty when it is not built)."""
    return tuple(_kernel.LAWS) if _kernel is not None else ()


def _law_code(cls: type) -> int | None:
    law = cls.__dict__.get("kernel_law")  # the class's own: a subclass may change the law
    return _kernel.LAWS.index(law) if _kernel is not None and law in _kernel.LAWS else None


def supports_controller(cls: type) -> bool:
    """True when the extension is built and computes controller class ``cls`` exactly."""
    return _law_code(cls) is not None


def _layouts(nq: int, nv: int, n: int) -> dict[str, Layout]:
    return {name: Layout(getattr(_kernel, f"{name.upper()}_FIELDS"), nq, nv, n)
            for name in ("gain", "series", "metric", "snapshot", "joint_limit")}


def available() -> bool:
    """True when the compiled extension is importable."""
    return _kernel is not None


def default_threads() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def unsupported_reason(plant_model: TaskSpaceModel,
                       controller: TaskSpaceController | type[TaskSpaceController],
                       plant_effects: PlantEffects | None = None) -> str | None:
    """Why the kernel cannot run this set-up (None: it can).

    ``controller`` is a controller instance or class. Every reference, disturbance and plant
    effect is supported; the controller's class must name a compiled law itself
    (``kernel_law``): a subclass that does not may change the law the kernel compiles.
    """
    if _kernel is None:
        return f"the compiled kernel is not built ({IMPORT_ERROR})"
    cls = controller if isinstance(controller, type) else type(controller)
    if not supports_controller(cls):
        compiled = [c.__name__ for c in CONTROLLERS.values() if supports_controller(c)]
        return (f"controller class {cls.__name__} has no compiled law (compiled: "
                f"{', '.join(compiled)})")
    if isinstance(controller, type):
        return None
    model = controller.model
    if (model.nq, model.nv) != (plant_model.nq, plant_model.nv):
        return "the controller's model and the plant differ in their joints"
    if tuple(model.axes) != tuple(plant_model.axes):
        return "the controller's task axes differ from the plant's"
    del plant_effects  # friction, noise and delay are all compiled
    return None


def supports(plant_model: TaskSpaceModel,
             controller: TaskSpaceController | type[TaskSpaceController],
             plant_effects: PlantEffects | None = None) -> bool:
    """True when :func:`simulate_compiled` / :func:`rollout_batch` can run this set-up."""
    return unsupported_reason(plant_model, controller, plant_effects) is None


# -- inputs ----------------------------------------------------------------------------------
def _problem(plant_model: TaskSpaceModel, estimated_model: TaskSpaceModel):
    if tuple(plant_model.axes) != tuple(estimated_model.axes):
        raise ShapeError(f"controller's task axes {estimated_model.axes} differ from the "
                         f"plant's {plant_model.axes}")
    return _kernel.Problem(
        plant_model.model.saveToString(), estimated_model.model.saveToString(),
        int(plant_model.frame_id), int(estimated_model.frame_id),
        [int(r) for r in plant_model.rows], float(estimated_model.damping_threshold),
        float(estimated_model.damping))


def has_stability_terms() -> bool:
    """True when the built kernel has ``Problem.stability_terms`` (an older build has not)."""
    return _kernel is not None and hasattr(_kernel.Problem, "stability_terms")


def stability_problem(plant_model: TaskSpaceModel):
    """A kernel Problem of the plant alone, for ``Problem.stability_terms`` (true model)."""
    return _problem(plant_model, plant_model)


def _gains_object(cls: type[TaskSpaceController], gains):
    gains_class: Any = cls.gains_class
    if isinstance(gains, dict):
        return gains_class.from_dict(gains)
    if not isinstance(gains, gains_class):
        raise InvalidParameterError(
            f"controller {cls.name!r} takes {gains_class.__name__}, got {type(gains).__name__}")
    return gains


def _pack_gains(cls: type[TaskSpaceController], gains_list: Sequence, layout: Layout,
                dt: float, n_axes: int) -> np.ndarray:
    """(B, gain row width): each gain set's cls.kernel_gains() at its fields' offsets, and the
    anti-windup decay 1 / (1 + r dt) of TaskSpaceController.compute."""
    out = np.zeros((len(gains_list), layout.width))
    for b, g in enumerate(gains_list):
        for name, value in cls.kernel_gains(g).items():
            out[b, layout[name]] = np.asarray(value, dtype=float).reshape(-1)
        rate = np.broadcast_to(cls.windup_rate(g), (n_axes,)).astype(float)
        out[b, layout["windup_decay"]] = 1.0 / (1.0 + rate * dt)
    return out


def joint_limit_table(limits: JointLimits, layout: Layout, zone: np.ndarray | None = None
                      ) -> np.ndarray:
    """(nv, row width): the kernel's rows of joint limits (kJointLimitFields)."""
    out = np.zeros((limits.nv, layout.width))
    out[:, layout["q_index"]] = limits.q_index[:, None]
    has = limits.has_position_limit
    for name, values in (("lower", limits.lower), ("upper", limits.upper),
                         ("zone", zone if zone is not None else np.zeros(limits.nv))):
        out[:, layout[name]] = np.where(has, values, 0.0)[:, None]
    out[:, layout["effort"]] = limits.effort[:, None]
    out[:, layout["velocity"]] = limits.velocity[:, None]
    return out


def _stage_times(settings: SimulationSettings) -> np.ndarray:
    """(N, substeps, stages) float times at which Plant.step evaluates the disturbance."""
    N, h = settings.n_steps, settings.dt_s / settings.substeps
    t_axis = np.arange(N + 1) * settings.dt_s
    t_sub = t_axis[:N, None] + np.arange(settings.substeps)[None, :] * h
    if settings.integrator == "semi-implicit-euler":
        return t_sub[:, :, None]
    return np.stack([t_sub, t_sub + 0.5 * h, t_sub + h], axis=-1)


def sample_disturbance(disturbance: Disturbance, settings: SimulationSettings,
                       n_axes: int) -> np.ndarray:
    """T_dx at every stage time of the run, (N * substeps * stages, n_axes)."""
    times = _stage_times(settings).reshape(-1)
    if type(disturbance) is NoDisturbance:
        return np.zeros((len(times), n_axes))
    if type(disturbance) is ConstantDisturbance:
        value = np.asarray(disturbance(0.0), dtype=float)
        _check_dim(value, n_axes)
        return np.broadcast_to(value, (len(times), n_axes)).copy()
    out = np.asarray(disturbance.sample_grid(times), dtype=float)  # vectorised where it can
    if out.shape != (len(times), n_axes):
        raise ShapeError(f"disturbance gives shape {out.shape[1:]}, the task has {n_axes} axes")
    return out


def _check_dim(value: np.ndarray, n_axes: int) -> None:
    if value.shape != (n_axes,):
        raise ShapeError(f"disturbance gives shape {value.shape}, the task has {n_axes} axes")


def sample_reference(reference: Reference, settings: SimulationSettings,
                     has_orientation: bool) -> dict[str, np.ndarray]:
    """x_d, xdot_d, xddot_d (and R_d, row-major) at the control ticks."""
    return sample_reference_at(reference, np.arange(settings.n_steps + 1) * settings.dt_s,
                               has_orientation)


def sample_reference_at(reference: Reference, t_axis: np.ndarray,
                        has_orientation: bool) -> dict[str, np.ndarray]:
    """x_d, xdot_d, xddot_d (each (len(t_axis), dim)) and "rotation" (R_d row-major,
    (len(t_axis), 9), or (0, 9) without orientation) at the times ``t_axis``."""
    K = len(t_axis)
    n = reference.dim
    out = {k: np.empty((K, n)) for k in ("x_d", "xdot_d", "xddot_d")}
    rot = np.empty((K if has_orientation else 0, 9))
    if not has_orientation:  # one vectorised call (Reference.sample_grid)
        x, v, a = reference.sample_grid(t_axis)
        if x.shape != (K, n):
            raise ShapeError(f"reference gives shape {x.shape[1:]}, the task has {n} axes")
        out["x_d"][:], out["xdot_d"][:], out["xddot_d"][:] = x, v, a
        out["rotation"] = rot
        return out
    for k, t in enumerate(t_axis.tolist()):
        ref = reference.sample(t)
        out["x_d"][k], out["xdot_d"][k], out["xddot_d"][k] = ref.x, ref.xdot, ref.xddot
        if has_orientation:
            if ref.rotation is None:
                raise InvalidParameterError(
                    "task axes include orientation, so the reference must give a rotation "
                    "(use PoseReference)")
            rot[k] = np.asarray(ref.rotation, dtype=float).reshape(-1)
    out["rotation"] = rot
    return out


def sample_noise(plant_effects: PlantEffects | None, settings: SimulationSettings) -> np.ndarray:
    """The sensor noise of :class:`~taskspace_fsmc.uncertainty.TaskSensor`, drawn in its order.

    (N+1, 12): position (3), velocity (6), rotation vector (3) per tick; empty without noise.
    """
    e = plant_effects
    if e is None or not (e.position_noise_m > 0 or e.velocity_noise > 0
                         or e.rotation_noise_rad > 0):
        return np.empty((0, 12))
    rng = np.random.default_rng(e.seed)
    out = np.zeros((settings.n_steps + 1, 12))
    for k in range(settings.n_steps + 1):
        if e.position_noise_m > 0:
            out[k, :3] = rng.normal(scale=e.position_noise_m, size=3)
        if e.velocity_noise > 0:
            out[k, 3:9] = rng.normal(scale=e.velocity_noise, size=6)
        if e.rotation_noise_rad > 0:
            out[k, 9:] = rng.normal(scale=e.rotation_noise_rad, size=3)
    return out


def _law_settings(dt: float, posture: PostureGains, anti_windup: bool) -> dict[str, float]:
    """The settings entries the control law reads: the same for a rollout and a tick."""
    return {"dt": dt, "posture_kp": posture.kp, "posture_kd": posture.kd,
            "posture_compensate": posture.compensate, "limit_gain": posture.limit_gain,
            "anti_windup": anti_windup}


def _as_settings(values: dict) -> np.ndarray:
    """The extension's settings vector, in its order (``_kernel.SETTINGS``)."""
    return np.array([float(values[k]) for k in _kernel.SETTINGS])


def _settings_vector(settings: SimulationSettings, posture: PostureGains,
                     plant_effects: PlantEffects | None, settling_window: float,
                     convergence_tol: float, anti_windup: bool) -> np.ndarray:
    e = plant_effects or PlantEffects()
    friction = e.has_friction
    return _as_settings({
        "substeps": settings.substeps,
        "integrator": 0 if settings.integrator == "rk4" else 1, "n_steps": settings.n_steps,
        "min_sigma": settings.min_singular_value or 0.0, "max_error": settings.max_error,
        "max_qd": settings.max_joint_velocity, "settling": settling_window,
        "conv_tol": convergence_tol,
        "viscous": e.viscous if friction else 0.0, "coulomb": e.coulomb if friction else 0.0,
        "coulomb_velocity": e.coulomb_velocity, "delay": e.delay_steps,
        "ideal_plant": settings.ideal_plant,
        **_law_settings(settings.dt_s, posture, anti_windup),
    })


def _limit(value, n: int) -> np.ndarray:
    if value is None:
        return np.empty(0)
    return np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=float), (n,)))


# -- outputs ---------------------------------------------------------------------------------
#: the metrics a stopped rollout has none of (NaN, or None where None means "no such rows")
_METRIC_KEYS = ("max_abs_error_m", "max_abs_error_rad", "max_abs_error_after_settling_m",
                "max_abs_error_after_settling_rad", "mrse_m", "mrse_orientation_rad",
                "convergence_time_s", "rms_torque_Nm", "peak_torque_Nm", "chattering_index")
# (and "limits", None for a stopped rollout)


def _metrics_dict(row: np.ndarray, layout: Layout, axes: tuple[str, ...], N: int, dt: float,
                  settling_window: float, convergence_tol: float, limits: JointLimits,
                  enforced: bool, torque_rate_limit) -> dict[str, Any]:
    """Metrics.to_dict() of one rollout, from the kernel's running sums."""
    t_axis = np.arange(N + 1) * dt
    has_lin = any(not is_orientation(a) for a in axes)
    has_rot = any(is_orientation(a) for a in axes)
    conv: list[float | None] = []
    for value in row[layout["last_tick_above_tol"]]:
        k = int(value)
        conv.append(float(t_axis[0]) if k < 0 else (None if k == N else float(t_axis[k + 1])))
    chat = row[layout["sum_u_second_difference_squared"]]
    max_m, max_rad = by_unit(row[layout["max_abs_error"]].tolist(), axes)
    after_m, after_rad = by_unit(row[layout["max_abs_error_after_settling"]].tolist(), axes)
    return Metrics(
        axes=list(axes), max_abs_error_m=max_m, max_abs_error_rad=max_rad,
        max_abs_error_after_settling_m=after_m, max_abs_error_after_settling_rad=after_rad,
        mrse_m=float(row[layout["sum_error_norm_linear"]][0] / (N + 1)) if has_lin else None,
        mrse_orientation_rad=(float(row[layout["sum_error_norm_angular"]][0] / (N + 1))
                              if has_rot else None),
        convergence_time_s=conv,
        rms_torque_Nm=np.sqrt(row[layout["sum_u_squared"]] / (N + 1)).tolist(),
        peak_torque_Nm=row[layout["peak_abs_u"]].tolist(),
        chattering_index=(np.sqrt(chat / (N - 1)) if N + 1 >= 3
                          else np.zeros_like(chat)).tolist(),
        settling_window_s=float(settling_window), convergence_tol_m=float(convergence_tol),
        convergence_tol_rad=float(convergence_tol),
        limits=limit_metrics(
            limits, enforced, torque_rate_limit, N, dt,
            margin_lower=row[layout["min_margin_lower"]],
            margin_upper=row[layout["min_margin_upper"]],
            ticks_at_position_limit=row[layout["ticks_at_position_limit"]],
            ticks_at_effort_limit=row[layout["ticks_at_effort_limit"]],
            peak_torque=row[layout["peak_abs_tau"]],
            peak_torque_step=row[layout["peak_abs_tau_step"]],
            peak_velocity=row[layout["peak_abs_qd"]])).to_dict()


def _failure(code: int, k: int, snap: np.ndarray, layout: Layout,
             settings: SimulationSettings) -> SimulationError:
    """The exception simulate() raises at this failure, with its message."""
    t = float(np.arange(settings.n_steps + 1)[k] * settings.dt_s)
    q, qd, u, e = (snap[layout[name]] for name in ("q", "qd", "u", "e"))
    if _kernel.STATUS[code] == "singular":
        return singular_error(t, float(snap[layout["sigma_min"]][0]), q, settings)
    try:  # the bounds of _check_step: let it word the error, as simulate() does
        check_step(t, q, qd, u, e, settings)
    except SimulationError as exc:
        return exc
    raise RuntimeError(f"internal error: kernel status {code} at t = {t} but the state passes")


# -- entry points ----------------------------------------------------------------------------
class RolloutPlan:
    """One scenario, sampled once, ready to be run for any number of gain batches.

    The reference, the disturbance and the sensor noise are sampled and the models handed to
    the extension when the plan is made; :meth:`run` then costs only the compiled rollouts,
    which is what a tuner evaluating batch after batch wants. Arguments as for
    :func:`rollout_batch`.
    """

    def __init__(
        self,
        plant_model: TaskSpaceModel,
        estimated_model: TaskSpaceModel,
        controller: type[TaskSpaceController] | str,
        reference: Reference,
        disturbance: Disturbance | None,
        q0: np.ndarray,
        qd0: np.ndarray | None = None,
        settings: SimulationSettings | None = None,
        *,
        torque_limit=None,
        force_limit=None,
        posture: PostureGains | None = None,
        plant_effects: PlantEffects | None = None,
        settling_window: float = 1.0,
        convergence_tol: float = 1e-3,
        torque_rate_limit=None,
        anti_windup: bool = True,
    ):
        if _kernel is None:
            raise EngineUnavailableError(f"the compiled kernel is not available: {IMPORT_ERROR}")
        cls = controller_class(controller) if isinstance(controller, str) else controller
        reason = unsupported_reason(plant_model, cls)
        if reason is not None:
            raise InvalidParameterError(f"the compiled kernel cannot run this set-up: {reason}")
        settings = settings or SimulationSettings()
        n, nq, nv = plant_model.n_axes, plant_model.nq, plant_model.nv
        q = np.array(q0, dtype=float)
        qd = np.zeros(nv) if qd0 is None else np.array(qd0, dtype=float)
        plant_model.check_state(q, qd)
        if reference.dim != n:
            raise ShapeError(f"reference has {reference.dim} axes but the task "
                             f"{plant_model.axes} has {n}")
        if estimated_model.n_axes != n:
            raise ShapeError(f"controller's task has {estimated_model.n_axes} axes, the "
                             f"plant's {n}")
        if not convergence_tol > 0:
            raise InvalidParameterError(f"convergence_tol must be > 0 m, got {convergence_tol}")
        posture = posture if posture is not None else PostureGains()
        if posture.posture is not None and np.shape(posture.posture) != (nq,):
            raise ShapeError(f"posture must have shape ({nq},), got {np.shape(posture.posture)}")
        self.plant_model, self.controller, self.settings = plant_model, cls, settings
        self.layouts = _layouts(nq, nv, n)
        self.reference, self.plant_effects = reference, plant_effects
        self.disturbance = disturbance or NoDisturbance(n)
        self.settling_window, self.convergence_tol = float(settling_window), convergence_tol
        self.q0, self.qd0 = q, qd
        self.refs = sample_reference(reference, settings, plant_model.has_orientation)
        self.dist = sample_disturbance(self.disturbance, settings, n)
        self.noise = sample_noise(plant_effects, settings)
        self.problem = _problem(plant_model, estimated_model)
        self.settings_vector = _settings_vector(settings, posture, plant_effects,
                                                settling_window, convergence_tol,
                                                bool(anti_windup))
        self.torque_limit, self.force_limit = _limit(torque_limit, nv), _limit(force_limit, n)
        self.torque_rate_limit = _limit(torque_rate_limit, nv)
        self.limits = JointLimits.from_model(plant_model.model)
        estimated_limits = JointLimits.from_model(estimated_model.model)
        self.plant_limits = joint_limit_table(self.limits, self.layouts["joint_limit"])
        self.controller_limits = joint_limit_table(
            estimated_limits, self.layouts["joint_limit"],
            estimated_limits.zone(posture.limit_zone))
        if not settings.ideal_plant:
            check_start_within_limits(self.limits, q)
        self.posture = (np.empty(0) if posture.posture is None
                        else np.asarray(posture.posture, dtype=float))

    def _rate_limit(self) -> np.ndarray | None:
        return self.torque_rate_limit if self.torque_rate_limit.size else None

    def run(self, gains_list: Sequence, keep_series: bool = False,
            threads: int | None = None) -> list:
        """Roll out every gain set; entries as documented in :func:`rollout_batch`.

        The kernel runs on a worker thread (:func:`~.interruptible.run_interruptibly`), so
        that an interruption stops the rollouts within 256 ticks.
        """
        settings, plant_model = self.settings, self.plant_model
        if not keep_series and not (0 <= self.settling_window < settings.n_steps * settings.dt_s):
            raise InvalidParameterError(
                f"settling_window must be in [0, {settings.n_steps * settings.dt_s}) s (the "
                f"run's length), got {self.settling_window}")
        cls, layouts = self.controller, self.layouts
        gains_objs = [_gains_object(cls, g) for g in gains_list]
        if not gains_objs:
            return []
        B, N, W = len(gains_objs), settings.n_steps, layouts["series"].width
        series = np.empty((B, N + 1, W) if keep_series else (0, 1, W))
        metrics = np.empty((B, layouts["metric"].width))
        status = np.zeros((B, 2), dtype=np.int64)
        snapshot = np.zeros((B, layouts["snapshot"].width))
        refs = self.refs
        gains = _pack_gains(cls, gains_objs, layouts["gain"], settings.dt_s, plant_model.n_axes)
        kernel_s = [0.0]

        def run(stop: np.ndarray) -> None:
            start = time.perf_counter()
            self.problem.run(
                _law_code(cls), gains, self.settings_vector,
                self.q0, self.qd0, refs["x_d"], refs["xdot_d"], refs["xddot_d"],
                refs["rotation"], self.dist, self.torque_limit, self.force_limit, self.posture,
                self.noise, self.plant_limits, self.controller_limits, self.torque_rate_limit,
                series, metrics, status, snapshot,
                int(threads) if threads is not None else default_threads(), stop)
            kernel_s[0] = time.perf_counter() - start

        run_interruptibly(run)
        wall = kernel_s[0] / B
        out: list = []
        for b, g in enumerate(gains_objs):
            code, k = int(status[b, 0]), int(status[b, 1])
            error = (_failure(code, k, snapshot[b], layouts["snapshot"], settings) if code
                     else None)
            if keep_series:
                out.append(error if error is not None else _result(
                    series[b], layouts["series"], refs, self.dist, self.disturbance,
                    self.reference, plant_model, cls.name, g, settings, self.plant_effects,
                    wall, self.limits, self._rate_limit()))
                continue
            entry = _metrics_dict(metrics[b], layouts["metric"], plant_model.axes, N,
                                  settings.dt_s, self.settling_window, self.convergence_tol,
                                  self.limits, not settings.ideal_plant, self._rate_limit())
            if error is not None:  # a stopped run has no metrics
                for key in _METRIC_KEYS:
                    value = entry[key]
                    entry[key] = ([np.nan] * len(value) if isinstance(value, list)
                                  else (None if value is None else np.nan))
            if error is not None:
                entry["limits"] = None
            entry.update(ok=error is None, error=str(error) if error else None,
                         error_type=type(error).__name__ if error else None,
                         error_time_s=error.time if error else None)
            out.append(entry)
        return out


def rollout_batch(
    plant_model: TaskSpaceModel,
    estimated_model: TaskSpaceModel,
    controller: type[TaskSpaceController] | str,
    gains_list: Sequence,
    reference: Reference,
    disturbance: Disturbance | None,
    q0: np.ndarray,
    qd0: np.ndarray | None,
    settings: SimulationSettings | None,
    keep_series: bool = False,
    threads: int | None = None,
    **options: Any,
) -> list:
    """Closed-loop rollouts of one scenario for a batch of gain sets, in compiled code.

    Args:
        plant_model: the true arm (task frame and axes).
        estimated_model: the controller's model (same axes); its damping settings are used.
        controller: a controller class with a compiled law (or its registry name).
        gains_list: gain objects of its gains class (SlidingGains, FSMCGains, ...) or dicts.
        reference, disturbance, q0, qd0, settings, plant_effects: as for simulate().
        keep_series: return SimulationResults (full time series) instead of metrics.
        threads: worker threads (default: the cores available); the GIL is released.
        options: :class:`RolloutPlan`'s keyword options: ``torque_limit``, ``force_limit``,
            ``posture``, ``torque_rate_limit``, ``anti_windup`` (the controller options of
            TaskSpaceController), ``plant_effects`` (as for simulate()), ``settling_window``
            and ``convergence_tol`` (as for compute_metrics(), s and m).

    Returns:
        One entry per gain set, in order. Without ``keep_series``: a dict with the keys of
        ``Metrics.to_dict()`` plus ``ok`` (bool), ``error`` (message or None),
        ``error_type`` (exception class name or None) and ``error_time_s``; a run that
        simulate() would stop has ``ok`` False and NaN metrics. With ``keep_series``: a
        SimulationResult, or the SimulationError instance simulate() would have raised.

    For many batches of one scenario, make a :class:`RolloutPlan` once and call its
    :meth:`~RolloutPlan.run`: the sampling is then done once.
    """
    plan = RolloutPlan(plant_model, estimated_model, controller, reference, disturbance,
                       q0, qd0, settings, **options)
    return plan.run(gains_list, keep_series=keep_series, threads=threads)


def _result(rows: np.ndarray, layout: Layout, refs, dist, disturbance, reference, plant_model,
            name: str, gains, settings, plant_effects, wall, limits,
            torque_rate_limit) -> SimulationResult:
    n = plant_model.n_axes
    cols = {field: rows[:, layout[field]] for field in layout.slices}
    for field in ("sigma_min", "lambda_condition", "damping"):  # one number per tick
        cols[field] = cols[field][:, 0].copy()
    N = settings.n_steps
    t_axis = np.arange(N + 1) * settings.dt_s
    stages = 1 if settings.integrator == "semi-implicit-euler" else 3
    recorded = np.empty((N + 1, n))
    recorded[:N] = dist.reshape(N, settings.substeps * stages, n)[:, 0]  # T_dx(t_k)
    recorded[N] = disturbance(t_axis[N])
    return SimulationResult(
        t=t_axis, **cols, x_d=refs["x_d"], xdot_d=refs["xdot_d"], xddot_d=refs["xddot_d"],
        disturbance=recorded, controller=name, gains=gains.to_dict(), axes=plant_model.axes,
        settings=settings,
        reference=reference.describe(), disturbance_info=disturbance.describe(),
        plant_effects=plant_effects.to_dict() if plant_effects is not None else {},
        wall_time_s=wall, engine="compiled", joint_limits=limits,
        torque_rate_limit=torque_rate_limit)


def simulate_compiled(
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
) -> SimulationResult:
    """:func:`~taskspace_fsmc.simulation.simulate` in compiled code: same arguments, result, errors.

    ``progress`` is accepted for the same signature and ignored (a run takes milliseconds).
    Raises EngineUnavailableError when :func:`supports` is False for this set-up.
    """
    del progress
    reason = unsupported_reason(plant_model, controller, plant_effects)
    if reason is not None:
        if controller.model.n_axes != plant_model.n_axes:
            raise ShapeError(f"controller's task has {controller.model.n_axes} axes, the "
                             f"plant's {plant_model.n_axes}")
        raise EngineUnavailableError(f"simulate_compiled cannot run this set-up: {reason}")
    controller.reset()
    (entry,) = rollout_batch(
        plant_model, controller.model, type(controller), [controller.gains], reference,
        disturbance, q0, qd0, settings, keep_series=True, threads=1,
        torque_limit=controller.torque_limit, force_limit=controller.force_limit,
        posture=controller.posture, plant_effects=plant_effects,
        torque_rate_limit=controller.torque_rate_limit, anti_windup=controller.anti_windup)
    if isinstance(entry, SimulationError):
        raise entry
    return entry


# -- the per-tick controller (ControlLoop's compiled engine) ---------------------------------
def _tick_settings(dt: float, posture: PostureGains, anti_windup: bool) -> np.ndarray:
    """The settings vector of a tick: the entries the control law reads, the plant's zero."""
    return _as_settings({**dict.fromkeys(_kernel.SETTINGS, 0.0),
                         **_law_settings(dt, posture, anti_windup)})


def _set_builtin_reference(tick, reference: Reference) -> bool:
    """Hand a built-in reference to the tick, which then samples it itself (False: the
    reference is not one of them and the caller samples it every tick).

    The exact classes only (a subclass may change sample()): Circle, PointToPoint, and a
    PoseReference around one of them.
    """
    from taskspace_fsmc.references import Circle, PointToPoint, PoseReference

    position = reference.position_ref if type(reference) is PoseReference else reference
    if type(position) is Circle:
        tick.set_circle(position.center, position.radius, position.period, position.phase,
                        position.ramp, [int(i) for i in position.plane])
    elif type(position) is PointToPoint:
        tick.set_point_to_point(position.start, position.goal, position.duration, position.t0)
    else:
        return False
    if type(reference) is PoseReference:
        rot = reference.rows[reference.rows >= 3] - 3
        tick.set_pose([int(i) for i in reference.lin_index],
                      [float(v) for v in pinocchio.log3(reference.R)[rot]],
                      np.ascontiguousarray(reference.R, dtype=float).reshape(-1))
    return True


def control_tick(controller: TaskSpaceController, reference: Reference, *, dt: float,
                 max_gap_periods: float, torque_limit: np.ndarray | None,
                 torque_rate_limit: np.ndarray | None):
    """The compiled per-tick controller of a ControlLoop: ``(tick, samples_reference)``.

    ``tick.step(q, qd, t)`` is one tick of the loop (checks, reference, model terms, law,
    posture, limits) in one C++ call; the law is the rollout kernel's own. The gains, limits
    and posture are copied now. ``samples_reference`` is False when the reference is not a
    built-in one: then ``tick.set_sample(x, xdot, xddot, rotation)`` must precede each step.
    """
    from taskspace_fsmc.errors import ControlLoopInputError, NonFiniteResultError, TickTimingError

    reason = unsupported_reason(controller.model, controller)
    if reason is not None:
        raise EngineUnavailableError(f"the compiled tick cannot run this controller: {reason}")
    cls, model = type(controller), controller.model
    layouts = _layouts(model.nq, model.nv, model.n_axes)
    gains = _pack_gains(cls, [controller.gains], layouts["gain"], dt, model.n_axes)[0]
    limits = controller.limits
    table = joint_limit_table(limits, layouts["joint_limit"],
                              limits.zone(controller.posture.limit_zone))
    posture = controller.posture
    tick = _kernel.Tick(
        _problem(model, model), _law_code(cls), gains,
        _tick_settings(dt, posture, controller.anti_windup),
        _limit(controller.torque_limit, model.nv), _limit(controller.force_limit, model.n_axes),
        _limit(controller.torque_rate_limit, model.nv),
        np.empty(0) if posture.posture is None else np.asarray(posture.posture, dtype=float),
        table, _limit(torque_limit, model.nv), _limit(torque_rate_limit, model.nv),
        float(dt), float(max_gap_periods), ControlLoopInputError, TickTimingError,
        NonFiniteResultError)
    return tick, _set_builtin_reference(tick, reference)
