"""Controller gains as validated, frozen dataclasses (units in the field docs)."""

from __future__ import annotations

from dataclasses import MISSING, asdict, dataclass, fields
from typing import Any

import numpy as np

from taskspace_fsmc.errors import InvalidParameterError, ShapeError
from taskspace_fsmc.validation import (
    flag,
    known_keys,
    positive_definite,
    positive_single,
    positive_vector,
    single,
)


class _GainsBase:
    def to_dict(self) -> dict[str, Any]:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                for k, v in asdict(self).items()}  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls, data: dict[str, Any]):
        data = known_keys(cls, data, f"{cls.__name__} gains", "gain names")  # type: ignore[arg-type]
        required = [f.name for f in fields(cls)  # type: ignore[arg-type]
                    if f.default is MISSING and f.default_factory is MISSING]
        missing = [k for k in required if k not in data]
        if missing:
            raise InvalidParameterError(
                f"{cls.__name__} gains lack {missing}; required: {required}")
        return cls(**data)

    @property
    def n_axes(self) -> int:
        return len(self.lam)  # type: ignore[attr-defined]


@dataclass(frozen=True, eq=False)
class SlidingGains(_GainsBase):
    """Gains of the sliding-mode law F = F^ - K sgn(s) - A s, s = edot + lam e.

    Attributes:
        lam: sliding-surface slope per axis (1/s), > 0.
        K: switching gain per axis (N), > 0; stability asks K_i > |Delta f_i| (eq 32).
        A: damping matrix (N s/m), positive definite (symmetric part), n x n; a vector means
            a diagonal.
    """

    lam: np.ndarray
    K: np.ndarray
    A: np.ndarray

    def __post_init__(self):
        lam = positive_vector("lam", self.lam)
        object.__setattr__(self, "lam", lam)
        object.__setattr__(self, "K", positive_vector("K", self.K, len(lam)))
        object.__setattr__(self, "A", positive_definite("A", self.A, len(lam)))


@dataclass(frozen=True, eq=False)
class FSMCGains(SlidingGains):
    """Sliding gains plus the widths of the two membership functions (eqs 37-38).

    Attributes:
        gamma1: half-width of rule 1's Z-shaped membership (units of s, m/s), > 0.
        gamma2: half-width of rule 2's S-shaped membership (m/s), > 0.
    """

    gamma1: float = 0.5
    gamma2: float = 0.5

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "gamma1", positive_single("gamma1", self.gamma1))
        object.__setattr__(self, "gamma2", positive_single("gamma2", self.gamma2))


@dataclass(frozen=True, eq=False)
class BoundaryLayerGains(SlidingGains):
    """Sliding gains plus the boundary-layer width phi (m/s): sgn(s) -> sat(s / phi)."""

    phi: float = 0.1

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "phi", positive_single("phi", self.phi))


@dataclass(frozen=True, eq=False)
class PDGains(_GainsBase):
    """Task-space computed-torque PD: xddot_cmd = xddot_d - kd edot - kp e.

    Attributes:
        kp: stiffness per axis (1/s^2), > 0.
        kd: damping per axis (1/s), > 0.
    """

    kp: np.ndarray
    kd: np.ndarray

    def __post_init__(self):
        kp = positive_vector("kp", self.kp)
        object.__setattr__(self, "kp", kp)
        object.__setattr__(self, "kd", positive_vector("kd", self.kd, len(kp)))

    @property
    def n_axes(self) -> int:
        return len(self.kp)


@dataclass(frozen=True, eq=False)
class PostureGains(_GainsBase):
    """Null-space task of a redundant arm: hold a posture, keep away from the joint limits.

    tau_0 = M (-kp (q - posture) - kd qd + a_limits) + h, projected into the task's null space
    (controllers.base.TaskSpaceController.null_space_torque). With ``compensate`` the h term
    (gravity, Coriolis) makes the posture hold against gravity and the task's reaction instead
    of sagging. a_limits is the joint-limit avoidance: for a joint whose distance d to a
    limit is below its zone rho = min(limit_zone, range / 4), an acceleration away from the
    limit of ``limit_gain * rho * (1 / max(d, rho / 20) - 1 / rho)``: zero at the zone's edge,
    growing as 1 / d toward the limit (about 19 limit_gain at it), plus, for a joint moving
    toward the limit, the braking qd^2 / (2 max(d, rho / 20)) that would stop it there.

    Acceleration-level gains, so the same values suit arms of any size.

    Attributes:
        kp: stiffness toward the posture (1/s^2), >= 0.
        kd: joint damping (1/s), > 0.
        posture: the joint configuration to hold (rad); None: the configuration at the
            first control step of each run.
        compensate: add the model's h(q, qd) to tau_0 (default True).
        limit_gain: strength of the joint-limit avoidance (1/s^2), >= 0; 0 turns it off.
        limit_zone: width of the zone near each limit where it acts (rad; m for prismatic
            joints), > 0.
    """

    kp: float = 25.0
    kd: float = 10.0
    posture: np.ndarray | None = None
    compensate: bool = True
    limit_gain: float = 20.0
    limit_zone: float = 0.3

    def __post_init__(self):
        kp = single("posture kp", self.kp)
        if not (np.isfinite(kp) and kp >= 0):
            raise InvalidParameterError(f"posture kp must be finite and >= 0, got {self.kp!r}")
        object.__setattr__(self, "kp", kp)
        object.__setattr__(self, "kd", positive_single("posture kd", self.kd))
        object.__setattr__(self, "compensate", flag("posture compensate", self.compensate))
        gain = single("posture limit_gain", self.limit_gain)
        if not (np.isfinite(gain) and gain >= 0):
            raise InvalidParameterError(
                f"posture limit_gain must be finite and >= 0, got {self.limit_gain!r}")
        object.__setattr__(self, "limit_gain", gain)
        object.__setattr__(self, "limit_zone",
                           positive_single("posture limit_zone", self.limit_zone))
        if self.posture is not None:
            arr = np.asarray(self.posture, dtype=float)
            if arr.ndim != 1:
                raise ShapeError(f"posture must be a vector, got shape {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise InvalidParameterError(f"posture must be a finite vector, got {self.posture}")
            object.__setattr__(self, "posture", arr)

    @property
    def n_axes(self) -> int:
        return 0
