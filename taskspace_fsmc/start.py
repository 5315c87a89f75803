"""Choosing a start configuration for any arm when none is given.

Deterministic (seeded) and cheap next to the run:

1. candidates: the middle of the joint ranges and ``CANDIDATES`` seeded configurations,
   all ``MARGIN`` of each range inside the joint limits (continuous joints: (-pi, pi));
2. score: sigma_min of the task Jacobian (rotation rows times the arm's length scale, so
   both kinds of rows count in m), times the torque headroom 1 - max_i tau_i / limit_i,
   with tau the gravity torque plus the default push on every position axis, times
   min(1, ``PUSH_ERROR_M`` / e_push), e_push the error the default gains leave under the
   push there (controllers/defaults.py ``push_error``: light task directions give way
   more); a candidate whose torque exceeds ``TORQUE_SHARE`` of an effort limit scores zero;
3. the best ``REFINED`` candidates are refined by a shrinking coordinate search inside the
   same box;
4. the first of them (best score first), or else of the next ``PATH_TRIES`` candidates
   unrefined, from which the run's reference is followed
   by inverse kinematics with sigma_min staying above ``PATH_SIGMA_SHARE`` of its start
   value (and above the run's min_singular_value), the joints inside their limits and the
   torque inside ``TORQUE_SHARE`` of the effort limits, and the push error below
   ``PATH_PUSH_ERROR_M`` everywhere on the way, is the start; if none keeps the push error
   that low, the one with the smallest worst push error that passes the rest.

:class:`StartChoice` records how it was chosen, for metrics.json and the summary line.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from taskspace_fsmc.controllers.defaults import push_error, sliding_scales
from taskspace_fsmc.joints import angle_limits, to_configuration
from taskspace_fsmc.model import TaskSpaceModel
from taskspace_fsmc.references import Reference
from taskspace_fsmc.workspace import follow_reference

CANDIDATES = 48
REFINED = 4
#: further candidates, unrefined, whose path is tried when no refined one passes
PATH_TRIES = 12
MARGIN = 0.1
TORQUE_SHARE = 0.6
PATH_SIGMA_SHARE = 0.25
#: the push error (m) below which a start is not preferred for a smaller one
PUSH_ERROR_M = 5e-4
#: a start whose path keeps the push error below this (m) is taken at once; else the one
#: with the smallest worst push error on its path
PATH_PUSH_ERROR_M = 1e-3
#: a start whose push error is below this (m) "fits" (the run takes a smaller circle else)
FITS_PUSH_ERROR_M = 1.5e-3
SEED = 0


@dataclass(frozen=True)
class StartChoice:
    """A start configuration and how it was found.

    Attributes:
        q: Pinocchio's configuration.
        how: "given" (--q0 / q0=), "robot.json", "registry", or "chosen".
        detail: one line on the choice, for the summary.
        sigma_min: sigma_min of the task Jacobian at q (m/rad).
        torque_share: max_i (gravity + push torque) / effort limit at q.
        path_ok: the reference was followed from q within the limits (None: not checked).
        push_error_m: the error the default gains leave under the run's push on the way
            (m; None: not estimated), controllers/defaults.py ``push_error``.
    """

    q: np.ndarray
    how: str
    detail: str
    sigma_min: float = float("nan")
    torque_share: float = float("nan")
    path_ok: bool | None = None
    push_error_m: float | None = None

    @property
    def fits(self) -> bool:
        """The reference is followed from here and the push leaves under 1.5 mm."""
        return bool(self.path_ok) and (self.push_error_m or 0.0) <= FITS_PUSH_ERROR_M

    def to_dict(self) -> dict:
        def number(v: float) -> float | None:
            return float(v) if np.isfinite(v) else None

        return {"how": self.how, "detail": self.detail, "sigma_min": number(self.sigma_min),
                "torque_share": number(self.torque_share), "path_ok": self.path_ok,
                "push_error_m": self.push_error_m}


class _Scorer:
    def __init__(self, task: TaskSpaceModel, effort: np.ndarray, push_N: float, dt: float):
        self.task, self.dt = task, dt
        self.effort = np.where(np.isfinite(effort) & (effort > 0), effort, np.inf)
        self.push = np.array([push_N if a in "xyz" else 0.0 for a in task.axes])
        self.scale = np.ones(task.n_axes)
        length = _arm_length(task)
        self.scale[[a.startswith("r") for a in task.axes]] = length

    def torque_share(self, q: np.ndarray, J: np.ndarray) -> float:
        g = pin.computeGeneralizedGravity(self.task.model, self.task.data, q)
        need = np.abs(g) + np.abs(J.T @ self.push)
        return float(np.max(need / self.effort))

    def limits(self, q: np.ndarray) -> tuple[float, float]:
        """(sigma_min(J), torque share) at q: what the path check needs."""
        J = self.task.jacobian(q)
        return float(np.linalg.svd(J, compute_uv=False)[-1]), self.torque_share(q, J)

    def __call__(self, q: np.ndarray) -> tuple[float, float, float]:
        """(score, sigma_min, torque share) at q."""
        J = self.task.jacobian(q)
        sigma = float(np.linalg.svd(J * self.scale[:, None], compute_uv=False)[-1])
        share = self.torque_share(q, J)
        score = sigma * max(0.0, 1.0 - share) if share <= TORQUE_SHARE else 0.0
        if score > 0 and np.any(self.push):
            error = push_error(sliding_scales(self.task, q, self.dt), self.push)
            score *= min(1.0, PUSH_ERROR_M / max(error, 1e-300))
        return score, float(np.linalg.svd(J, compute_uv=False)[-1]), share


def _arm_length(task: TaskSpaceModel) -> float:
    """Sum of the joint-origin distances on the frame's chain at the neutral configuration
    (m): turns rotation rows into metres of tip motion."""
    model, data = task.model, task.model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    chain = list(model.supports[model.frames[task.frame_id].parentJoint])[1:]
    points = [data.oMi[j].translation for j in chain] + [data.oMf[task.frame_id].translation]
    return max(float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1))), 0.1)


def _box(model: pin.Model) -> tuple[np.ndarray, np.ndarray]:
    lower, upper = angle_limits(model)
    span = np.pi
    lower = np.where(np.isfinite(lower), lower, -span)
    upper = np.where(np.isfinite(upper), upper, span)
    pad = MARGIN * (upper - lower)
    return lower + pad, upper - pad


def choose_start(task: TaskSpaceModel, effort_limits: np.ndarray,
                 reference_for: Callable[[np.ndarray], Reference] | None = None,
                 duration_s: float = 6.0, push_N: float = 5.0,
                 min_singular_value: float | None = 1e-2, dt: float = 1e-3) -> StartChoice:
    """The start configuration of the module text for ``task``.

    Args:
        task: the plant's task model (frame and axes of the run).
        effort_limits: per-joint torque limits (N m), inf where none.
        reference_for: the run's reference as a function of the start (it starts at the
            end-effector); None skips the path check.
        duration_s: how long the reference is followed.
        push_N: the constant push on every position axis (the default disturbance).
        min_singular_value: the run's singularity stop (m/rad).
        dt: the control period (s), which the default gains depend on.
    """
    model = task.model
    lower, upper = _box(model)
    score = _Scorer(task, np.asarray(effort_limits, dtype=float), push_N, dt)
    rng = np.random.default_rng(SEED)
    angles = np.vstack([0.5 * (lower + upper), rng.uniform(lower, upper, (CANDIDATES, model.nv))])
    scored = sorted(((score(to_configuration(model, a))[0], k) for k, a in enumerate(angles)),
                    key=lambda t: (-t[0], t[1]))
    refined = []
    for _, k in scored[:REFINED]:
        a = _refine(angles[k], lower, upper, lambda x: score(to_configuration(model, x))[0])
        refined.append((score(to_configuration(model, a)), a))
    refined.sort(key=lambda t: -t[0][0])
    # then the next best candidates as they are: a small arm may need another start
    refined += [(score(to_configuration(model, angles[k])), angles[k])
                for _, k in scored[REFINED:REFINED + PATH_TRIES]]
    floor = min_singular_value or 0.0
    passed = []
    for (value, sigma, share), a in refined:
        q = to_configuration(model, a)
        if value <= 0:
            continue
        if reference_for is None:
            return StartChoice(q, "chosen", _detail(sigma, share, None), sigma, share, None)
        worst = _path_push_error(task, q, reference_for(q), duration_s, score,
                                 max(floor * 2, PATH_SIGMA_SHARE * sigma))
        if worst is not None and worst <= PATH_PUSH_ERROR_M:
            return StartChoice(q, "chosen", _detail(sigma, share, True), sigma, share, True,
                               worst)
        if worst is not None:
            passed.append((worst, q, sigma, share))
    if passed:  # none as stiff as wished: the stiffest that follows the reference
        worst, q, sigma, share = min(passed, key=lambda t: t[0])
        return StartChoice(q, "chosen", _detail(sigma, share, True), sigma, share, True, worst)
    (value, sigma, share), a = refined[0]
    return StartChoice(to_configuration(model, a), "chosen", _detail(sigma, share, False),
                       sigma, share, False)


def _detail(sigma: float, share: float, path_ok: bool | None) -> str:
    text = (f"the most manipulable of {CANDIDATES + 1} seeded candidates inside the joint "
            f"limits ({MARGIN:.0%} margin), refined: sigma_min(J) = {sigma:.3g}, gravity and "
            f"push at {share:.0%} of the effort limits")
    if path_ok is False:
        text += ("; no candidate kept the reference within the joint limits, away from "
                 "singularities and within the effort limits: expect trouble, or pass --q0")
    elif path_ok:
        text += "; the reference stays within the limits from there"
    return text


def _refine(a: np.ndarray, lower: np.ndarray, upper: np.ndarray, f, step: float = 0.2,
            rounds: int = 4) -> np.ndarray:
    """Coordinate search: try +-step on each joint, keep improvements, halve the step."""
    best, value = a.copy(), f(a)
    for _ in range(rounds):
        for i in range(len(a)):
            for sign in (1.0, -1.0):
                trial = best.copy()
                trial[i] = np.clip(trial[i] + sign * step * (upper[i] - lower[i]) / np.pi,
                                   lower[i], upper[i])
                v = f(trial)
                if v > value:
                    best, value = trial, v
        step *= 0.5
    return best


def _path_push_error(task: TaskSpaceModel, q0: np.ndarray, reference: Reference,
                     duration_s: float, score: _Scorer, sigma_floor: float) -> float | None:
    """Follow the reference by IK from q0; None unless sigma_min, the joint limits and the
    torque stay fine on the way, else the largest push error on it (m)."""
    model = task.model
    lower, upper = angle_limits(model)
    path = follow_reference(task, reference, q0, duration_s)
    if path is None:
        return None
    neutral = pin.neutral(model)
    for q in path:
        sigma, share = score.limits(q)
        a = pin.difference(model, neutral, q)
        if sigma < sigma_floor or share > TORQUE_SHARE or np.any(a < lower) or np.any(
                a > upper):
            return None
    if not np.any(score.push):
        return 0.0
    return push_error(sliding_scales(task, q0, score.dt, path[1::3], score.effort), score.push)
