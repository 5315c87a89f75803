"""Joint coordinates as users write them: one number per moving joint.

Pinocchio stores a continuous (unbounded revolute) joint as the pair (cos q, sin q), so its
configuration vector has nq entries and its velocity nv. Users give one angle per joint (rad;
m for prismatic joints): ``nv`` numbers, in the order of :func:`joint_names`. The map is
Pinocchio's own exponential map from the neutral configuration, q = integrate(neutral,
angles), and back q -> difference(neutral, q) (continuous angles in (-pi, pi]).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from taskspace_fsmc.errors import InvalidParameterError, ShapeError

#: Pinocchio joint types that move the whole robot: the toolkit needs a fixed base
FREE_BASE_JOINTS = ("JointModelFreeFlyer", "JointModelPlanar", "JointModelSpherical",
                    "JointModelSphericalZYX", "JointModelTranslation")
_CONTINUOUS = ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ",
               "JointModelRevoluteUnboundedUnaligned")


def joint_names(model: pin.Model) -> list[str]:
    """The moving joints, one per user coordinate (``nv`` of them)."""
    return [model.names[j] for j in range(1, model.njoints) if model.joints[j].nv > 0]


def is_continuous(model: pin.Model, joint_id: int) -> bool:
    return model.joints[joint_id].shortname() in _CONTINUOUS


def to_configuration(model: pin.Model, angles, what: str = "q0") -> np.ndarray:
    """Pinocchio's q from one value per moving joint (rad, or m for prismatic joints)."""
    values = np.asarray(angles, dtype=float).reshape(-1)
    names = joint_names(model)
    if values.shape != (model.nv,):
        more = (f"; continuous joints take one angle each (Pinocchio's (cos, sin) pair is "
                f"internal), so give {model.nv}, not {model.nq}") if model.nq != model.nv else ""
        raise ShapeError(f"{what}: q must have shape ({model.nv},), got ({values.size},): one "
                         f"value per joint ({', '.join(names)}){more}")
    if not np.all(np.isfinite(values)):
        raise InvalidParameterError(f"{what} must be finite, got {values.tolist()}")
    return pin.integrate(model, pin.neutral(model), values)


def to_angles(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """One value per moving joint from Pinocchio's q (the inverse of to_configuration)."""
    return pin.difference(model, pin.neutral(model), np.asarray(q, dtype=float))


def angle_limits(model: pin.Model) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) per moving joint (rad or m); +-inf where the URDF gives no limit and
    for continuous joints."""
    lower, upper = np.full(model.nv, -np.inf), np.full(model.nv, np.inf)
    for j in range(1, model.njoints):
        joint = model.joints[j]
        if joint.nv == 0 or is_continuous(model, j):
            continue
        lo = model.lowerPositionLimit[joint.idx_q:joint.idx_q + joint.nq]
        hi = model.upperPositionLimit[joint.idx_q:joint.idx_q + joint.nq]
        lower[joint.idx_v:joint.idx_v + joint.nv] = lo
        upper[joint.idx_v:joint.idx_v + joint.nv] = hi
    # URDFs without <limit lower upper> give 0 0 to Pinocchio: that is no limit, not a lock
    unset = (lower == 0) & (upper == 0)
    lower[unset], upper[unset] = -np.inf, np.inf
    return lower, upper
