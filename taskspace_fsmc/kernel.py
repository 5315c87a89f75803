"""The compiled closed loop: whole rollouts in C++ (``taskspace_fsmc._kernel``), same answers.

The extension (cpp/kernel.cpp, built by the package's own build) runs the loop of
:func:`taskspace_fsmc.simulate.simulate` step for step: zero-order-hold control at ``dt``, the
plant by RK4 or semi-implicit Euler with ``substeps``, the disturbance applied as
u - J_true^T T_dx(t) at each stage time, friction, sensor noise and delay, and the four
controllers (smc, fsmc, bl-smc, ct-pd) with force and torque limits and the null-space posture
of redundant arms. Python does what is generic: the models are handed over with
``model.saveToString()``, the reference is sampled on the control grid and the disturbance
at the integrator's stage times (the very float times the Python path uses), the sensor noise
is drawn from the same seeded generator. The kernel then returns the metrics (running sums,
memory independent of the duration) or the full time series.

Two entry points:

* :func:`simulate_compiled` has the signature of :func:`~taskspace_fsmc.simulate.simulate`
  and returns a :class:`~taskspace_fsmc.simulate.SimulationResult` (raising the same errors);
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
    BoundaryLayerGains,
    BoundaryLayerSMC,
    ComputedTorquePD,
    FSMCGains,
    FuzzySlidingModeController,
    PDGains,
    PostureGains,
    SlidingGains,
    SlidingModeController,
    TaskSpaceController,
)
from taskspace_fsmc.disturbances import ConstantDisturbance, Disturbance, NoDisturbance
from taskspace_fsmc.errors import (
    InvalidParameterError,
    ShapeError,
    SimulationError,
    SingularConfigurationError,
)
from taskspace_fsmc.model import TaskSpaceModel
from taskspace_fsmc.references import Reference
from taskspace_fsmc.simulate import SimulationResult, SimulationSettings, _check_step
from taskspace_fsmc.uncertainty import PlantEffects

try:  # pinocchio first: it loads libpinocchio_default.so that the extension links to
    import pinocchio  # noqa: F401

    from taskspace_fsmc import _kernel  # type: ignore[attr-defined]

    IMPORT_ERROR: str | None = None
except ImportError as exc:  # not built, or built against another Pinocchio
    _kernel = None
    IMPORT_ERROR = f"{type(exc).__name__}: {exc}"

#: controller name -> (kernel code, controller class, gains class)
KINDS: dict[str, tuple[int, type, type]] = {
    "smc": (0, SlidingModeController, SlidingGains),
    "fsmc": (1, FuzzySlidingModeController, FSMCGains),
    "bl-smc": (2, BoundaryLayerSMC, BoundaryLayerGains),
    "ct-pd": (3, ComputedTorquePD, PDGains),
}
_KIND_OF_CLASS = {cls: name for name, (_, cls, _) in KINDS.items()}

# Layout of the settings vector (cpp/kernel.cpp, enum Setting).
_SETTINGS = ("dt", "substeps", "integrator", "n_steps", "min_sigma", "max_error", "max_qd",
             "settling", "conv_tol", "posture_kp", "posture_kd", "viscous", "coulomb",
             "coulomb_velocity", "delay")
_METRIC_KEYS = ("max_abs_error_m", "max_abs_error_after_settling_m", "mrse_m",
                "mrse_orientation_rad", "convergence_time_s", "rms_torque_Nm", "peak_torque_Nm",
                "chattering_index")
_STATUS = {0: None, 1: "not finite", 2: "joint velocity", 3: "error bound", 4: "singular"}


def available() -> bool:
    """True when the compiled extension is importable."""
    return _kernel is not None


def default_threads() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def unsupported_reason(plant_model: TaskSpaceModel, controller: TaskSpaceController | str,
                       plant_effects: PlantEffects | None = None) -> str | None:
    """Why the kernel cannot run this set-up (None: it can).

    ``controller`` is a controller instance or a kind name (smc, fsmc, bl-smc, ct-pd).
    Every reference, disturbance and plant effect is supported; controllers must be exactly
    one of the four classes (a subclass may change the law the kernel compiles).
    """
    if _kernel is None:
        return f"the compiled kernel is not built ({IMPORT_ERROR})"
    if isinstance(controller, str):
        if controller not in KINDS:
            return f"controller {controller!r} is not one of {', '.join(KINDS)}"
        return None
    if type(controller) not in _KIND_OF_CLASS:
        return (f"controller class {type(controller).__name__} is not one of the compiled "
                f"{', '.join(c.__name__ for c in _KIND_OF_CLASS)}")
    model = controller.model
    if (model.nq, model.nv) != (plant_model.nq, plant_model.nv):
        return "the controller's model and the plant differ in their joints"
    if tuple(model.axes) != tuple(plant_model.axes):
        return "the controller's task axes differ from the plant's"
    del plant_effects  # friction, noise and delay are all compiled
    return None


def supports(plant_model: TaskSpaceModel, controller: TaskSpaceController | str,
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


def _gains_object(kind: str, gains):
    cls = KINDS[kind][2]
    if isinstance(gains, dict):
        return cls.from_dict(gains)
    if not isinstance(gains, cls):
        raise InvalidParameterError(
            f"controller {kind!r} takes {cls.__name__}, got {type(gains).__name__}")
    return gains


def _pack_gains(kind: str, gains_list: Sequence, n: int) -> np.ndarray:
    """(B, 2n + n^2 + 3): lam|kp, K|kd, A (row-major), gamma1, gamma2, phi."""
    out = np.zeros((len(gains_list), 2 * n + n * n + 3))
    for b, g in enumerate(gains_list):
        if g.n_axes != n:
            raise ShapeError(f"gain set {b} has {g.n_axes} axes but the task has {n}")
        if kind == "ct-pd":
            out[b, :n], out[b, n:2 * n] = g.kp, g.kd
            continue
        out[b, :n], out[b, n:2 * n] = g.lam, g.K
        out[b, 2 * n:2 * n + n * n] = np.asarray(g.A, dtype=float).reshape(-1)
        out[b, -3:] = (getattr(g, "gamma1", 0.0), getattr(g, "gamma2", 0.0),
                       getattr(g, "phi", 0.0))
    return out


def _stage_times(settings: SimulationSettings) -> np.ndarray:
    """(N, substeps, stages) float times at which Plant.step evaluates the disturbance."""
    N, h = settings.n_steps, settings.dt / settings.substeps
    t_axis = np.arange(N + 1) * settings.dt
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
    out = np.empty((len(times), n_axes))
    for i, t in enumerate(times.tolist()):
        out[i] = disturbance(t)
    return out


def _check_dim(value: np.ndarray, n_axes: int) -> None:
    if value.shape != (n_axes,):
        raise ShapeError(f"disturbance gives shape {value.shape}, the task has {n_axes} axes")


def sample_reference(reference: Reference, settings: SimulationSettings,
                     has_orientation: bool) -> dict[str, np.ndarray]:
    """x_d, xdot_d, xddot_d (and R_d, row-major) at the control ticks."""
    N = settings.n_steps
    t_axis = np.arange(N + 1) * settings.dt
    n = reference.dim
    out = {k: np.empty((N + 1, n)) for k in ("x_d", "xdot_d", "xddot_d")}
    rot = np.empty((N + 1 if has_orientation else 0, 9))
    if not has_orientation:  # one vectorised call (Reference.sample_grid)
        x, v, a = reference.sample_grid(t_axis)
        if x.shape != (N + 1, n):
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


def _settings_vector(settings: SimulationSettings, posture: PostureGains,
                     plant_effects: PlantEffects | None, settling_window: float,
                     convergence_tol: float) -> np.ndarray:
    e = plant_effects or PlantEffects()
    friction = e.has_friction
    values = {
        "dt": settings.dt, "substeps": settings.substeps,
        "integrator": 0 if settings.integrator == "rk4" else 1, "n_steps": settings.n_steps,
        "min_sigma": settings.min_singular_value or 0.0, "max_error": settings.max_error,
        "max_qd": settings.max_joint_velocity, "settling": settling_window,
        "conv_tol": convergence_tol, "posture_kp": posture.kp, "posture_kd": posture.kd,
        "viscous": e.viscous if friction else 0.0, "coulomb": e.coulomb if friction else 0.0,
        "coulomb_velocity": e.coulomb_velocity, "delay": e.delay_steps,
    }
    vec = np.array([float(values[k]) for k in _SETTINGS])
    assert len(vec) == _kernel.SETTINGS  # layout agreed with cpp/kernel.cpp
    return vec


def _limit(value, n: int) -> np.ndarray:
    if value is None:
        return np.empty(0)
    return np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=float), (n,)))


# -- outputs ---------------------------------------------------------------------------------
def _metrics_dict(row: np.ndarray, n: int, nv: int, axes: tuple[str, ...], N: int, dt: float,
                  settling_window: float, convergence_tol: float) -> dict[str, Any]:
    t_axis = np.arange(N + 1) * dt
    mx, after = row[:n], row[n:2 * n]
    s_lin, s_rot = row[2 * n], row[2 * n + 1]
    last = row[2 * n + 2:3 * n + 2]
    u2 = row[3 * n + 2:3 * n + 2 + nv]
    peak = row[3 * n + 2 + nv:3 * n + 2 + 2 * nv]
    chat = row[3 * n + 2 + 2 * nv:3 * n + 2 + 3 * nv]
    has_lin = any(not a.startswith("r") for a in axes)
    has_rot = any(a.startswith("r") for a in axes)
    conv: list[float | None] = []
    for value in last:
        k = int(value)
        conv.append(float(t_axis[0]) if k < 0 else (None if k == N else float(t_axis[k + 1])))
    return {
        "max_abs_error_m": mx.tolist(),
        "max_abs_error_after_settling_m": after.tolist(),
        "mrse_m": float(s_lin / (N + 1)) if has_lin else 0.0,
        "mrse_orientation_rad": float(s_rot / (N + 1)) if has_rot else None,
        "convergence_time_s": conv,
        "rms_torque_Nm": np.sqrt(u2 / (N + 1)).tolist(),
        "peak_torque_Nm": peak.tolist(),
        "chattering_index": (np.sqrt(chat / (N - 1)) if N + 1 >= 3 else np.zeros(nv)).tolist(),
        "settling_window_s": float(settling_window),
        "convergence_tol_m": float(convergence_tol),
        "stability": None,
    }


def _failure(code: int, k: int, snap: np.ndarray, nq: int, nv: int, n: int,
             settings: SimulationSettings) -> SimulationError:
    """The exception simulate() raises at this failure, with its message."""
    t = float(np.arange(settings.n_steps + 1)[k] * settings.dt)
    sigma, q = snap[0], snap[1:1 + nq]
    qd, u, e = snap[1 + nq:1 + nq + nv], snap[1 + nq + nv:1 + nq + 2 * nv], snap[1 + nq + 2 * nv:]
    if code == 4:
        return SingularConfigurationError(
            f"singular configuration at t = {t:.4f} s: sigma_min(J) = {sigma:.3g} < "
            f"{settings.min_singular_value:g} at q = {np.round(q, 4).tolist()}; keep the "
            "trajectory away from the singularity (e.g. |sin q2| >= 0.2 for the planar arm)",
            time=t)
    try:  # the bounds of _check_step: let it word the error, as simulate() does
        _check_step(t, q, qd, u, e, settings)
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
        controller_kind: str,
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
    ):
        if _kernel is None:
            raise RuntimeError(f"the compiled kernel is not available: {IMPORT_ERROR}")
        if controller_kind not in KINDS:
            raise InvalidParameterError(
                f"controller {controller_kind!r} is not known; choose one of {', '.join(KINDS)}")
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
        self.plant_model, self.kind, self.settings = plant_model, controller_kind, settings
        self.reference, self.plant_effects = reference, plant_effects
        self.disturbance = disturbance or NoDisturbance(n)
        self.settling_window, self.convergence_tol = float(settling_window), convergence_tol
        self.q0, self.qd0 = q, qd
        self.refs = sample_reference(reference, settings, plant_model.has_orientation)
        self.dist = sample_disturbance(self.disturbance, settings, n)
        self.noise = sample_noise(plant_effects, settings)
        self.problem = _problem(plant_model, estimated_model)
        self.settings_vector = _settings_vector(settings, posture, plant_effects,
                                                settling_window, convergence_tol)
        self.torque_limit, self.force_limit = _limit(torque_limit, nv), _limit(force_limit, n)
        self.posture = (np.empty(0) if posture.posture is None
                        else np.asarray(posture.posture, dtype=float))

    def run(self, gains_list: Sequence, keep_series: bool = False,
            threads: int | None = None) -> list:
        """Roll out every gain set; entries as documented in :func:`rollout_batch`."""
        settings, plant_model = self.settings, self.plant_model
        if not keep_series and not (0 <= self.settling_window < settings.n_steps * settings.dt):
            raise InvalidParameterError(
                f"settling_window must be in [0, {settings.n_steps * settings.dt}) s (the "
                f"run's length), got {self.settling_window}")
        gains_objs = [_gains_object(self.kind, g) for g in gains_list]
        if not gains_objs:
            return []
        n, nq, nv = plant_model.n_axes, plant_model.nq, plant_model.nv
        start = time.perf_counter()
        B, N = len(gains_objs), settings.n_steps
        W = nq + nv + 6 * n + 2 * nv + 3
        series = np.empty((B, N + 1, W) if keep_series else (0, 1, W))
        metrics = np.empty((B, 3 * n + 2 + 3 * nv))
        status = np.zeros((B, 2), dtype=np.int64)
        snapshot = np.zeros((B, 1 + nq + 2 * nv + n))
        refs = self.refs
        self.problem.run(
            KINDS[self.kind][0], _pack_gains(self.kind, gains_objs, n), self.settings_vector,
            self.q0, self.qd0, refs["x_d"], refs["xdot_d"], refs["xddot_d"], refs["rotation"],
            self.dist, self.torque_limit, self.force_limit, self.posture, self.noise, series,
            metrics, status, snapshot,
            int(threads) if threads is not None else default_threads())
        wall = (time.perf_counter() - start) / B
        out: list = []
        for b, g in enumerate(gains_objs):
            code, k = int(status[b, 0]), int(status[b, 1])
            error = _failure(code, k, snapshot[b], nq, nv, n, settings) if code else None
            if keep_series:
                out.append(error if error is not None else _result(
                    series[b], refs, self.dist, self.disturbance, self.reference, plant_model,
                    self.kind, g, settings, self.plant_effects, wall))
                continue
            entry = _metrics_dict(metrics[b], n, nv, plant_model.axes, N, settings.dt,
                                  self.settling_window, self.convergence_tol)
            if error is not None:  # a stopped run has no metrics
                for key in _METRIC_KEYS:
                    value = entry[key]
                    entry[key] = ([np.nan] * len(value) if isinstance(value, list)
                                  else (None if value is None else np.nan))
            entry.update(ok=error is None, error=str(error) if error else None,
                         error_type=type(error).__name__ if error else None,
                         error_time_s=error.time if error else None)
            out.append(entry)
        return out


def rollout_batch(
    plant_model: TaskSpaceModel,
    estimated_model: TaskSpaceModel,
    controller_kind: str,
    gains_list: Sequence,
    reference: Reference,
    disturbance: Disturbance | None,
    q0: np.ndarray,
    qd0: np.ndarray | None,
    settings: SimulationSettings | None,
    keep_series: bool = False,
    threads: int | None = None,
    *,
    torque_limit=None,
    force_limit=None,
    posture: PostureGains | None = None,
    plant_effects: PlantEffects | None = None,
    settling_window: float = 1.0,
    convergence_tol: float = 1e-3,
) -> list:
    """Closed-loop rollouts of one scenario for a batch of gain sets, in compiled code.

    Args:
        plant_model: the true arm (task frame and axes).
        estimated_model: the controller's model (same axes); its damping settings are used.
        controller_kind: smc, fsmc, bl-smc or ct-pd.
        gains_list: gain objects of that kind (SlidingGains, FSMCGains, ...) or dicts.
        reference, disturbance, q0, qd0, settings, plant_effects: as for simulate().
        keep_series: return SimulationResults (full time series) instead of metrics.
        threads: worker threads (default: the cores available); the GIL is released.
        torque_limit, force_limit, posture: the controller options of TaskSpaceController.
        settling_window, convergence_tol: as for compute_metrics() (s, m).

    Returns:
        One entry per gain set, in order. Without ``keep_series``: a dict with the keys of
        ``Metrics.to_dict()`` plus ``ok`` (bool), ``error`` (message or None),
        ``error_type`` (exception class name or None) and ``error_time_s``; a run that
        simulate() would stop has ``ok`` False and NaN metrics. With ``keep_series``: a
        SimulationResult, or the SimulationError instance simulate() would have raised.

    For many batches of one scenario, make a :class:`RolloutPlan` once and call its
    :meth:`~RolloutPlan.run`: the sampling is then done once.
    """
    plan = RolloutPlan(plant_model, estimated_model, controller_kind, reference, disturbance,
                       q0, qd0, settings, torque_limit=torque_limit, force_limit=force_limit,
                       posture=posture, plant_effects=plant_effects,
                       settling_window=settling_window, convergence_tol=convergence_tol)
    return plan.run(gains_list, keep_series=keep_series, threads=threads)


def _result(rows: np.ndarray, refs, dist, disturbance, reference, plant_model, kind, gains,
            settings, plant_effects, wall) -> SimulationResult:
    n, nq, nv = plant_model.n_axes, plant_model.nq, plant_model.nv
    cols: dict[str, np.ndarray] = {}
    at = 0
    for name, width in (("q", nq), ("qd", nv), ("x", n), ("xdot", n), ("e", n), ("s", n),
                        ("F", n), ("F_hat", n), ("u", nv), ("tau_null", nv)):
        cols[name] = rows[:, at:at + width]
        at += width
    N = settings.n_steps
    t_axis = np.arange(N + 1) * settings.dt
    stages = 1 if settings.integrator == "semi-implicit-euler" else 3
    recorded = np.empty((N + 1, n))
    recorded[:N] = dist.reshape(N, settings.substeps * stages, n)[:, 0]  # T_dx(t_k)
    recorded[N] = disturbance(t_axis[N])
    return SimulationResult(
        t=t_axis, **cols, x_d=refs["x_d"], xdot_d=refs["xdot_d"], xddot_d=refs["xddot_d"],
        disturbance=recorded, sigma_min=rows[:, at].copy(),
        lambda_condition=rows[:, at + 1].copy(), damping=rows[:, at + 2].copy(),
        controller=kind, gains=gains.to_dict(), axes=plant_model.axes, settings=settings,
        reference=reference.describe(), disturbance_info=disturbance.describe(),
        plant_effects=plant_effects.to_dict() if plant_effects is not None else {},
        wall_time_s=wall, engine="compiled")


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
    """:func:`~taskspace_fsmc.simulate.simulate` in compiled code: same arguments, result, errors.

    ``progress`` is accepted for the same signature and ignored (a run takes milliseconds).
    Raises RuntimeError when :func:`supports` is False for this set-up.
    """
    del progress
    reason = unsupported_reason(plant_model, controller, plant_effects)
    if reason is not None:
        if controller.model.n_axes != plant_model.n_axes:
            raise ShapeError(f"controller's task has {controller.model.n_axes} axes, the "
                             f"plant's {plant_model.n_axes}")
        raise RuntimeError(f"simulate_compiled cannot run this set-up: {reason}")
    controller.reset()
    kind = _KIND_OF_CLASS[type(controller)]
    (entry,) = rollout_batch(
        plant_model, controller.model, kind, [controller.gains], reference, disturbance, q0,
        qd0, settings, keep_series=True, threads=1, torque_limit=controller.torque_limit,
        force_limit=controller.force_limit, posture=controller.posture,
        plant_effects=plant_effects)
    if isinstance(entry, SimulationError):
        raise entry
    return entry
