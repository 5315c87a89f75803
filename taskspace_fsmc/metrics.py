"""Metrics of a closed-loop run: the paper's MRSE and the figures engineers expect."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.simulation import SimulationResult


@dataclass(frozen=True)
class Metrics:
    """Per-axis lists follow the task axes, per-joint lists the joints.

    Attributes:
        max_abs_error_m: max |e_i| over the whole run.
        max_abs_error_after_settling_m: max |e_i| for t >= settling_window_s.
        mrse_m: eq (53), the mean over samples of the Euclidean norm of the position error
            |e(t_k)| (position rows only; orientation rows have their own figure).
        mrse_orientation_rad: the same for the orientation rows (rad); None without them.
        convergence_time_s: first time after which |e_i| stays <= convergence_tol_m; None
            when the error is above the tolerance at the end.
        rms_torque_Nm, peak_torque_Nm: per joint.
        chattering_index: per joint (N m), the RMS of the torque's second difference at the
            control rate, sqrt(mean((u[k+1] - 2 u[k] + u[k-1])^2)). A smooth torque gives about
            |u''| dt^2 (1e-3 N m or less at 1 kHz); sgn switching gives about 2 K |J|.
        settling_window_s, convergence_tol_m: the settings used.
        stability: margins of eqs 32-33 (see stability.stability_margins), or None.
    """

    max_abs_error_m: list[float]
    max_abs_error_after_settling_m: list[float]
    mrse_m: float
    mrse_orientation_rad: float | None
    convergence_time_s: list[float | None]
    rms_torque_Nm: list[float]
    peak_torque_Nm: list[float]
    chattering_index: list[float]
    settling_window_s: float
    convergence_tol_m: float
    stability: dict | None = None

    def to_dict(self) -> dict:
        return asdict(self)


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
    """Metrics of ``result``; ``settling_window`` (s) and ``convergence_tol`` (m) as documented."""
    if not (0 <= settling_window < result.t[-1]):
        raise InvalidParameterError(
            f"settling_window must be in [0, {result.t[-1]}) s (the run's length), "
            f"got {settling_window}")
    if not convergence_tol > 0:
        raise InvalidParameterError(f"convergence_tol must be > 0 m, got {convergence_tol}")
    after = result.t >= settling_window
    abs_e = np.abs(result.e)
    rot = [i for i, a in enumerate(result.axes) if a.startswith("r")]
    lin = [i for i, a in enumerate(result.axes) if not a.startswith("r")]
    return Metrics(
        max_abs_error_m=abs_e.max(axis=0).tolist(),
        max_abs_error_after_settling_m=abs_e[after].max(axis=0).tolist(),
        mrse_m=mrse(result.e[:, lin]) if len(lin) else 0.0,
        mrse_orientation_rad=mrse(result.e[:, rot]) if len(rot) else None,
        convergence_time_s=convergence_times(result.t, result.e, convergence_tol),
        rms_torque_Nm=np.sqrt(np.mean(result.u**2, axis=0)).tolist(),
        peak_torque_Nm=np.abs(result.u).max(axis=0).tolist(),
        chattering_index=chattering_index(result.u).tolist(),
        settling_window_s=float(settling_window),
        convergence_tol_m=float(convergence_tol),
        stability=stability,
    )
