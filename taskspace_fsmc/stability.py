"""The stability conditions of eqs 32-33, evaluated along a simulated motion.

With V = s^T D_x s / 2 the closed loop gives (eq 30)

    dV/dt = s^T (Delta f - K sw(s)) - s^T A s + s^T (dD_x/dt) s / 2,

so the run is inside the proven region when K_i > |Delta f_i| (32) and A - (dD_x/dt)/2 is
positive definite, which the paper's (33) reduces to A_ii > |dD_x,ii/dt| / 2 for its diagonal
case. Delta f is everything the model-based feed-forward misses. From the true task-space
equation D_x xddot + H_x + T_dx = F_true, with F_true = D_x J M^-1 u the force the joint torque
really produces and F the commanded force, it is

    Delta f = (F^ - D_x xddot_r - H_x - T_dx) + (F_true - F),

the second bracket being the error of mapping F through the estimated Jacobian (zero when the
kinematics are exact). All true terms come from the plant model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from taskspace_fsmc.controllers.gains import SlidingGains
from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.model import TaskSpaceModel
from taskspace_fsmc.simulation import SimulationResult
from taskspace_fsmc.simulation.settings import ENGINES


@dataclass(frozen=True)
class StabilityTrace:
    """Delta f (N) and dD_x/dt (kg/s) at the sampled ticks (every ``stride``-th)."""

    t: np.ndarray
    delta_f: np.ndarray  # (n_samples, n_axes)
    dDx_dt: np.ndarray  # (n_samples, n_axes, n_axes)


def has_sliding_gains(gains: dict) -> bool:
    """Whether a run's gains (``SimulationResult.gains``, a dict) are a sliding-mode law's:
    lam, K and A, with which its stability trace and margins are defined."""
    return all(k in gains for k in ("lam", "K", "A"))


def stability_trace(
    result: SimulationResult, plant_model: TaskSpaceModel, lam: np.ndarray, stride: int = 1,
    engine: str = "auto",
) -> StabilityTrace:
    """Evaluate Delta f and dD_x/dt along ``result`` with the true model.

    ``engine``: "python" evaluates the terms sample by sample with
    :meth:`TaskSpaceModel.evaluate` and :meth:`TaskSpaceModel.task_inertia_time_derivative`
    (the reference); "compiled" has the kernel evaluate the same terms for all samples in one
    call (``Problem.stability_terms``, equal to round-off: tests/test_stability.py);
    "auto" (default) is "compiled" when the kernel is built.
    """
    from taskspace_fsmc.simulation import compiled

    if engine not in ENGINES:
        raise InvalidParameterError(f"engine {engine!r} is not known; choose one of {ENGINES}")
    if engine == "compiled" and not compiled.has_stability_terms():
        raise InvalidParameterError(
            f"engine='compiled' needs a compiled kernel with stability_terms "
            f"({compiled.IMPORT_ERROR or 'this build is older: rebuild the package'})")
    idx = np.arange(0, len(result.t), max(int(stride), 1))
    if engine == "python" or not compiled.has_stability_terms():
        return _trace_python(result, plant_model, lam, idx)
    n = plant_model.n_axes
    D_x, dD = np.empty((len(idx), n, n)), np.empty((len(idx), n, n))
    H_x, F_true = np.empty((len(idx), n)), np.empty((len(idx), n))
    compiled.stability_problem(plant_model).stability_terms(
        np.ascontiguousarray(result.q[idx]), np.ascontiguousarray(result.qd[idx]),
        np.ascontiguousarray(result.u[idx]), float(plant_model.damping_threshold),
        float(plant_model.damping), D_x, H_x, F_true, dD)
    edot = result.xdot[idx] - result.xdot_d[idx]
    xddot_r = result.xddot_d[idx] - lam * edot
    delta_f = (result.F_hat[idx] - np.einsum("kij,kj->ki", D_x, xddot_r) - H_x
               - result.disturbance[idx]) + (F_true - result.F[idx])
    return StabilityTrace(result.t[idx], delta_f, dD)


def _trace_python(result: SimulationResult, plant_model: TaskSpaceModel, lam: np.ndarray,
                  idx: np.ndarray) -> StabilityTrace:
    """The reference: the true model's terms sample by sample."""
    n = plant_model.n_axes
    delta_f = np.empty((len(idx), n))
    dD = np.empty((len(idx), n, n))
    for row, k in enumerate(idx):
        q, qd = result.q[k], result.qd[k]
        terms = plant_model.evaluate(q, qd)
        edot = result.xdot[k] - result.xdot_d[k]
        xddot_r = result.xddot_d[k] - lam * edot
        F_true = terms.D_x @ (terms.Minv_JT.T @ result.u[k])
        delta_f[row] = (result.F_hat[k] - terms.D_x @ xddot_r - terms.H_x
                        - result.disturbance[k]) + (F_true - result.F[k])
        dD[row] = plant_model.task_inertia_time_derivative(q, qd)
    return StabilityTrace(result.t[idx], delta_f, dD)


def stability_margins(trace: StabilityTrace, gains: SlidingGains) -> dict:
    """Margins of eqs 32-33 along the motion; positive means the condition holds.

    Keys (lists are per task axis):
        max_abs_delta_f_N, K_margin_N (K_i - max |Delta f_i|),
        max_abs_dDx_ii_dt (kg/s), A_margin (A_ii - max |dD_x,ii/dt| / 2, N s/m),
        min_eig_A (N s/m), min_eig_A_minus_half_dDx (min over time, N s/m),
        satisfied (all margins > 0).
    """
    A = np.asarray(gains.A)
    A_sym = 0.5 * (A + A.T)
    max_df = np.abs(trace.delta_f).max(axis=0)
    diag = np.abs(np.diagonal(trace.dDx_dt, axis1=1, axis2=2)).max(axis=0)
    k_margin = np.asarray(gains.K) - max_df
    a_margin = np.diag(A) - diag / 2
    min_eig_a = float(np.linalg.eigvalsh(A_sym).min())
    # one batched call over the samples (eigvalsh of each A - dD_x/dt / 2)
    min_eig_full = float(np.linalg.eigvalsh(A_sym[None] - 0.5 * trace.dDx_dt).min())
    return {
        "max_abs_delta_f_N": max_df.tolist(),
        "K_margin_N": k_margin.tolist(),
        "max_abs_dDx_ii_dt": diag.tolist(),
        "A_margin": a_margin.tolist(),
        "min_eig_A": min_eig_a,
        "min_eig_A_minus_half_dDx": min_eig_full,
        "satisfied": bool(np.all(k_margin > 0) and np.all(a_margin > 0) and min_eig_a > 0
                          and min_eig_full > 0),
    }
