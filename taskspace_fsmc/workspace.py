"""Checks of a reference before a run: does it stay within reach and away from singularities?

Two checks, both cheap next to the run they guard, both run by
:func:`~taskspace_fsmc.simulation.simulate` unless ``SimulationSettings(check_reference=False)``:

Reach (every arm whose chain to the task frame has only revolute and bounded prismatic
joints). Consecutive joint origins of such a chain keep their distance l_k whatever q is, so
the frame stays within R = sum l_k (+ the prismatic strokes) of the first joint's origin b,
and, with revolute joints only, at least max(0, 2 l_max - sum l_k) from it. A reference
point further than R from b (in the task's position axes) cannot be reached by any q; with
all three position axes, neither can one nearer than the inner bound. For a planar arm (every
joint axis along the one position axis the task leaves out, like the paper's arm in x-z) the
same bounds hold with the in-plane link lengths, which are exact: the annulus |L1 - L2| <= r
<= L1 + L2 of a two-link arm. These bounds are necessary conditions, so they never reject a
reference that an arm can follow; they may miss one that leaves a workspace with holes.

Singularity (tasks with as many axes as joints, position or pose). The joint path that
follows the reference is unique once the start is fixed (the arm cannot change branch
without passing a singularity), so an inverse kinematics that starts at q0 and tracks the
sampled reference with warm starts follows the arm's path; sigma_min(J) below the run's
``min_singular_value`` along it is reported before the run. Redundant arms (more joints
than axes) have no unique path, so only the reach check applies; the run-time check of
sigma_min stays on for every arm.

Joint limits (the same square tasks, when the plant enforces the limits). Along the same
inverse-kinematics path, the first sample where a joint leaves its position limits is
reported with the time, the joint and the limit: the task would drive that joint into its
stop, which a non-redundant arm cannot avoid. Redundant arms keep away from their limits in
the null space (controllers.gains.PostureGains).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from taskspace_fsmc.errors import (
    EngineUnavailableError,
    InvalidParameterError,
    JointLimitError,
    TrajectorySingularError,
    WorkspaceError,
)
from taskspace_fsmc.limits import JointLimits
from taskspace_fsmc.model import TaskSpaceModel
from taskspace_fsmc.references import PoseReference, Reference

_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
             "JointModelRUBX", "JointModelRUBY", "JointModelRUBZ",
             "JointModelRevoluteUnboundedUnaligned")
_PRISMATIC = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")
#: reference samples the inverse kinematics follows at most, and their spacing (s) at least
IK_MAX_SAMPLES = 2000
IK_MIN_STEP_S = 0.02


@dataclass(frozen=True)
class Reach:
    """Where the task frame can be, in the task's position axes.

    Attributes:
        axes: the task's position axes, e.g. ("x", "z").
        base: the first joint's origin in those axes (m).
        outer: the arm's reach from ``base`` (m).
        inner: the distance from ``base`` the frame cannot come nearer than (m); 0 if none.
        how: which bound this is, for messages.
    """

    axes: tuple[str, ...]
    base: np.ndarray
    outer: float
    inner: float
    how: str


def reach(task: TaskSpaceModel) -> Reach | None:
    """The reach bounds of ``task`` (see the module text), or None where they do not apply."""
    model = task.model
    lin_axes = tuple(a for a in task.axes if a in ("x", "y", "z"))
    frame = model.frames[task.frame_id]
    chain = list(model.supports[frame.parentJoint])[1:]
    if not lin_axes or not chain:
        return None
    kinds = [model.joints[j].shortname() for j in chain]
    if any(k not in _REVOLUTE + _PRISMATIC for k in kinds):
        return None
    stroke = 0.0
    for j, kind in zip(chain, kinds, strict=True):
        if kind in _PRISMATIC:
            i = model.joints[j].idx_q
            lo, hi = model.lowerPositionLimit[i], model.upperPositionLimit[i]
            if not (np.isfinite(lo) and np.isfinite(hi)):
                return None
            stroke += max(abs(lo), abs(hi))
    # world positions of the joint origins and the frame at the neutral configuration
    data = model.createData()
    q = pin.neutral(model)
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    points = np.array([data.oMi[j].translation for j in chain]
                      + [data.oMf[task.frame_id].translation])
    links = np.diff(points, axis=0)
    rows = ["xyz".index(a) for a in lin_axes]
    prismatic = stroke > 0 or any(k in _PRISMATIC for k in kinds)
    left_out = [i for i in range(3) if i not in rows]
    if len(rows) == 2 and not prismatic:
        J = np.reshape(pin.computeJointJacobians(model, data, q), (6, model.nv))
        axes = np.array([J[3:, model.joints[j].idx_v] for j in chain])
        normal = np.eye(3)[left_out[0]]
        if np.allclose(np.abs(axes @ normal), 1.0, atol=1e-9):  # a planar arm in the task plane
            lengths = np.linalg.norm(links[:, rows], axis=1)
            lmax, total = float(lengths.max(initial=0.0)), float(lengths.sum())
            return Reach(lin_axes, points[0, rows], total, max(0.0, 2 * lmax - total),
                         "planar arm: sum of the in-plane link lengths")
    lengths = np.linalg.norm(links, axis=1)
    total = float(lengths.sum()) + stroke
    inner = 0.0
    if len(rows) == 3 and not prismatic:
        inner = max(0.0, 2 * float(lengths.max(initial=0.0)) - total)
    how = "sum of the link lengths" + (" and prismatic strokes" if stroke else "")
    return Reach(lin_axes, points[0, rows], total, inner, how)


def sample_positions(reference: Reference, task: TaskSpaceModel,
                     t: np.ndarray) -> np.ndarray:
    """The reference's position rows (the task's x, y, z) at the times ``t``, (len(t), k)."""
    if isinstance(reference, PoseReference):
        x, _, _ = reference.position_ref.sample_grid(t)
        return x[:, reference.lin_index]
    if task.has_orientation:
        x = np.array([reference.sample(float(ti)).x for ti in t])
    else:
        x, _, _ = reference.sample_grid(t)
    return np.asarray(x)[:, task.lin_rows]


def _point(axes, values) -> str:
    return (f"({', '.join(axes)}) = ({', '.join(f'{v:.4g}' for v in values)})")


def check_reach(task: TaskSpaceModel, reference: Reference, t: np.ndarray) -> None:
    """Raise :class:`WorkspaceError` at the first time the reference is out of reach."""
    bounds = reach(task)
    if bounds is None:
        return
    x = sample_positions(reference, task, t)
    r = np.linalg.norm(x - bounds.base, axis=1)
    slack = 1e-9 * max(bounds.outer, 1.0)
    bad = np.nonzero((r > bounds.outer + slack) | (r < bounds.inner - slack))[0]
    if not len(bad):
        return
    k = int(bad[0])
    beyond = r[k] > bounds.outer
    limit = (f"beyond the arm's reach of {bounds.outer:.4g} m" if beyond else
             f"nearer than the {bounds.inner:.4g} m the arm cannot come inside")
    raise WorkspaceError(
        f"the reference leaves the workspace at t = {t[k]:.4f} s: point "
        f"{_point(bounds.axes, x[k])} m is {r[k]:.4g} m from the first joint at "
        f"{_point(bounds.axes, bounds.base)} m, {limit} ({bounds.how}); keep it within "
        f"{bounds.inner:.4g} m <= distance <= {bounds.outer:.4g} m, or pass "
        "SimulationSettings(check_reference=False) (command line: --no-reference-check) to "
        "skip this check", time=float(t[k]), point=x[k].copy())


def check_singularities(task: TaskSpaceModel, reference: Reference, q0: np.ndarray,
                        duration: float, dt: float, min_singular_value: float | None,
                        joint_limits: bool = False, engine: str = "auto") -> None:
    """Track the reference by inverse kinematics from q0; raise where sigma_min(J) is too small
    (unless ``min_singular_value`` is None) or, with ``joint_limits``, where a joint leaves
    its position limits.

    Only for square tasks (as many axes as joints) on arms whose configuration is a plain
    vector (nq == nv). Stops silently where the tracking loses the path (no convergence with
    sigma_min still large), since from there on it says nothing about the arm.

    ``engine``: "python" follows the path in :func:`follow_path_python` (the reference);
    "compiled" in the kernel's ``track_reference``, the same steps in C++ (2,001 samples of
    the paper's circle: 13 ms instead of 0.5 s); "auto" (default) the kernel when it is built.
    """
    if task.n_axes != task.nv or task.nq != task.nv:
        return
    limits = JointLimits.from_model(task.model) if joint_limits else None
    if limits is not None and not limits.stops and min_singular_value is None:
        return
    step = max(dt, IK_MIN_STEP_S, duration / IK_MAX_SAMPLES)
    times = np.append(np.arange(0.0, duration, step), duration)
    follow = follow_path_compiled if _use_kernel(engine) else follow_path_python
    path = follow(task, reference, q0, times, min_singular_value, limits)
    if path.status == PathEnd.JOINT_LIMIT and limits is not None:
        bad = limits.first_violation(path.q)  # the stop the path passed: the first q is beyond
        if bad is not None:
            v, side, limit = bad
            raise _limit_error(task, limits, v, side, limit, float(times[path.k]), path.q,
                               path.x)
    if path.status == PathEnd.SINGULAR and min_singular_value is not None:
        raise _singular_error(task, float(times[path.k]), path.q, path.x, path.sigma_min,
                              min_singular_value)


class PathEnd(enum.IntEnum):
    """How the inverse-kinematics path of :func:`check_singularities` ended (the kernel's
    ``track_reference`` returns the same codes)."""

    FOLLOWED = 0  #: to the last sample
    LOST = 1  #: the tracking lost the reference (or never found it from q0): nothing to say
    JOINT_LIMIT = 2  #: a joint passed a stop
    SINGULAR = 3  #: sigma_min(J) fell below the bound


@dataclass(frozen=True)
class PathOutcome:
    """Where the path ended: its sample k, configuration q, sigma_min(J) there, the
    reference point x, and (``JOINT_LIMIT``) the index of the passed stop in
    ``JointLimits.stops``."""

    status: PathEnd
    k: int
    q: np.ndarray
    sigma_min: float
    x: np.ndarray
    stop: int | None = None


def follow_path_python(task: TaskSpaceModel, reference: Reference, q0: np.ndarray,
                       times: np.ndarray, min_singular_value: float | None,
                       limits: JointLimits | None) -> PathOutcome:
    """The path of :func:`check_singularities` over ``times``, in Python (the reference)."""
    q = np.array(q0, dtype=float)
    rest = np.zeros(task.nv)
    previous = None
    sigma = math.nan
    x = np.zeros(task.n_axes)
    for k, t in enumerate(times.tolist()):
        ref = reference.sample(t)
        x = np.asarray(ref.x, dtype=float)
        before = q
        q, converged = _track_ahead(task, q, previous, ref, rest,
                                    iterations=100 if k == 0 else 20)
        previous = before if k > 0 else None  # the first step may be a long way from q0
        if k == 0 and not converged:
            # the start is too far from the reference to pin down the arm's branch
            return PathOutcome(PathEnd.LOST, k, q, sigma, x)
        sigma = task.smallest_singular_value(task.jacobian(q))
        if limits is not None and converged:
            bad = _first_stop_passed(limits, q)
            if bad is not None:
                return PathOutcome(PathEnd.JOINT_LIMIT, k, q, sigma, x, bad)
        if min_singular_value is not None and sigma < min_singular_value:
            return PathOutcome(PathEnd.SINGULAR, k, q, sigma, x)
        if not converged:
            return PathOutcome(PathEnd.LOST, k, q, sigma, x)
    return PathOutcome(PathEnd.FOLLOWED, len(times), q, sigma, x)


def _first_stop_passed(limits: JointLimits, q: np.ndarray) -> int | None:
    """The index in ``limits.stops`` of the first stop q is beyond (JointLimits.first_violation's
    joint)."""
    for index, (_, i, lo, hi) in enumerate(limits.stops):
        if q[i] < lo or q[i] > hi:
            return index
    return None


def follow_path_compiled(task: TaskSpaceModel, reference: Reference, q0: np.ndarray,
                         times: np.ndarray, min_singular_value: float | None,
                         limits: JointLimits | None) -> PathOutcome:
    """:func:`follow_path_python` in the kernel (``Problem.track_reference``)."""
    from taskspace_fsmc.simulation import compiled

    samples = compiled.sample_reference_at(reference, times, task.has_orientation)
    x, rotation = samples["x_d"], samples["rotation"]
    stops = np.array([[v, i, lo, hi] for v, i, lo, hi in (limits.stops if limits else [])],
                     dtype=float).reshape(-1, 4)
    status, k, q, sigma, stop = compiled.stability_problem(task).track_reference(
        np.asarray(q0, dtype=float), x, rotation,
        -1.0 if min_singular_value is None else float(min_singular_value), stops)
    return PathOutcome(PathEnd(status), int(k), np.asarray(q), float(sigma),
                       x[min(k, len(times) - 1)].copy(), None if stop < 0 else int(stop))


def _limit_error(task: TaskSpaceModel, limits: JointLimits, v: int, side: str, limit: float,
                 t: float, q: np.ndarray, x: np.ndarray) -> JointLimitError:
    value = limits.positions(q)[v]
    return JointLimitError(
        f"the reference drives joint {limits.names[v]!r} (joint {v + 1}) beyond "
        f"its {side} position limit at t = {t:.4f} s: following it from q0 the "
        f"arm needs q{v + 1} = {value:.4g} there, and the limit is {limit:.4g} "
        f"(point {_point(task.axes, x)}); this arm has no joint to spare, so "
        "move or shrink the trajectory, or pass SimulationSettings("
        "check_reference=False) (command line: --no-reference-check) to run "
        "into the stop", time=float(t), point=x.copy(),
        joint=limits.names[v], limit=float(limit))


def _singular_error(task: TaskSpaceModel, t: float, q: np.ndarray, x: np.ndarray, sigma: float,
                    min_singular_value: float) -> TrajectorySingularError:
    return TrajectorySingularError(
        f"the reference passes a singular configuration at t = {t:.4f} s: following "
        f"it from q0 the arm reaches q = {np.round(q, 4).tolist()} at point "
        f"{_point(task.axes, x)} where sigma_min(J) = {sigma:.3g} < "
        f"min_singular_value = {min_singular_value:g}; keep the reference away from "
        "there, or pass SimulationSettings(check_reference=False) (command line: "
        "--no-reference-check) to skip this check", time=float(t), point=x.copy())


def _use_kernel(engine: str) -> bool:
    """True to follow the path in the kernel (``engine`` as for check_singularities)."""
    from taskspace_fsmc.simulation import compiled

    if engine not in ("auto", "python", "compiled"):
        raise InvalidParameterError(
            f"engine {engine!r} is not known; choose one of ('auto', 'python', 'compiled')")
    built = compiled.available() and hasattr(compiled._kernel.Problem, "track_reference")
    if engine == "compiled" and not built:
        raise EngineUnavailableError(
            "engine='compiled' needs a compiled kernel with track_reference "
            f"({compiled.IMPORT_ERROR or 'this build is older: rebuild the package'})")
    return engine != "python" and built


def follow_reference(task: TaskSpaceModel, reference: Reference, q0: np.ndarray,
                     duration: float, samples: int = 30) -> list[np.ndarray] | None:
    """Configurations that follow ``reference`` from q0 by inverse kinematics (minimum-norm
    steps with warm starts), at ``samples`` + 1 times over ``duration``; None where the
    tracking loses the reference (it leaves the reach from this start)."""
    rest = np.zeros(task.nv)
    q = np.array(q0, dtype=float)
    path = []
    for k, t in enumerate(np.linspace(0.0, duration, samples + 1).tolist()):
        q, converged = _track(task, q, reference.sample(t), rest, iterations=100 if k == 0 else 30)
        if not converged:
            return None
        path.append(q)
    return path


def _track_ahead(task: TaskSpaceModel, q: np.ndarray, previous: np.ndarray | None, ref,
                 rest: np.ndarray, iterations: int) -> tuple[np.ndarray, bool]:
    """:func:`_track` from q extrapolated along its last step (q + (q - previous)), which
    lands within the second-order change of the path and so saves a Gauss-Newton step per
    sample; from q itself, as before, where that does not converge within 1e-7 (the
    extrapolation crossed a fold) or makes the step longer than the last one."""
    if previous is not None:
        ahead = 2.0 * q - previous
        moved, converged = _track(task, ahead, ref, rest, iterations, accept=1e-7)
        last = _norm(q - previous)
        if converged and _norm(moved - q) <= 2.0 * last + 1e-9:
            return moved, True
    return _track(task, q, ref, rest, iterations)


def _norm(v: np.ndarray) -> float:
    """The 2-norm of a vector (np.linalg.norm's value, without its per-call overhead)."""
    return math.sqrt(float(v @ v))


def _track(task: TaskSpaceModel, q: np.ndarray, ref, rest: np.ndarray, iterations: int,
           tol: float = 1e-7, accept: float = 1e-5) -> tuple[np.ndarray, bool]:
    """Damped Gauss-Newton steps from q toward the reference sample; (q, converged):
    converged within ``tol``, or within ``accept`` after the last step."""
    damping = None
    for _ in range(iterations):
        e, _ = task.error(task.measure(q, rest), ref)
        if _norm(e) < tol:
            return q, True
        J = task.jacobian(q)
        if damping is None:
            damping = 1e-8 * np.eye(len(e))
        dq = -J.T @ np.linalg.solve(J @ J.T + damping, e)
        norm = _norm(dq)
        if norm > 0.3:  # keep each step small, so the iteration stays on the arm's branch
            dq *= 0.3 / norm
        q = pin.integrate(task.model, q, dq)
    e, _ = task.error(task.measure(q, rest), ref)
    return q, bool(_norm(e) < accept)


def check_reference(task: TaskSpaceModel, reference: Reference, q0: np.ndarray,
                    duration: float, dt: float, min_singular_value: float | None,
                    joint_limits: bool = True, engine: str = "auto") -> None:
    """The checks of the module text, at the run's control ticks (reach) and along an IK path.

    Raises:
        WorkspaceError: the reference leaves the reachable workspace; the message gives the
            time, the point and the limit.
        TrajectorySingularError: following it passes sigma_min(J) < min_singular_value.
        JointLimitError: (``joint_limits``) following it takes a joint of a non-redundant
            arm beyond its position limit; the message gives the time, the joint and the limit.

    ``engine`` chooses how the path is followed (:func:`check_singularities`).
    """
    n = int(round(duration / dt))
    check_reach(task, reference, np.arange(n + 1) * dt)
    if min_singular_value is not None or joint_limits:
        check_singularities(task, reference, q0, duration, dt, min_singular_value,
                            joint_limits=joint_limits, engine=engine)
