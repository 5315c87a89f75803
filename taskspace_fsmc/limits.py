"""The limits of a real arm: joint position stops, actuator effort, joint velocity.

:class:`JointLimits` reads them from a Pinocchio model (the URDF's ``<limit>`` tags), one entry
per velocity index. The plant enforces them unless ``SimulationSettings(ideal_plant=True)``:

* **Effort** (actuator saturation): the torque that reaches joint i is
  ``clip(u_i, -effort_i, effort_i)``, whatever the controller asks; it is held over the
  control period like the command.
* **Position** (stops): an exact clamp, identical in both engines. After every integration
  step of the plant (each substep), a joint found at or beyond a limit is put back on it
  (``q_i = limit``), and if it is moving outward its velocity is removed by an inelastic
  impulse at the stop: with S the joints on a stop that move outward and M^-1 the plant's
  inverse mass matrix at the clamped q,

      qd+ = qd - M^-1 S^T (S M^-1 S^T)^-1 S qd,

  which sets qd_i = 0 on those joints and changes the others as the stop's reaction does
  (zeroing qd_i alone would let the rest of the arm move as if the joint were free). A joint
  that the impulse turns outward joins S and the impulse is computed again. The stop is rigid:
  at every control tick each joint is within its limits exactly (**no penetration**, the
  documented bound is 0), and a joint resting on a stop reads q_i == limit. Inside an
  integration step (the RK4 stages) the state may pass a limit by at most |qd| dt; the clamp
  undoes that at the step's end.
* **Velocity**: reported (the peak |qd| against the URDF's limit), not enforced.

Only joints with one coordinate (revolute with limits, prismatic) and finite limits lower <
upper have stops; continuous joints and joints without ``<limit>`` have none.
"""

from __future__ import annotations

import functools
import operator
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

#: limits at or beyond this magnitude are "no limit" (Pinocchio's defaults are +-max float)
_UNBOUNDED = 1e10


@dataclass(frozen=True, eq=False)
class JointLimits:
    """Per velocity index: the joint's name, its position stop, effort and velocity limits.

    Attributes:
        names: one name per velocity index (the joint's name; ``name[k]`` for joints with
            several degrees of freedom).
        q_index: the configuration index of each velocity index's position, or -1 where the
            joint has no position limit.
        lower, upper: position limits (rad, m for prismatic joints); NaN where none.
        effort: effort limit (N m, N for prismatic joints); inf where none.
        velocity: velocity limit (rad/s, m/s); inf where none.
        position_units: "m" for a prismatic joint's velocity index, "rad" for the others.
    """

    names: tuple[str, ...]
    q_index: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    effort: np.ndarray
    velocity: np.ndarray
    position_units: tuple[str, ...] = ()

    @classmethod
    def from_model(cls, model: pin.Model) -> JointLimits:
        nv = model.nv
        names: list[str] = []
        units: list[str] = []
        q_index = np.full(nv, -1, dtype=int)
        lower, upper = np.full(nv, np.nan), np.full(nv, np.nan)
        for j in range(1, model.njoints):
            joint = model.joints[j]
            if joint.nv == 0:
                continue
            for k in range(joint.nv):
                names.append(model.names[j] if joint.nv == 1 else f"{model.names[j]}[{k}]")
                units.append("m" if "Prismatic" in joint.shortname() else "rad")
            if joint.nq == 1 and joint.nv == 1:
                lo = float(model.lowerPositionLimit[joint.idx_q])
                hi = float(model.upperPositionLimit[joint.idx_q])
                if (np.isfinite(lo) and np.isfinite(hi) and lo < hi
                        and abs(lo) < _UNBOUNDED and abs(hi) < _UNBOUNDED):
                    q_index[joint.idx_v] = joint.idx_q
                    lower[joint.idx_v], upper[joint.idx_v] = lo, hi
        effort = np.asarray(model.effortLimit, dtype=float).copy()
        effort[~((effort > 0) & (effort < _UNBOUNDED))] = np.inf
        velocity = np.asarray(model.velocityLimit, dtype=float).copy()
        velocity[~((velocity > 0) & (velocity < _UNBOUNDED))] = np.inf
        return cls(tuple(names), q_index, lower, upper, effort, velocity, tuple(units))

    @property
    def nv(self) -> int:
        return len(self.names)

    @property
    def has_position_limit(self) -> np.ndarray:
        """(nv,) bool: the joint has a position stop."""
        return self.q_index >= 0

    @functools.cached_property
    def stops(self) -> list[tuple[int, int, float, float]]:
        """(velocity index, configuration index, lower, upper) of every joint with a stop.

        Built once (the loops read it every tick); the arrays it comes from are not changed.
        """
        return [(int(v), int(self.q_index[v]), float(self.lower[v]), float(self.upper[v]))
                for v in np.nonzero(self.has_position_limit)[0]]

    def positions(self, q: np.ndarray) -> np.ndarray:
        """(..., nv) positions of the limited joints (NaN for the others) from q (..., nq)."""
        q = np.asarray(q, dtype=float)
        out = np.full(q.shape[:-1] + (self.nv,), np.nan)
        idx = self.has_position_limit
        out[..., idx] = q[..., self.q_index[idx]]
        return out

    def zone(self, width: float) -> np.ndarray:
        """(nv,) the avoidance zone of each limited joint: min(width, range / 4); NaN else."""
        return np.minimum(width, 0.25 * (self.upper - self.lower))

    @functools.cached_property
    def _effort_list(self) -> list[float]:
        return self.effort.tolist()

    @functools.cached_property
    def _stop_bounds(self) -> tuple[list[int] | None, list[float], list[float]]:
        """The stops as three aligned lists for apply_stops' per-step test: the configuration
        indices (None where they are 0, 1, 2, ...: q itself is the list), lowers, uppers."""
        index = [i for _, i, _, _ in self.stops]
        return (None if index == list(range(len(index))) else index,
                [lo for _, _, lo, _ in self.stops], [hi for _, _, _, hi in self.stops])

    def saturate(self, u: np.ndarray) -> np.ndarray:
        """The torque that reaches the joints: u clipped to the effort limits (u itself when
        every joint is within its limit, the common case, tested on floats)."""
        if all(map(operator.le, map(abs, u.tolist()), self._effort_list)):
            return u
        return u.clip(-self.effort, self.effort)  # the method: a third of np.clip's call cost

    def first_violation(self, q: np.ndarray) -> tuple[int, str, float] | None:
        """(velocity index, "lower"/"upper", limit) of the first joint of q beyond a limit."""
        x = self.positions(q)
        for v, _, lo, hi in self.stops:
            if x[v] < lo:
                return v, "lower", lo
            if x[v] > hi:
                return v, "upper", hi
        return None

    def to_dict(self) -> dict:
        def opt(values):
            return [float(x) if np.isfinite(x) else None for x in values]

        return {"joint_names": list(self.names), "position_lower": opt(self.lower),
                "position_upper": opt(self.upper), "effort": opt(self.effort),
                "velocity": opt(self.velocity)}


def apply_stops(model: pin.Model, data: pin.Data, limits: JointLimits, q: np.ndarray,
                qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rigid stops of the module text, after one integration step: (q, qd) clamped.

    The compiled kernel (cpp/kernel.cpp, apply_stops) does the same operations in the same
    order.
    """
    stops = limits.stops
    if not stops:
        return q, qd
    # the common case, every joint strictly inside, on floats (map over C comparisons)
    index, lower, upper = limits._stop_bounds
    qs = q.tolist()
    x = qs if index is None else list(map(qs.__getitem__, index))
    if all(map(operator.lt, lower, x)) and all(map(operator.lt, x, upper)):
        return q, qd
    q = np.array(q, dtype=float)
    side = np.zeros(limits.nv, dtype=int)  # +1 on the upper stop, -1 on the lower, 0 free
    for v, i, lo, hi in stops:
        if q[i] >= hi:
            q[i] = hi
            side[v] = 1
        elif q[i] <= lo:
            q[i] = lo
            side[v] = -1
    if not side.any():
        return q, qd
    outward = (side * qd) > 0
    if not outward.any():
        return q, qd
    Minv = pin.computeMinverse(model, data, q)
    Minv = np.triu(Minv) + np.triu(Minv, 1).T
    free = qd
    while True:
        S = np.nonzero(outward)[0]
        lam = np.linalg.solve(Minv[np.ix_(S, S)], free[S])
        qd = free - Minv[:, S] @ lam
        qd[S] = 0.0
        more = (side * qd > 0) & ~outward
        if not more.any():
            return q, qd
        outward = outward | more
