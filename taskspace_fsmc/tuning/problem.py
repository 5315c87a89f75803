"""The FSMC tuning problem: gains and membership widths found by SAMBA within stable bounds.

The decision vector is x = [lam (n), K (n), A (n, or n (n + 1) / 2 for a full A), gamma1,
gamma2]. A full A is parameterised by its Cholesky factor, A = L L^T with L_ii > 0, so every
point of the box is a positive-definite A.

Bounds come from the stability conditions (eqs 32-33) evaluated along the reference motion,
on a rollout with the starting gains: K_i >= margin * max |Delta f_i| and
A_ii >= margin * max |dD_x,ii/dt| / 2, intersected with the user's bounds. Delta f depends a
little on the gains themselves (through xddot_r and the commanded force), which is why a
margin (default 1.2) is kept.

The cost is the paper's MRSE (eq 53, m) plus optional weighted terms, all in their own units:

    cost = MRSE + w_torque * mean_j RMS(u_j) + w_chatter * mean_j chattering_j
           + w_growth * MRSE_0 * max(0, max_j chattering_j / chattering_0j - 1)
           + w_violation * mean_j max(0, peak_j - limit_j)
           + w_saturation * mean_j (fraction of ticks at joint j's effort limit)
           + w_joint_limit * mean_j (fraction of the run joint j spends on a position limit)

averaged (or the worst case taken) over the plant samples. MRSE_0 and chattering_0j are what
the reference gains (the run's start gains) give on the same scenario (:class:`CostReference`,
measured once): the growth term is scale-free, the same weight means the same thing on a
2000 N m arm and a 20 N m one.

Two named costs (:data:`COSTS`): ``"paper"``, the paper's MRSE alone (eq 53), and
``"default"``, the CLI's, which adds the chattering-growth term and steep penalties for effort
saturation and joint-limit contact, so that the tuned gains are ones you would deploy (issue
15, point 2). With growth weight w, a point costs less than the start gains only if its MRSE
is below theirs, by a fraction f, and no joint chatters more than (1 + f / w) times theirs:
with the default w = 0.1, under 10 times theirs unless the MRSE drops by more than 90 %.
The two limit terms come from the per-rollout limit metrics both engines
report (:func:`taskspace_fsmc.metrics.limit_metrics`).

``TuningObjective``'s own default stays the paper's cost: the default cost is measured against
reference gains that only the caller knows (pass ``weights=cost_weights("default"),
reference_gains=start``, as ``taskspace-fsmc tune`` does).

A rollout that diverges, hits a singularity or leaves the workspace costs PENALTY plus the
fraction of the run it missed, so it is worse than any finished one and the optimizer learns
which way is worse; it is not fatal.
Nor is an objective that raises (anything but KeyboardInterrupt and SystemExit) or returns a
NaN or infinite cost: that evaluation costs PENALTY + 1 and keeps its reason ("raised
ValueError: ...", "cost was NaN", "diverged at t=0.42 s: ..."); the run goes on, and the
failures are counted and listed (failures.jsonl) with their points.

The decision vector is an interface (:class:`Parameterization`): a controller is tuned through
its own parameterisation, and the run (:mod:`taskspace_fsmc.tuning.run`) needs only its size,
names and decode/encode.
"""

from __future__ import annotations

import math
import traceback
import uuid
import weakref
from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from taskspace_fsmc.controllers import (
    FSMCGains,
    FuzzySlidingModeController,
    SlidingGains,
    TaskSpaceController,
)
from taskspace_fsmc.disturbances import Disturbance
from taskspace_fsmc.errors import InvalidParameterError, SimulationError
from taskspace_fsmc.metrics import compute_metrics
from taskspace_fsmc.model import TaskSpaceModel
from taskspace_fsmc.references import Reference
from taskspace_fsmc.robots import load_robot
from taskspace_fsmc.simulation import SimulationSettings, simulate
from taskspace_fsmc.stability import stability_margins, stability_trace
from taskspace_fsmc.tuning.checkpoint import Evaluation
from taskspace_fsmc.uncertainty import ModelPerturbation
from taskspace_fsmc.validation import bounded, choice, finite, integer

#: cost of a failed rollout (m): far above any finished run's MRSE
PENALTY = 10.0


# -- the decision vector ---------------------------------------------------------------------
class Parameterization(ABC):
    """Maps between a controller's gains and the optimizer's decision vector.

    Subclasses are frozen dataclasses (the checkpoint records their fields) and name the
    controller class they tune in ``controller``.
    """

    #: the controller class whose gains this decodes to
    controller: type[TaskSpaceController]

    @property
    @abstractmethod
    def size(self) -> int:
        """Length of the decision vector."""

    @abstractmethod
    def names(self) -> list[str]:
        """One name per coordinate, for reports and the search box."""

    @abstractmethod
    def decode(self, x: np.ndarray) -> Any:
        """The gains object of decision vector ``x``."""

    @abstractmethod
    def encode(self, gains: Any) -> np.ndarray:
        """The decision vector of ``gains``."""


@dataclass(frozen=True)
class FSMCParameterization(Parameterization):
    """Maps between FSMCGains and x = [lam, K, A (diagonal or Cholesky), gamma1, gamma2].

    The sliding part [lam, K, A] is shared with the other sliding-mode controllers
    (:mod:`taskspace_fsmc.tuning.parameterizations`), which change only the tail after A
    (:meth:`tail_names`, :meth:`tail_bounds`), so :func:`stability_bounds` serves them all.
    """

    n_axes: int
    full_A: bool = False
    controller = FuzzySlidingModeController

    @property
    def n_A(self) -> int:
        n = self.n_axes
        return n * (n + 1) // 2 if self.full_A else n

    @property
    def size(self) -> int:
        return 2 * self.n_axes + self.n_A + len(self.tail_names())

    def tail_names(self) -> list[str]:
        """The coordinates after A: the membership widths."""
        return ["gamma1", "gamma2"]

    def tail_bounds(self, user: GainBounds) -> list[tuple[float, float]]:
        """The box of the coordinates after A, from the user's bounds."""
        return [user.gamma, user.gamma]

    def names(self) -> list[str]:
        n = self.n_axes
        a_names = ([f"L{i + 1}{j + 1}" for i in range(n) for j in range(i + 1)] if self.full_A
                   else [f"A{i + 1}{i + 1}" for i in range(n)])
        return ([f"lam{i + 1}" for i in range(n)] + [f"K{i + 1}" for i in range(n)] + a_names
                + self.tail_names())

    def sliding_part(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lam, K, A) of decision vector ``x`` (shape checked)."""
        n = self.n_axes
        x = np.asarray(x, dtype=float)
        if x.shape != (self.size,):
            raise InvalidParameterError(f"decision vector must have shape ({self.size},), "
                                        f"got {x.shape}")
        lam, K, a = x[:n], x[n:2 * n], x[2 * n:2 * n + self.n_A]
        if self.full_A:
            L = np.zeros((n, n))
            L[np.tril_indices(n)] = a
            A = L @ L.T
        else:
            A = np.diag(a)
        return lam, K, A

    def encode_sliding(self, gains: Any) -> np.ndarray:
        """[lam, K, A (diagonal or Cholesky)] of sliding gains."""
        A = np.asarray(gains.A)
        if self.full_A:
            a = np.linalg.cholesky(0.5 * (A + A.T))[np.tril_indices(self.n_axes)]
        else:
            a = np.diag(A)
        return np.concatenate([gains.lam, gains.K, a])

    def decode(self, x: np.ndarray) -> FSMCGains:
        lam, K, A = self.sliding_part(x)
        return FSMCGains(lam=lam, K=K, A=A, gamma1=x[-2], gamma2=x[-1])

    def encode(self, gains: FSMCGains) -> np.ndarray:
        return np.concatenate([self.encode_sliding(gains), [gains.gamma1, gains.gamma2]])


@dataclass(frozen=True)
class GainBounds:
    """The user's box, the same for every axis (lam 1/s, K N, A N s/m, gamma m/s).

    ``A_offdiag`` bounds the off-diagonal Cholesky entries when A is full.
    """

    lam: tuple[float, float] = (5.0, 150.0)
    K: tuple[float, float] = (1.0, 400.0)
    A: tuple[float, float] = (1.0, 300.0)
    A_offdiag: tuple[float, float] = (-5.0, 5.0)
    gamma: tuple[float, float] = (0.02, 1.0)

    @classmethod
    def around(cls, start: FSMCGains, factor: float = 4.0) -> GainBounds:
        """A box scaled to the arm: from ``start / factor`` to ``start * factor`` (over the
        axes' smallest and largest values), so that a 1 kg arm and a 30 kg one are searched
        at their own scale. The paper's arm keeps the absolute default box."""
        def span(values) -> tuple[float, float]:
            v = np.abs(np.asarray(values, dtype=float)).ravel()
            v = v[v > 0]
            return float(v.min()) / factor, float(v.max()) * factor

        A = np.asarray(start.A, dtype=float)
        diag = np.abs(np.diag(A)) if A.ndim == 2 else np.abs(A)
        off = float(np.max(np.abs(A - np.diag(np.diag(A))))) if A.ndim == 2 else 0.0
        off_bound = max(off * factor, float(np.sqrt(diag.max())) / factor)
        return cls(lam=span(start.lam), K=span(start.K), A=span(diag),
                   A_offdiag=(-off_bound, off_bound),
                   gamma=span([start.gamma1, start.gamma2]))

    def __post_init__(self):
        for name in ("lam", "K", "A", "gamma", "A_offdiag"):
            pair = getattr(self, name)
            if not isinstance(pair, (tuple, list)) or len(pair) != 2:
                raise InvalidParameterError(f"{name} bounds must be a pair (low, high), got "
                                            f"{pair!r}")
            lo, hi = (finite(f"{name} bound", v) for v in pair)
            if name != "A_offdiag" and not 0 < lo < hi:
                raise InvalidParameterError(
                    f"{name} bounds must satisfy 0 < low < high < inf, got ({lo}, {hi})")
            if not lo < hi:
                raise InvalidParameterError(f"{name} bounds need low < high, got ({lo}, {hi})")


@dataclass(frozen=True)
class CostWeights:
    """Weights of the optional cost terms (units: m per N m unless said; 0 switches a term
    off)."""

    mrse: float = 1.0
    rms_torque: float = 0.0
    #: absolute: m per N m of mean chattering index (depends on the arm's torque scale)
    chattering: float = 0.0
    #: scale-free: the reference gains' MRSE per unit growth of the worst joint's chattering
    #: index over the reference gains' (dimensionless; needs a :class:`CostReference`)
    chattering_growth: float = 0.0
    torque_violation: float = 0.0
    #: m per unit fraction of ticks at the effort limit (mean over joints)
    effort_saturation: float = 0.0
    #: m per unit fraction of the run on a position limit (mean over joints)
    joint_limit: float = 0.0

    def __post_init__(self):
        for k, v in asdict(self).items():
            bounded(f"cost weight {k}", v)

    @property
    def name(self) -> str:
        """The name of the preset in :data:`COSTS` these weights are, or "custom"."""
        return next((name for name, preset in COSTS.items() if preset == self), "custom")


#: the named costs. "paper": MRSE alone (eq 53; the paper's reproduction uses it).
#: "default": MRSE plus the chattering-growth term at 0.1 (a worst joint chattering twice the
#: start gains' costs a tenth of their MRSE; a point that beats the start gains by a fraction
#: f of their MRSE chatters at most 1 + 10 f times theirs) and 1 m per unit fraction of
#: effort saturation or joint-limit contact: 1 % of the run saturated costs 1 cm, far above
#: any usable MRSE, yet below a failed rollout's PENALTY, so the optimizer still ranks
#: violating gains by how much they violate.
COSTS: dict[str, CostWeights] = {
    "default": CostWeights(chattering_growth=0.1, effort_saturation=1.0, joint_limit=1.0),
    "paper": CostWeights(),
}


def cost_weights(name: str) -> CostWeights:
    """The weights of the named cost (InvalidParameterError naming the known ones)."""
    choice("cost", name, tuple(COSTS))
    return COSTS[name]


@dataclass(frozen=True)
class CostReference:
    """What the reference (start) gains give on the tuned scenario: the yardstick of the
    chattering-growth term. Means over the plant samples."""

    mrse_m: float
    #: per joint (N m)
    chattering_Nm: tuple[float, ...]

    def chattering_growth(self, chattering: Any) -> float:
        """max(0, max_j chattering_j / reference_j - 1). A joint whose reference is
        (nearly) zero is measured against 1e-3 of the largest reference instead, so that a
        perfectly smooth start does not make every other point infinitely worse."""
        ref = np.asarray(self.chattering_Nm, dtype=float)
        floor = max(1e-3 * float(ref.max()), 1e-12)
        ratio = np.asarray(chattering, dtype=float) / np.maximum(ref, floor)
        return max(0.0, float(ratio.max()) - 1.0)


# -- one rollout -----------------------------------------------------------------------------
@dataclass(frozen=True)
class RolloutSpec:
    """A picklable description of the closed-loop experiment a cost is measured on.

    Attributes:
        robot: robots/ name, URDF path or example-robot-data arm.
        frame, axes: the task (None: the robot's defaults).
        estimate: None for the robot's shipped estimate, or a ModelPerturbation of the true
            model.
        reference, disturbance: what the arm tracks and what pushes it.
        q0, qd0: start state (rad, rad/s).
        settings: simulation settings.
        settling_window_s: for the "after settling" metrics.
        plant_samples: number of perturbed plants the cost is taken over (0: the nominal).
        plant_spread: how the sampled plants differ from the nominal (seeded by sample index).
        aggregate: "mean" or "worst" over the samples.
        locked_joints: (joint name, value) pairs held fixed (rad or m), as load_robot takes.
        allow_nonphysical_inertia: as load_robot takes.
    """

    robot: str
    reference: Reference
    disturbance: Disturbance
    q0: tuple[float, ...]
    qd0: tuple[float, ...] | None = None
    frame: str | None = None
    axes: tuple[str, ...] | None = None
    estimate: ModelPerturbation | None = None
    settings: SimulationSettings = field(default_factory=SimulationSettings)
    settling_window_s: float = 1.0
    plant_samples: int = 0
    plant_spread: ModelPerturbation = field(
        default_factory=lambda: ModelPerturbation(mass_jitter=0.1))
    aggregate: str = "mean"
    locked_joints: tuple[tuple[str, float], ...] = ()
    allow_nonphysical_inertia: bool = False

    def __post_init__(self):
        choice("aggregate", self.aggregate, ("mean", "worst"))
        integer("plant_samples", self.plant_samples, 0)

    def to_document(self) -> dict[str, Any]:
        """This scenario as JSON (best_gains.json's "scenario"): enough to rerun it exactly.

        The robot is recorded with the SHA-256 of its URDF, so a rerun on a changed file is
        noticed. A callable reference or disturbance is described but cannot be rebuilt.
        """
        return {
            "robot": self.robot, "robot_urdf_sha256": robot_fingerprint(self.robot),
            "frame": self.frame, "axes": list(self.axes) if self.axes is not None else None,
            "reference": self.reference.describe(), "disturbance": self.disturbance.describe(),
            "q0_rad": list(self.q0), "qd0_rad_s": None if self.qd0 is None else list(self.qd0),
            "estimate": None if self.estimate is None else self.estimate.to_dict(),
            "settings": asdict(self.settings), "settling_window_s": self.settling_window_s,
            "plant_samples": self.plant_samples, "plant_spread": self.plant_spread.to_dict(),
            "aggregate": self.aggregate,
            "locked_joints": {name: value for name, value in self.locked_joints},
            "allow_nonphysical_inertia": self.allow_nonphysical_inertia,
        }

    @classmethod
    def from_document(cls, doc: Any) -> RolloutSpec:
        """The scenario :meth:`to_document` wrote, rebuilt (InvalidParameterError if not)."""
        from taskspace_fsmc.descriptions import described_dim, disturbance_from, reference_from

        if not isinstance(doc, dict):
            raise InvalidParameterError(f"a tuning scenario must be a JSON object, got {doc!r}")
        try:
            axes = tuple(doc["axes"]) if doc["axes"] is not None else None
            n_axes = len(axes) if axes is not None else described_dim(doc["reference"])
            return cls(
                robot=doc["robot"], frame=doc["frame"], axes=axes,
                reference=reference_from(doc["reference"], n_axes),
                disturbance=disturbance_from(doc["disturbance"], n_axes),
                q0=tuple(doc["q0_rad"]),
                qd0=None if doc["qd0_rad_s"] is None else tuple(doc["qd0_rad_s"]),
                estimate=(None if doc["estimate"] is None
                          else ModelPerturbation.from_dict(doc["estimate"])),
                settings=SimulationSettings(**doc["settings"]),
                settling_window_s=doc["settling_window_s"], plant_samples=doc["plant_samples"],
                plant_spread=ModelPerturbation.from_dict(doc["plant_spread"]),
                aggregate=doc["aggregate"],
                locked_joints=tuple(sorted(doc.get("locked_joints", {}).items())),
                allow_nonphysical_inertia=doc.get("allow_nonphysical_inertia", False))
        except (KeyError, TypeError, AttributeError) as exc:
            raise InvalidParameterError(
                f"the tuning scenario is incomplete or malformed ({type(exc).__name__}: "
                f"{exc}); it is the 'scenario' that 'taskspace-fsmc tune' writes into "
                "best_gains.json") from None

    def build(self) -> tuple[list[TaskSpaceModel], TaskSpaceModel]:
        """(plants, estimate): the nominal plant or its seeded samples, and the estimate."""
        options: dict[str, Any] = {
            "frame": self.frame, "locked_joints": dict(self.locked_joints),
            "allow_nonphysical_inertia": self.allow_nonphysical_inertia}
        robot = load_robot(self.robot, **options)
        nominal = robot.task_model(axes=self.axes)
        if self.estimate is None:
            try:
                est_model = load_robot(self.robot, estimated=True, **options).model
            except InvalidParameterError:
                est_model = ModelPerturbation(mass_scale=1.1).estimated_model(robot.model)
        else:
            est_model = self.estimate.estimated_model(robot.model)
        if self.plant_samples == 0:
            plants = [nominal]
        else:
            plants = [nominal.with_model(replace(self.plant_spread, seed=k)
                                         .estimated_model(robot.model))
                      for k in range(self.plant_samples)]
        return plants, nominal.with_model(est_model)


def robot_fingerprint(robot: str) -> str | None:
    """SHA-256 of the robot's URDF (None when it cannot be read)."""
    import hashlib

    try:
        path = load_robot(robot).urdf_path  # the file as given: locking changes no bytes
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except (OSError, InvalidParameterError, LookupError):
        return None


# Built models and sampled plans, per objective and per process (an objective pickled to a
# worker keeps its key). An entry is dropped when the last objective holding its key is freed.
_MODEL_CACHE: dict[int, tuple[list[TaskSpaceModel], TaskSpaceModel]] = {}
_PLAN_CACHE: dict[int, list] = {}
_HOLDERS: dict[int, int] = {}


def _hold(objective: TuningObjective) -> None:
    key = objective.key
    _HOLDERS[key] = _HOLDERS.get(key, 0) + 1
    weakref.finalize(objective, _release, key)


def _release(key: int) -> None:
    _HOLDERS[key] -= 1
    if _HOLDERS[key] == 0:
        del _HOLDERS[key]
        _MODEL_CACHE.pop(key, None)
        _PLAN_CACHE.pop(key, None)


class TuningObjective:
    """The cost of a decision vector; picklable, models built once per process.

    Args:
        weights: the cost's weights (None: the paper's MRSE alone, ``COSTS["paper"]``).
        torque_limits: per joint (N m), for the ``torque_violation`` term.
        reference_gains: the gains the chattering-growth term measures against (the run's
            start gains); their rollout is run once here and kept as ``reference``
            (:class:`CostReference`). Required when ``weights.chattering_growth > 0``.

    Raises:
        InvalidParameterError: a growth weight without reference gains, or reference gains
            whose rollout fails.
    """

    def __init__(self, spec: RolloutSpec, parameterization: Parameterization,
                 weights: CostWeights | None = None, torque_limits: np.ndarray | None = None,
                 reference_gains: Any = None):
        self.spec = spec
        self.parameterization = parameterization
        self.weights = weights or CostWeights()
        self.torque_limits = torque_limits
        # a token unique to this objective (kept when pickled to workers): a key built from
        # repr(spec) could collide, since default reprs of references hold memory addresses
        self.key = uuid.uuid4().int
        _hold(self)
        self.reference: CostReference | None = None
        if reference_gains is not None:
            self.reference = self._measure_reference(reference_gains)
        elif self.weights.chattering_growth > 0:
            raise InvalidParameterError(
                f"the cost's chattering_growth weight ({self.weights.chattering_growth:g}) "
                "measures chattering against reference gains: pass reference_gains=<the start "
                "gains>, or weights with chattering_growth=0 (e.g. cost_weights('paper'))")

    def _measure_reference(self, gains: Any) -> CostReference:
        """The reference gains' MRSE and per-joint chattering, by the evaluations' engine."""
        per_plant = self._per_plant_metrics([gains])[0]
        failed = [m for m in per_plant if not m["ok"]]
        if failed:
            raise InvalidParameterError(
                f"the reference gains' rollout fails ({_stop_reason(failed[0])}); the "
                "chattering-growth term needs gains that track: give other start gains, or a "
                "cost without it (--cost paper)")
        chattering = np.mean([m["chattering_index"] for m in per_plant], axis=0)
        return CostReference(float(np.mean([m["mrse_m"] for m in per_plant])),
                             tuple(float(c) for c in chattering))

    def command_limit(self, plant: TaskSpaceModel) -> np.ndarray | None:
        """The controller's torque clip, as simulate sets it (experiment.controller_limits):
        the URDF's effort limits when the plant enforces them, none on an ideal plant."""
        if self.spec.settings.ideal_plant:
            return None
        effort = np.asarray(plant.model.effortLimit, dtype=float)
        effort = np.where(effort > 0, effort, np.inf)
        return effort if np.any(np.isfinite(effort)) else None

    @property
    def controller_name(self) -> str:
        """The registry name of the controller being tuned."""
        return self.parameterization.controller.name

    def models(self):
        """(plants, estimate), built once per process; the reference is checked then.

        The check (reach and singularities, when ``spec.settings.check_reference``) depends
        on the reference, the start and the kinematics only, which every plant sample and
        gain set share, so it runs here once and never per rollout.
        """
        if self.key not in _MODEL_CACHE:
            plants, estimate = self.spec.build()
            settings = self.spec.settings
            if settings.check_reference:
                from taskspace_fsmc.workspace import check_reference

                check_reference(plants[0], self.spec.reference, np.asarray(self.spec.q0),
                                settings.duration_s, settings.dt_s, settings.min_singular_value,
                                joint_limits=not settings.ideal_plant)
            _MODEL_CACHE[self.key] = (plants, estimate)
        return _MODEL_CACHE[self.key]

    def rollout(self, gains: Any, plant: TaskSpaceModel, estimate: TaskSpaceModel):
        """The full time series of one rollout (compiled when the kernel is built).

        ``plant`` and ``estimate`` come from :meth:`models`, which has checked the reference.
        """
        spec = self.spec
        controller = self.parameterization.controller(estimate, gains,
                                                      torque_limit=self.command_limit(plant))
        qd0 = None if spec.qd0 is None else np.asarray(spec.qd0)
        return simulate(plant, controller, spec.reference, spec.disturbance,
                        q0=np.asarray(spec.q0), qd0=qd0,
                        settings=replace(spec.settings, check_reference=False))

    @property
    def compiled(self) -> bool:
        """True when the rollouts run in the compiled kernel."""
        from taskspace_fsmc.simulation import compiled

        return compiled.supports_controller(self.parameterization.controller)

    def _plans(self):
        """One compiled RolloutPlan per plant sample, sampled once per process."""
        if self.key not in _PLAN_CACHE:
            from taskspace_fsmc.simulation.compiled import RolloutPlan

            plants, estimate = self.models()
            spec = self.spec
            qd0 = None if spec.qd0 is None else np.asarray(spec.qd0)
            _PLAN_CACHE[self.key] = [
                RolloutPlan(plant, estimate, self.parameterization.controller, spec.reference,
                            spec.disturbance, np.asarray(spec.q0), qd0, spec.settings,
                            settling_window=spec.settling_window_s,
                            torque_limit=self.command_limit(plant))
                for plant in plants]
        return _PLAN_CACHE[self.key]

    def _metrics_python(self, gains: FSMCGains) -> list[dict]:
        plants, estimate = self.models()
        out = []
        for plant in plants:
            try:
                result = self.rollout(gains, plant, estimate)
            except SimulationError as exc:
                out.append({"ok": False, "error": str(exc), "error_type": type(exc).__name__,
                            "error_time_s": exc.time})
                continue
            m = compute_metrics(result, settling_window=self.spec.settling_window_s)
            out.append({"ok": True, **m.to_dict()})
        return out

    def _evaluation(self, per_plant: list[dict]) -> Evaluation:
        """The aggregated cost of one gain set from its per-plant metrics."""
        w = self.weights
        costs, mrses, rms, chat = [], [], [], []
        for m in per_plant:
            if not m["ok"]:
                missed = 1.0 - (m["error_time_s"] or 0.0) / self.spec.settings.duration_s
                return Evaluation(PENALTY + missed, None, None, None, _stop_reason(m))
            u_rms = float(np.mean(m["rms_torque_Nm"]))
            u_chat = float(np.mean(m["chattering_index"]))
            cost = w.mrse * m["mrse_m"] + w.rms_torque * u_rms + w.chattering * u_chat
            if w.chattering_growth > 0 and self.reference is not None:
                cost += (w.chattering_growth * self.reference.mrse_m
                         * self.reference.chattering_growth(m["chattering_index"]))
            if w.torque_violation > 0 and self.torque_limits is not None:
                excess = np.maximum(np.array(m["peak_torque_Nm"]) - self.torque_limits, 0.0)
                cost += w.torque_violation * float(np.mean(excess))
            cost += _limit_penalty(w, m.get("limits"), self.spec.settings.duration_s)
            costs.append(cost)
            mrses.append(m["mrse_m"])
            rms.append(u_rms)
            chat.append(u_chat)
        pick = np.argmax(costs) if self.spec.aggregate == "worst" else None
        agg = (lambda v: float(v[pick])) if pick is not None else (lambda v: float(np.mean(v)))
        return Evaluation(agg(costs), agg(mrses), agg(rms), agg(chat))

    def _per_plant_metrics(self, gains: list, threads: int | None = 1) -> list[list[dict]]:
        """Per gain set, its metrics on each plant sample (compiled when built)."""
        if not self.compiled:
            return [self._metrics_python(g) for g in gains]
        per_plant = [plan.run(gains, threads=threads) for plan in self._plans()]
        return [[rows[i] for rows in per_plant] for i in range(len(gains))]

    def evaluate_many(self, X: np.ndarray, threads: int | None = 1) -> list[Evaluation]:
        """Evaluations of the rows of X; compiled batches over ``threads`` when built."""
        gains = [self.parameterization.decode(x) for x in X]
        return [self._evaluation(m) for m in self._per_plant_metrics(gains, threads)]

    def evaluate(self, x: np.ndarray) -> Evaluation:
        return self.evaluate_many(np.asarray(x, dtype=float)[None, :])[0]

    def __call__(self, x: np.ndarray) -> float:
        return self.evaluate(x).cost

    def __getstate__(self):
        return self.__dict__  # the caches are module-level: nothing heavy is pickled

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        _hold(self)


def _limit_penalty(w: CostWeights, limits: dict | None, duration_s: float) -> float:
    """The effort-saturation and joint-limit terms of one rollout's cost (0 without limits)."""
    if limits is None or (w.effort_saturation == 0 and w.joint_limit == 0):
        return 0.0
    saturated = float(np.mean(limits["effort_limit_fraction"]))
    on_stop = float(np.mean(limits["time_at_position_limit_s"])) / duration_s
    return w.effort_saturation * saturated + w.joint_limit * on_stop


def _stop_reason(m: dict) -> str:
    """Why a rollout stopped, e.g. "diverged at t=0.42 s: SimulationDivergedError: ..."."""
    what = "diverged" if m["error_type"] == "SimulationDivergedError" else "stopped"
    when = "" if m["error_time_s"] is None else f" at t={m['error_time_s']:.4g} s"
    return f"{what}{when}: {m['error_type']}: {m['error']}"


def _penalised(reason: str) -> Evaluation:
    """A failed evaluation: worse than any rollout that ran, even one that stopped at t=0."""
    return Evaluation(PENALTY + 1.0, None, None, None, reason)


def penalise_invalid(ev: Any) -> Evaluation:
    """``ev`` if it is an Evaluation with a finite cost, else a penalised one saying why."""
    if not isinstance(ev, Evaluation):
        return _penalised(f"returned {type(ev).__name__}, not an Evaluation")
    try:
        cost = float(ev.cost)
    except (TypeError, ValueError):
        return _penalised(f"cost was not a number: {ev.cost!r}")
    if math.isnan(cost):
        return _penalised("cost was NaN")
    if not math.isfinite(cost):
        return _penalised(f"cost was {cost}")
    return ev


def _raised(exc: Exception) -> Evaluation:
    where = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    at = f" (at {Path(where[0].filename).name}:{where[0].lineno})" if where else ""
    return _penalised(f"raised {type(exc).__name__}: {exc}{at}")


def safe_evaluations(objective: TuningObjective, X: np.ndarray,
                     threads: int | None = 1) -> list[Evaluation]:
    """``objective.evaluate_many(X)``, never raising for a bad point.

    An exception (KeyboardInterrupt and SystemExit excepted) makes each point be evaluated
    alone, so that only the points that raise are penalised; a NaN or infinite cost is
    penalised too. Each penalised Evaluation says why in ``failure``.
    """
    X = np.asarray(X, dtype=float)
    try:
        results = list(objective.evaluate_many(X, threads=threads))
        if len(results) != len(X):
            raise RuntimeError(f"evaluate_many returned {len(results)} evaluations for "
                               f"{len(X)} points")
    except Exception as exc:
        if len(X) == 1:
            return [_raised(exc)]
        return [safe_evaluations(objective, x[None, :], threads)[0] for x in X]
    return [penalise_invalid(e) for e in results]


def evaluate_job(job: tuple[TuningObjective, np.ndarray]) -> Evaluation:
    """The executors' job: one point, single-threaded, a failure penalised (not raised)."""
    objective, x = job
    return safe_evaluations(objective, np.asarray(x, dtype=float)[None, :], threads=1)[0]


# -- bounds from the stability conditions ----------------------------------------------------
@dataclass(frozen=True)
class StabilityBounds:
    """What the stability conditions ask along the motion, and the box they give."""

    max_abs_delta_f_N: list[float]
    max_abs_dDx_ii_dt: list[float]
    margin: float
    low: np.ndarray
    high: np.ndarray
    #: per coordinate, True where the lower bound is the stability conditions' (above the
    #: user's box); every other bound is the search box's
    low_from_stability: np.ndarray | None = None

    def binding(self, names: list[str], x: np.ndarray, tolerance: float = 0.01) -> list[dict]:
        """The bounds ``x`` sits on, within ``tolerance`` of the box's width: name, side
        ("low"/"high"), the bound's value, x's value and where the bound comes from
        ("stability conditions" or "search box"). A binding search-box bound says that a
        wider box may give a better point; a binding stability bound does not."""
        x = np.asarray(x, dtype=float)
        width = self.high - self.low
        stable = (self.low_from_stability if self.low_from_stability is not None
                  else np.zeros(len(self.low), dtype=bool))
        out = []
        for i, name in enumerate(names):
            for side, bound in (("low", self.low[i]), ("high", self.high[i])):
                if abs(x[i] - bound) <= tolerance * width[i]:
                    source = ("stability conditions" if side == "low" and stable[i]
                              else "search box")
                    out.append({"name": name, "side": side, "value": float(bound),
                                "x": float(x[i]), "source": source})
        return out


def stability_bounds(objective: TuningObjective, start: SlidingGains,
                     user: GainBounds | None = None, margin: float = 1.2) -> StabilityBounds:
    """The search box: the user's bounds raised to the stability conditions along the motion.

    Delta f and dD_x/dt are evaluated on a rollout with ``start`` gains on every plant sample.
    The box is widened to hold ``start`` wherever only the user's bounds excluded it (to half
    the start's value past it), so that the run evaluates the gains it starts from and can
    move beyond them (a lower bound from the stability conditions is kept: a start below it
    is clipped).
    """
    user = user or GainBounds()
    if not margin >= 1:
        raise InvalidParameterError(f"margin must be >= 1, got {margin}")
    p = objective.parameterization
    if not isinstance(p, FSMCParameterization):
        raise InvalidParameterError(
            f"stability_bounds derives the box of sliding-mode gains (eqs 32-33); got a "
            f"{type(p).__name__}: give that parameterisation's own bounds")
    plants, estimate = objective.models()
    n = p.n_axes
    max_df, max_dd = np.zeros(n), np.zeros(n)
    for plant in plants:
        result = objective.rollout(start, plant, estimate)
        trace = stability_trace(result, plant, start.lam, stride=5)
        margins = stability_margins(trace, start)
        max_df = np.maximum(max_df, margins["max_abs_delta_f_N"])
        max_dd = np.maximum(max_dd, margins["max_abs_dDx_ii_dt"])
    K_low = np.maximum(user.K[0], margin * max_df)
    A_low = np.maximum(user.A[0], margin * max_dd / 2)
    if np.any(K_low >= user.K[1]) or np.any(A_low >= user.A[1]):
        raise InvalidParameterError(
            f"the stability conditions need K >= {K_low.round(3).tolist()} N and A_ii >= "
            f"{A_low.round(3).tolist()}, above the upper bounds K <= {user.K[1]}, A <= "
            f"{user.A[1]}; raise the upper bounds")
    low: list[Any] = [np.full(n, user.lam[0]), K_low]
    high: list[Any] = [np.full(n, user.lam[1]), np.full(n, user.K[1])]
    stable: list[Any] = [np.zeros(n, dtype=bool), K_low > user.K[0]]
    if p.full_A:
        for i in range(n):
            for j in range(i + 1):
                low.append([math.sqrt(A_low[i]) if i == j else user.A_offdiag[0]])
                high.append([math.sqrt(user.A[1]) if i == j else user.A_offdiag[1]])
                stable.append([i == j and bool(A_low[i] > user.A[0])])
    else:
        low.append(A_low)
        high.append(np.full(n, user.A[1]))
        stable.append(A_low > user.A[0])
    tail = p.tail_bounds(user)
    low.append([lo for lo, _ in tail])
    high.append([hi for _, hi in tail])
    stable.append([False] * len(tail))
    lows = np.concatenate([np.ravel(v) for v in low])
    highs = np.concatenate([np.ravel(v) for v in high])
    from_stability = np.concatenate([np.ravel(v) for v in stable]).astype(bool)
    # the start gains lie in the box unless they break the stability conditions: a start the
    # box alone excludes (e.g. a coupled A's Cholesky diagonal, below sqrt of A's diagonal
    # range) would be clipped, and the run could end worse than the gains it started from.
    # Such a bound is moved past the start by half its value, so the start is not on the edge
    x_start = p.encode(start)  # type: ignore[arg-type]  # each sliding law encodes its own
    reach = 0.5 * np.abs(x_start)
    lows = np.where(~from_stability & (x_start < lows), x_start - reach, lows)
    highs = np.where(x_start > highs, x_start + reach, highs)
    return StabilityBounds(max_df.tolist(), max_dd.tolist(), margin, lows, highs,
                           from_stability)
