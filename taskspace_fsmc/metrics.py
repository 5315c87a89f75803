"""Metrics of a closed-loop run: the paper's MRSE and the figures engineers expect."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from taskspace_fsmc.errors import InvalidParameterError

if TYPE_CHECKING:  # the compiled path builds Metrics too: no run-time import of simulation
    from taskspace_fsmc.limits import JointLimits
    from taskspace_fsmc.simulation import SimulationResult

#: relative slack on the torque-rate check: a command on the rate limit differs from the
#: previous one by step * (1 +- eps), in floating point
_RATE_SLACK = 1e-9


@dataclass(frozen=True)
class LimitMetrics:
    """How a run went against the arm's limits (taskspace_fsmc.limits); per-joint lists.

    Measured on the plant's joints and on the torque that reached them, whether the plant
    enforced the limits or not (``enforced``). None marks a joint without that limit.
    Positions in rad (m for prismatic joints), velocities in rad/s (m/s).

    Attributes:
        enforced: the plant enforced the limits (SimulationSettings.ideal_plant False).
        joint_names: one per joint (velocity index).
        position_units: the unit of each joint's positions and margins: "rad", or "m" for a
            prismatic joint.
        position_lower, position_upper: the URDF's position limits.
        min_margin_lower, min_margin_upper: the smallest q - lower and upper - q over the
            run; 0 on a stop, negative beyond it (only an ideal plant goes beyond).
        min_margin: the smaller of the two.
        time_at_position_limit_s: time spent on (or beyond) a position limit.
        effort_limit_Nm: the URDF's effort limits (N m; N for prismatic joints).
        peak_applied_torque_Nm: max |tau| of the torque that reached the joint.
        peak_torque_over_limit: peak_applied_torque_Nm / effort_limit_Nm.
        effort_limit_fraction: fraction of the control ticks with |tau| at (or beyond) the
            effort limit, 0..1.
        velocity_limit, peak_velocity: the URDF's velocity limit and max |qd| (reported).
        torque_rate_limit_Nm_s: the controller's torque-rate limit, or None.
        peak_torque_rate_Nm_s: max |tau_k - tau_(k-1)| / dt.
        within_limits: no joint reached a position limit, no tick at an effort limit, no
            velocity above its limit, no torque rate above the rate limit.
        violations: one line per limit that was not kept.
    """

    enforced: bool
    joint_names: list[str]
    position_units: list[str]
    position_lower: list[float | None]
    position_upper: list[float | None]
    min_margin_lower: list[float | None]
    min_margin_upper: list[float | None]
    min_margin: list[float | None]
    time_at_position_limit_s: list[float]
    effort_limit_Nm: list[float | None]
    peak_applied_torque_Nm: list[float]
    peak_torque_over_limit: list[float | None]
    effort_limit_fraction: list[float]
    velocity_limit: list[float | None]
    peak_velocity: list[float]
    torque_rate_limit_Nm_s: list[float] | None
    peak_torque_rate_Nm_s: list[float]
    within_limits: bool
    violations: list[str]


def _opt(values) -> list[float | None]:
    return [float(v) if np.isfinite(v) else None for v in values]


def limit_metrics(limits: JointLimits, enforced: bool, torque_rate_limit, N: int, dt: float, *,
                  margin_lower, margin_upper, ticks_at_position_limit, ticks_at_effort_limit,
                  peak_torque, peak_torque_step, peak_velocity) -> LimitMetrics:
    """LimitMetrics from per-joint reductions of a run of N + 1 ticks (both engines).

    margin_* are the min over ticks of q - lower and upper - q (any value for joints
    without a position limit), ticks_* counts of ticks, peak_torque_step max |tau_k -
    tau_(k-1)|.
    """
    has = limits.has_position_limit
    lo = np.where(has, np.asarray(margin_lower, dtype=float), np.nan)
    hi = np.where(has, np.asarray(margin_upper, dtype=float), np.nan)
    both = np.where(has, np.minimum(lo, hi), np.nan)
    time_stop = np.asarray(ticks_at_position_limit, dtype=float) * dt
    fraction = np.asarray(ticks_at_effort_limit, dtype=float) / (N + 1)
    peak_tau = np.asarray(peak_torque, dtype=float)
    rate = np.asarray(peak_torque_step, dtype=float) / dt
    peak_qd = np.asarray(peak_velocity, dtype=float)
    rate_limit = (None if torque_rate_limit is None
                  else np.broadcast_to(np.asarray(torque_rate_limit, dtype=float),
                                       (limits.nv,)))
    units = list(limits.position_units) or ["rad"] * limits.nv
    violations: list[str] = []
    for v, name in enumerate(limits.names):
        if has[v] and (time_stop[v] > 0 or both[v] <= 0):
            side = "lower" if lo[v] <= hi[v] else "upper"
            violations.append(
                f"joint {name}: on its {side} position limit for {time_stop[v]:.4g} s "
                f"(smallest margin {both[v]:.4g} {units[v]})")
        if fraction[v] > 0:
            violations.append(f"joint {name}: at its effort limit {limits.effort[v]:.4g} on "
                              f"{100 * fraction[v]:.3g} % of the ticks")
        if peak_qd[v] > limits.velocity[v]:
            violations.append(f"joint {name}: peak velocity {peak_qd[v]:.4g} above its limit "
                              f"{limits.velocity[v]:.4g}")
        if rate_limit is not None and rate[v] > rate_limit[v] * (1 + _RATE_SLACK):
            violations.append(f"joint {name}: peak torque rate {rate[v]:.4g} N m/s above the "
                              f"limit {rate_limit[v]:.4g} N m/s")
    with np.errstate(divide="ignore", invalid="ignore"):
        over = peak_tau / limits.effort
    return LimitMetrics(
        enforced=bool(enforced), joint_names=list(limits.names), position_units=units,
        position_lower=_opt(limits.lower), position_upper=_opt(limits.upper),
        min_margin_lower=_opt(lo), min_margin_upper=_opt(hi), min_margin=_opt(both),
        time_at_position_limit_s=time_stop.tolist(), effort_limit_Nm=_opt(limits.effort),
        peak_applied_torque_Nm=peak_tau.tolist(),
        peak_torque_over_limit=[float(r) if np.isfinite(e) else None
                                for r, e in zip(over, limits.effort, strict=True)],
        effort_limit_fraction=fraction.tolist(), velocity_limit=_opt(limits.velocity),
        peak_velocity=peak_qd.tolist(),
        torque_rate_limit_Nm_s=None if rate_limit is None else rate_limit.tolist(),
        peak_torque_rate_Nm_s=rate.tolist(), within_limits=not violations,
        violations=violations)


def result_limit_metrics(result: SimulationResult) -> LimitMetrics | None:
    """:func:`limit_metrics` of a run's time series (None without joint limits)."""
    limits = result.joint_limits
    if limits is None:
        return None
    x = limits.positions(result.q)
    has = limits.has_position_limit
    with np.errstate(invalid="ignore"):
        at_stop = ((x <= limits.lower) | (x >= limits.upper)) & has
    tau = result.tau
    step = (np.max(np.abs(np.diff(tau, axis=0)), axis=0) if len(tau) >= 2
            else np.zeros(tau.shape[1]))
    return limit_metrics(
        limits, not result.settings.ideal_plant, result.torque_rate_limit, len(result.t) - 1,
        result.settings.dt_s,
        margin_lower=np.min(x - limits.lower, axis=0),
        margin_upper=np.min(limits.upper - x, axis=0),
        ticks_at_position_limit=np.count_nonzero(at_stop, axis=0),
        ticks_at_effort_limit=np.count_nonzero(np.abs(tau) >= limits.effort, axis=0),
        peak_torque=np.abs(tau).max(axis=0), peak_torque_step=step,
        peak_velocity=np.abs(result.qd).max(axis=0))


@dataclass(frozen=True)
class Metrics:
    """What a run measured; every key carries its unit (or is listed in :data:`UNITS`).

    Per-axis lists follow their axes: ``*_m`` lists the position axes (``position_axes``, in
    task order), ``*_rad`` the orientation axes (``orientation_axes``); per-joint lists the
    joints.

    Attributes:
        axes, position_axes, orientation_axes: the task axes, and the two groups of them.
        max_abs_error_m, max_abs_error_rad: max |e_i| over the whole run.
        max_abs_error_after_settling_m, max_abs_error_after_settling_rad: max |e_i| for
            t >= settling_window_s.
        mrse_m: eq (53), the mean over samples of the Euclidean norm of the position error
            |e(t_k)|; None for a task without position axes.
        mrse_orientation_rad: the same for the orientation rows; None without them.
        convergence_time_s: per task axis, the first time after which |e_i| stays within the
            tolerance (convergence_tol_m on position axes, convergence_tol_rad on orientation
            axes); None when the error is above it at the end.
        rms_torque_Nm, peak_torque_Nm: per joint.
        chattering_index: per joint (N m), the RMS of the torque's second difference at the
            control rate, sqrt(mean((u[k+1] - 2 u[k] + u[k-1])^2)). A smooth torque gives about
            |u''| dt^2 (1e-3 N m or less at 1 kHz); sgn switching gives about 2 K |J|.
        settling_window_s, convergence_tol_m, convergence_tol_rad: the settings used.
        limits: the run against the arm's limits (:class:`LimitMetrics`), or None.
        stability: margins of eqs 32-33 (see stability.stability_margins), or None.
    """

    axes: list[str]
    max_abs_error_m: list[float]
    max_abs_error_rad: list[float]
    max_abs_error_after_settling_m: list[float]
    max_abs_error_after_settling_rad: list[float]
    mrse_m: float | None
    mrse_orientation_rad: float | None
    convergence_time_s: list[float | None]
    rms_torque_Nm: list[float]
    peak_torque_Nm: list[float]
    chattering_index: list[float]
    settling_window_s: float
    convergence_tol_m: float
    convergence_tol_rad: float
    limits: LimitMetrics | None = None
    stability: dict | None = None

    @property
    def position_axes(self) -> list[str]:
        return [a for a in self.axes if not is_orientation(a)]

    @property
    def orientation_axes(self) -> list[str]:
        return [a for a in self.axes if is_orientation(a)]

    def to_dict(self) -> dict:
        return {**asdict(self), "position_axes": self.position_axes,
                "orientation_axes": self.orientation_axes, "units": dict(UNITS)}


#: units of the keys whose name does not end in one
UNITS = {
    "chattering_index": "N m (per joint)",
    "axes": "task axes: x, y, z position (m); rx, ry, rz orientation (rad)",
    "stability": "N for Delta f and K on position axes (N m on orientation axes); "
                 "N s/m for A and dD_x/dt",
    "limits": "per joint: position limits and margins in rad (m for prismatic joints), "
              "velocities in rad/s (m/s), effort_limit_fraction and peak_torque_over_limit "
              "dimensionless; the rest carry their unit",
}


def is_orientation(axis: str) -> bool:
    """True for the orientation axes rx, ry, rz."""
    return axis.startswith("r")


def by_unit(values, axes) -> tuple[list, list]:
    """Per-axis ``values`` split into (position axes, orientation axes), each in task order."""
    values = list(values)
    return ([v for v, a in zip(values, axes, strict=True) if not is_orientation(a)],
            [v for v, a in zip(values, axes, strict=True) if is_orientation(a)])


def chattering_index(u: np.ndarray) -> np.ndarray:
    """RMS of the second difference of each column of u (same units as u)."""
    if len(u) < 3:
        return np.zeros(u.shape[1])
    d2 = u[2:] - 2 * u[1:-1] + u[:-2]
    return np.sqrt(np.mean(d2**2, axis=0))


def mrse(e: np.ndarray) -> float:
    """Eq (53): (1/N) sum_k |e(t_k)|, the Euclidean norm averaged over the samples."""
    return float(np.linalg.norm(e, axis=1).mean())


def convergence_times(t: np.ndarray, e: np.ndarray, tol: float) -> list[float | None]:
    """Per axis: the first time from which |e_i| <= tol to the end; None if never."""
    out: list[float | None] = []
    for col in np.abs(e).T:
        above = np.nonzero(col > tol)[0]
        if len(above) == 0:
            out.append(float(t[0]))
        elif above[-1] == len(col) - 1:
            out.append(None)
        else:
            out.append(float(t[above[-1] + 1]))
    return out


def compute_metrics(
    result: SimulationResult,
    *,
    settling_window: float = 1.0,
    convergence_tol: float = 1e-3,
    stability: dict | None = None,
) -> Metrics:
    """Metrics of ``result``; ``settling_window`` (s) and ``convergence_tol`` (m on position
    axes, rad on orientation axes) as documented."""
    if not (0 <= settling_window < result.t[-1]):
        raise InvalidParameterError(
            f"settling_window must be in [0, {result.t[-1]}) s (the run's length), "
            f"got {settling_window}")
    if not convergence_tol > 0:
        raise InvalidParameterError(f"convergence_tol must be > 0 m, got {convergence_tol}")
    after = result.t >= settling_window
    abs_e = np.abs(result.e)
    axes = list(result.axes)
    rot = [i for i, a in enumerate(axes) if is_orientation(a)]
    lin = [i for i, a in enumerate(axes) if not is_orientation(a)]
    max_m, max_rad = by_unit(abs_e.max(axis=0).tolist(), axes)
    after_m, after_rad = by_unit(abs_e[after].max(axis=0).tolist(), axes)
    return Metrics(
        axes=axes,
        max_abs_error_m=max_m, max_abs_error_rad=max_rad,
        max_abs_error_after_settling_m=after_m, max_abs_error_after_settling_rad=after_rad,
        mrse_m=mrse(result.e[:, lin]) if len(lin) else None,
        mrse_orientation_rad=mrse(result.e[:, rot]) if len(rot) else None,
        convergence_time_s=convergence_times(result.t, result.e, convergence_tol),
        rms_torque_Nm=np.sqrt(np.mean(result.u**2, axis=0)).tolist(),
        peak_torque_Nm=np.abs(result.u).max(axis=0).tolist(),
        chattering_index=chattering_index(result.u).tolist(),
        settling_window_s=float(settling_window),
        convergence_tol_m=float(convergence_tol),
        convergence_tol_rad=float(convergence_tol),
        limits=result_limit_metrics(result),
        stability=stability,
    )
