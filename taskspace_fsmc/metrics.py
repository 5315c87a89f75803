"""Metrics of a closed-loop run: the paper's MRSE and the figures engineers expect."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from taskspace_fsmc.errors import InvalidParameterError

if TYPE_CHECKING:  # the compiled path builds Metrics too: no run-time import of simulation
    from taskspace_fsmc.simulation import SimulationResult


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
        stability=stability,
    )
