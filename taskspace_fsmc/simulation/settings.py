"""What a run is: its settings, its result, and the checks both engines stop on.

Both engines (the Python loop of :mod:`.python_loop` and the compiled kernel of
:mod:`.compiled`) read :class:`SimulationSettings`, return a :class:`SimulationResult` and word
their stops with :func:`check_step` and :func:`singular_error`, so the two say the same thing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from taskspace_fsmc.errors import (
    InvalidParameterError,
    SimulationDivergedError,
    SingularConfigurationError,
)
from taskspace_fsmc.limits import JointLimits
from taskspace_fsmc.validation import all_finite, choice, flag, integer, positive

INTEGRATORS = ("rk4", "semi-implicit-euler")
ENGINES = ("auto", "python", "compiled")


@dataclass(frozen=True)
class SimulationSettings:
    """How a run is integrated and when it is stopped.

    Attributes:
        duration_s: simulated time (s), > 0.
        dt_s: control period (s), > 0; the controller runs at 1/dt_s Hz (default 1 kHz).
        substeps: plant integration steps per control period (>= 1).
        integrator: "rk4" (classic fourth order) or "semi-implicit-euler".
        min_singular_value: stop when sigma_min of the true task Jacobian drops below this
            (m/rad): the arm is at a singularity. None: never stop for it, and let the
            damped inversion of the task inertia carry the run through.
        max_error: stop when |e| on any axis exceeds this (m): the loop has diverged.
        max_joint_velocity: stop when any |qd| exceeds this (rad/s).
        check_reference: before the run, check that the reference stays within the arm's
            reach and (tasks with as many axes as joints) that following it keeps
            sigma_min(J) >= min_singular_value and every joint within its position limits
            (taskspace_fsmc.workspace); False skips these checks.
        ideal_plant: False (default): the plant enforces the URDF's limits (taskspace_fsmc.
            limits): the effort limit saturates the torque that reaches the joints, the
            position limits are rigid stops, velocity limits are reported. True: none of
            them, for studies of the control law alone (the metrics still measure the run
            against the limits).
    """

    duration_s: float = 10.0
    dt_s: float = 1e-3
    substeps: int = 1
    integrator: str = "rk4"
    min_singular_value: float | None = 1e-2
    max_error: float = 2.0
    max_joint_velocity: float = 100.0
    check_reference: bool = True
    ideal_plant: bool = False

    def __post_init__(self):
        flag("check_reference", self.check_reference)
        flag("ideal_plant", self.ideal_plant)
        for name in ("duration_s", "dt_s", "max_error", "max_joint_velocity"):
            positive(name, getattr(self, name))
        if self.min_singular_value is not None:
            positive("min_singular_value", self.min_singular_value)
        if self.dt_s > self.duration_s:
            raise InvalidParameterError(
                f"dt_s ({self.dt_s} s) must not exceed duration_s ({self.duration_s} s)")
        integer("substeps", self.substeps, 1)
        choice("integrator", self.integrator, INTEGRATORS)

    @property
    def n_steps(self) -> int:
        return int(round(self.duration_s / self.dt_s))


@dataclass(frozen=True)
class SimulationResult:
    """Time series of one run, sampled at the control ticks (row k at t = k dt).

    Units (position rows / orientation rows): t (s), q (rad), qd (rad/s), x, x_d, e (m / rad),
    xdot, xdot_d, s (m/s / rad/s), xddot_d (m/s^2 / rad/s^2), F, F_hat, disturbance (N / N m),
    u (the controller's command), tau (the torque that reached the joints: u after the
    plant's actuator saturation, equal to u with an ideal plant), tau_null (N m; N for
    prismatic joints). windup_offset: the error offset z of the saturation-aware switching
    (m / rad; zero while the command is never clipped, see controllers.base). Singularity
    log per tick: sigma_min (sigma_min of the true J, m/rad), lambda_condition (condition
    number of the controller's J M^-1 J^T), damping (mu^2 of the controller's damped inversion, 0
    where the exact inverse was used). x of orientation rows is the rotation vector log3(R), for
    plots; the controller's error uses log3(R R_d^T).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    x_d: np.ndarray
    xdot_d: np.ndarray
    xddot_d: np.ndarray
    e: np.ndarray
    s: np.ndarray
    F: np.ndarray
    F_hat: np.ndarray
    u: np.ndarray
    disturbance: np.ndarray
    sigma_min: np.ndarray
    lambda_condition: np.ndarray
    damping: np.ndarray
    tau_null: np.ndarray
    tau: np.ndarray
    windup_offset: np.ndarray
    controller: str
    gains: dict
    axes: tuple[str, ...]
    settings: SimulationSettings
    reference: dict = field(default_factory=dict)
    disturbance_info: dict = field(default_factory=dict)
    plant_effects: dict = field(default_factory=dict)
    wall_time_s: float = 0.0
    #: "python" (simulation.python_loop) or "compiled" (simulation.compiled)
    engine: str = "python"
    #: the plant's limits (taskspace_fsmc.limits), enforced unless settings.ideal_plant
    joint_limits: JointLimits | None = None
    #: the controller's torque-rate limit per joint (N m/s), or None
    torque_rate_limit: np.ndarray | None = None

    @property
    def damped_steps(self) -> int:
        """How many control ticks used the damped inversion."""
        return int(np.count_nonzero(self.damping > 0))




def singular_error(t: float, sigma: float, q: np.ndarray,
                   settings: SimulationSettings) -> SingularConfigurationError:
    """The stop at a singular configuration, worded once for both engines."""
    return SingularConfigurationError(
        f"singular configuration at t = {t:.4f} s: sigma_min(J) = {sigma:.3g} < "
        f"{settings.min_singular_value:g} at q = {np.round(q, 4).tolist()}; keep the "
        "trajectory away from configurations where the task Jacobian loses rank, or pass "
        "min_singular_value=None to let the damped inversion carry the run through",
        time=t)


def check_start_within_limits(limits: JointLimits, q0: np.ndarray) -> None:
    """Refuse a start beyond a position limit when the plant enforces the limits."""
    bad = limits.first_violation(np.asarray(q0, dtype=float))
    if bad is None:
        return
    v, side, limit = bad
    value = limits.positions(np.asarray(q0, dtype=float))[v]
    raise InvalidParameterError(
        f"the start q0 puts joint {limits.names[v]!r} (joint {v + 1}) at {value:.6g}, beyond "
        f"its {side} position limit {limit:.6g} (URDF); start within the limits "
        f"[{limits.lower[v]:.6g}, {limits.upper[v]:.6g}] or pass "
        "SimulationSettings(ideal_plant=True) (command line: --ideal-plant) for a plant "
        "without limits")


def check_step(t, q, qd, u, e, settings: SimulationSettings) -> None:
    if not all_finite(q, qd, u, e):
        for name, value in (("q", q), ("qd", qd), ("torque u", u), ("error e", e)):
            if not np.all(np.isfinite(value)):
                raise SimulationDivergedError(
                    f"simulation diverged at t = {t:.4f} s: {name} is not finite ({value})",
                    time=t)
    # on Python floats: for a step's few numbers, cheaper than np.abs(...).max()
    fastest = max(map(abs, qd.tolist()), default=0.0)
    worst = max(map(abs, e.tolist()), default=0.0)
    if fastest > settings.max_joint_velocity:
        raise SimulationDivergedError(
            f"simulation diverged at t = {t:.4f} s: |qd| = {fastest:.3g} rad/s "
            f"exceeds max_joint_velocity = {settings.max_joint_velocity:g}", time=t)
    if worst > settings.max_error:
        raise SimulationDivergedError(
            f"simulation diverged at t = {t:.4f} s: tracking error {worst:.3g} m "
            f"exceeds max_error = {settings.max_error:g} m", time=t)


