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
           + w_violation * mean_j max(0, peak_j - limit_j)

averaged (or the worst case taken) over the plant samples. A rollout that diverges, hits a
singularity or leaves the workspace costs PENALTY plus the fraction of the run it missed, so
it is worse than any finished one and the optimizer learns which way is worse; it is not fatal.
Nor is an objective that raises (anything but KeyboardInterrupt and SystemExit) or returns a
NaN or infinite cost: that evaluation costs PENALTY + 1 and keeps its reason ("raised
ValueError: ...", "cost was NaN", "diverged at t=0.42 s: ..."); the run goes on, and the
failures are counted and listed (failures.jsonl) with their points.

Fault tolerance: the executors re-run the work of a worker that dies (see
:mod:`taskspace_fsmc.parallel`), and :func:`tune` keeps a checkpoint in its ``log_dir``: the
journal is the state. Every batch the optimizer asks for is journaled (X bit for bit, the
evaluations) and the checkpoint rewritten atomically after every batch and every
iteration; ``tune(..., resume_from=DIR)`` re-runs SAMBA from the same seed, serves each batch
from the journal while the requested points equal the journaled ones, then goes on live.
SAMBA being deterministic given its seed and the costs, the resumed run reaches the
uninterrupted run's result bit for bit (details in :mod:`taskspace_fsmc.checkpoint`).
"""

from __future__ import annotations

import json
import math
import time
import traceback
import uuid
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from taskspace_fsmc.checkpoint import Evaluation
from taskspace_fsmc.controllers import FSMCGains, FuzzySlidingModeController
from taskspace_fsmc.disturbances import Disturbance
from taskspace_fsmc.errors import (
    InvalidParameterError,
    ResumeMismatchError,
    SimulationError,
)
from taskspace_fsmc.io import atomic_write_json, atomic_write_text
from taskspace_fsmc.metrics import compute_metrics
from taskspace_fsmc.model import TaskSpaceModel
from taskspace_fsmc.optimize import samba
from taskspace_fsmc.references import Reference
from taskspace_fsmc.robots import load_robot
from taskspace_fsmc.simulate import SimulationSettings, simulate
from taskspace_fsmc.stability import stability_margins, stability_trace
from taskspace_fsmc.uncertainty import ModelPerturbation

#: cost of a failed rollout (m): far above any finished run's MRSE
PENALTY = 10.0


# -- the decision vector ---------------------------------------------------------------------
@dataclass(frozen=True)
class FSMCParameterization:
    """Maps between FSMCGains and the decision vector."""

    n_axes: int
    full_A: bool = False

    @property
    def n_A(self) -> int:
        n = self.n_axes
        return n * (n + 1) // 2 if self.full_A else n

    @property
    def size(self) -> int:
        return 2 * self.n_axes + self.n_A + 2

    def names(self) -> list[str]:
        n = self.n_axes
        a_names = ([f"L{i + 1}{j + 1}" for i in range(n) for j in range(i + 1)] if self.full_A
                   else [f"A{i + 1}{i + 1}" for i in range(n)])
        return ([f"lam{i + 1}" for i in range(n)] + [f"K{i + 1}" for i in range(n)] + a_names
                + ["gamma1", "gamma2"])

    def decode(self, x: np.ndarray) -> FSMCGains:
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
        return FSMCGains(lam=lam, K=K, A=A, gamma1=x[-2], gamma2=x[-1])

    def encode(self, gains: FSMCGains) -> np.ndarray:
        A = np.asarray(gains.A)
        if self.full_A:
            a = np.linalg.cholesky(0.5 * (A + A.T))[np.tril_indices(self.n_axes)]
        else:
            a = np.diag(A)
        return np.concatenate([gains.lam, gains.K, a, [gains.gamma1, gains.gamma2]])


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

    def __post_init__(self):
        for name in ("lam", "K", "A", "gamma"):
            lo, hi = getattr(self, name)
            if not (0 < lo < hi and math.isfinite(hi)):
                raise InvalidParameterError(
                    f"{name} bounds must satisfy 0 < low < high < inf, got ({lo}, {hi})")
        lo, hi = self.A_offdiag
        if not lo < hi:
            raise InvalidParameterError(f"A_offdiag bounds need low < high, got ({lo}, {hi})")


@dataclass(frozen=True)
class CostWeights:
    """Weights of the optional cost terms (units: m per N m; 0 switches a term off)."""

    mrse: float = 1.0
    rms_torque: float = 0.0
    chattering: float = 0.0
    torque_violation: float = 0.0

    def __post_init__(self):
        for k, v in asdict(self).items():
            if not (math.isfinite(v) and v >= 0):
                raise InvalidParameterError(f"cost weight {k} must be finite and >= 0, got {v}")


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

    def __post_init__(self):
        if self.aggregate not in ("mean", "worst"):
            raise InvalidParameterError(f"aggregate must be 'mean' or 'worst', got "
                                        f"{self.aggregate!r}")
        if int(self.plant_samples) != self.plant_samples or self.plant_samples < 0:
            raise InvalidParameterError(f"plant_samples must be an integer >= 0, got "
                                        f"{self.plant_samples}")

    def build(self) -> tuple[list[TaskSpaceModel], TaskSpaceModel]:
        """(plants, estimate): the nominal plant or its seeded samples, and the estimate."""
        robot = load_robot(self.robot, frame=self.frame)
        nominal = robot.task_model(axes=self.axes)
        if self.estimate is None:
            try:
                est_model = load_robot(self.robot, frame=self.frame, estimated=True).model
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


_MODEL_CACHE: dict[int, tuple[list[TaskSpaceModel], TaskSpaceModel]] = {}
_PLAN_CACHE: dict[int, list] = {}


class TuningObjective:
    """The cost of a decision vector; picklable, models built once per process."""

    def __init__(self, spec: RolloutSpec, parameterization: FSMCParameterization,
                 weights: CostWeights | None = None, torque_limits: np.ndarray | None = None):
        self.spec = spec
        self.parameterization = parameterization
        self.weights = weights or CostWeights()
        self.torque_limits = torque_limits
        # a token unique to this objective (kept when pickled to workers): a key built from
        # repr(spec) could collide, since default reprs of references hold memory addresses
        self.key = uuid.uuid4().int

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
                                settings.duration, settings.dt, settings.min_singular_value)
            _MODEL_CACHE[self.key] = (plants, estimate)
        return _MODEL_CACHE[self.key]

    def rollout(self, gains: FSMCGains, plant: TaskSpaceModel, estimate: TaskSpaceModel):
        """The full time series of one rollout (compiled when the kernel is built).

        ``plant`` and ``estimate`` come from :meth:`models`, which has checked the reference.
        """
        spec = self.spec
        controller = FuzzySlidingModeController(estimate, gains)
        qd0 = None if spec.qd0 is None else np.asarray(spec.qd0)
        return simulate(plant, controller, spec.reference, spec.disturbance,
                        q0=np.asarray(spec.q0), qd0=qd0,
                        settings=replace(spec.settings, check_reference=False))

    @property
    def compiled(self) -> bool:
        """True when the rollouts run in the compiled kernel."""
        from taskspace_fsmc import kernel

        return kernel.available()

    def _plans(self):
        """One compiled RolloutPlan per plant sample, sampled once per process."""
        if self.key not in _PLAN_CACHE:
            from taskspace_fsmc.kernel import RolloutPlan

            plants, estimate = self.models()
            spec = self.spec
            qd0 = None if spec.qd0 is None else np.asarray(spec.qd0)
            _PLAN_CACHE[self.key] = [
                RolloutPlan(plant, estimate, "fsmc", spec.reference, spec.disturbance,
                            np.asarray(spec.q0), qd0, spec.settings,
                            settling_window=spec.settling_window_s)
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
                missed = 1.0 - (m["error_time_s"] or 0.0) / self.spec.settings.duration
                return Evaluation(PENALTY + missed, None, None, None, _stop_reason(m))
            u_rms = float(np.mean(m["rms_torque_Nm"]))
            u_chat = float(np.mean(m["chattering_index"]))
            cost = w.mrse * m["mrse_m"] + w.rms_torque * u_rms + w.chattering * u_chat
            if w.torque_violation > 0 and self.torque_limits is not None:
                excess = np.maximum(np.array(m["peak_torque_Nm"]) - self.torque_limits, 0.0)
                cost += w.torque_violation * float(np.mean(excess))
            costs.append(cost)
            mrses.append(m["mrse_m"])
            rms.append(u_rms)
            chat.append(u_chat)
        pick = np.argmax(costs) if self.spec.aggregate == "worst" else None
        agg = (lambda v: float(v[pick])) if pick is not None else (lambda v: float(np.mean(v)))
        return Evaluation(agg(costs), agg(mrses), agg(rms), agg(chat))

    def evaluate_many(self, X: np.ndarray, threads: int | None = 1) -> list[Evaluation]:
        """Evaluations of the rows of X; compiled batches over ``threads`` when built."""
        gains = [self.parameterization.decode(x) for x in X]
        if not self.compiled:
            return [self._evaluation(self._metrics_python(g)) for g in gains]
        per_plant = [plan.run(gains, threads=threads) for plan in self._plans()]
        return [self._evaluation([rows[i] for rows in per_plant]) for i in range(len(gains))]

    def evaluate(self, x: np.ndarray) -> Evaluation:
        return self.evaluate_many(np.asarray(x, dtype=float)[None, :])[0]

    def __call__(self, x: np.ndarray) -> float:
        return self.evaluate(x).cost

    def __getstate__(self):
        return self.__dict__  # the caches are module-level: nothing heavy is pickled


def _stop_reason(m: dict) -> str:
    """Why a rollout stopped, e.g. "diverged at t=0.42 s: SimulationDivergedError: ..."."""
    what = "diverged" if m["error_type"] == "SimulationDivergedError" else "stopped"
    when = "" if m["error_time_s"] is None else f" at t={m['error_time_s']:.4g} s"
    return f"{what}{when}: {m['error_type']}: {m['error']}"


def _penalised(reason: str) -> Evaluation:
    """A failed evaluation: worse than any rollout that ran, even one that stopped at t=0."""
    return Evaluation(PENALTY + 1.0, None, None, None, reason)


def _checked(ev: Any) -> Evaluation:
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
    return [_checked(e) for e in results]


def _evaluate(job: tuple[TuningObjective, np.ndarray]) -> Evaluation:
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


def stability_bounds(objective: TuningObjective, start: FSMCGains,
                     user: GainBounds | None = None, margin: float = 1.2) -> StabilityBounds:
    """The search box: the user's bounds raised to the stability conditions along the motion.

    Delta f and dD_x/dt are evaluated on a rollout with ``start`` gains on every plant sample.
    """
    user = user or GainBounds()
    if not margin >= 1:
        raise InvalidParameterError(f"margin must be >= 1, got {margin}")
    plants, estimate = objective.models()
    p = objective.parameterization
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
    low = [np.full(n, user.lam[0]), K_low]
    high = [np.full(n, user.lam[1]), np.full(n, user.K[1])]
    if p.full_A:
        for i in range(n):
            for j in range(i + 1):
                low.append([math.sqrt(A_low[i]) if i == j else user.A_offdiag[0]])
                high.append([math.sqrt(user.A[1]) if i == j else user.A_offdiag[1]])
    else:
        low.append(A_low)
        high.append(np.full(n, user.A[1]))
    low.append([user.gamma[0]] * 2)
    high.append([user.gamma[1]] * 2)
    return StabilityBounds(max_df.tolist(), max_dd.tolist(), margin,
                           np.concatenate([np.ravel(v) for v in low]),
                           np.concatenate([np.ravel(v) for v in high]))


# -- the tuner -------------------------------------------------------------------------------
@dataclass(frozen=True)
class IterationRecord:
    iteration: int
    nfev: int
    best_cost: float
    pr1: float
    pr2: float
    elapsed_s: float


@dataclass(frozen=True)
class FailureRecord:
    """A penalised evaluation: its number in the run (from 1), point, cost and reason."""

    evaluation: int
    x: list[float]
    cost: float
    reason: str


@dataclass(frozen=True)
class TuningResult:
    """Best gains, their evaluation, the search box and the history of the run.

    ``failed_evaluations`` lists the penalised evaluations; ``replayed_evaluations`` counts
    those served from a checkpoint when the run was resumed (not evaluated again).
    """

    gains: FSMCGains
    cost: float
    evaluation: Evaluation
    bounds: StabilityBounds
    parameter_names: list[str]
    iterations: list[IterationRecord]
    nfev: int
    failures: int
    message: str
    wall_time_s: float
    executor: str
    seed: int | None = None
    failed_evaluations: list[FailureRecord] = field(default_factory=list)
    replayed_evaluations: int = 0

    def best_gains_json(self) -> dict:
        """The best_gains.json document (loadable by ``simulate --gains``)."""
        return {"controller": "fsmc", "gains": self.gains.to_dict(), "cost": self.cost,
                "mrse_m": self.evaluation.mrse_m, "rms_torque_Nm": self.evaluation.rms_torque_Nm,
                "chattering_Nm": self.evaluation.chattering_Nm, "nfev": self.nfev,
                "search_box": {"names": self.parameter_names, "low": self.bounds.low.tolist(),
                               "high": self.bounds.high.tolist()},
                "stability": {"max_abs_delta_f_N": self.bounds.max_abs_delta_f_N,
                              "max_abs_dDx_ii_dt": self.bounds.max_abs_dDx_ii_dt,
                              "margin": self.bounds.margin}}


def tune(
    objective: TuningObjective,
    bounds: StabilityBounds,
    *,
    budget: int = 1000,
    population: int = 20,
    seed: int | None = 0,
    executor: Any = None,
    start: FSMCGains | None = None,
    progress: bool = False,
    log_dir: str | Path | None = None,
    threads: int | None = None,
    resume_from: str | Path | None = None,
    **samba_options: Any,
) -> TuningResult:
    """Run SAMBA on ``objective`` inside ``bounds``.

    Args:
        budget: evaluations (rollouts per plant sample).
        population: bats.
        seed: the run's seed: same seed, same result on any executor. None: a fresh one,
            recorded in the checkpoint (and ``result.seed``) so the run can still be resumed.
        executor: where batches run (see taskspace_fsmc.parallel); None: this process, where
            with the compiled kernel each batch runs as one call spread over ``threads``
            (default: every core); elsewhere each worker runs its rollouts single-threaded.
        start: a point to seed the first bat with (clipped into the box), e.g. Table II.
        progress: a tqdm bar with evaluations, best cost and elapsed time.
        log_dir: the run's folder: checkpoint.npz (after every batch and iteration),
            iterations.jsonl and failures.jsonl are written there as the run goes, each
            atomically. Default: ``resume_from``.
        resume_from: the log_dir of an earlier run with the same settings (seed None: the
            checkpoint's) to continue; its journaled evaluations are replayed, not re-run.
        samba_options: passed to :func:`taskspace_fsmc.optimize.samba`.

    Raises:
        CheckpointNotFoundError: ``resume_from`` holds no checkpoint.
        CheckpointMismatchError: its checkpoint is of a run with other settings.
        ResumeMismatchError: replaying it, SAMBA asked for other points than it journaled.
    """
    from taskspace_fsmc.checkpoint import Checkpoint, check_settings, read_checkpoint
    from taskspace_fsmc.parallel import SerialExecutor

    executor = executor or SerialExecutor()
    objective.models()  # a scenario error (e.g. an unreachable reference) stops here, once
    p = objective.parameterization
    x0 = None if start is None else np.clip(p.encode(start), bounds.low, bounds.high)
    replay = read_checkpoint(resume_from) if resume_from is not None else None
    if seed is None:
        seed = (replay.settings.get("seed") if replay is not None
                else int(np.random.SeedSequence().entropy))
    if log_dir is None:
        log_dir = resume_from
    if (log_dir is not None or replay is not None) and not isinstance(seed, int):
        raise InvalidParameterError(
            f"a run with a checkpoint needs an int seed (or None for a fresh one), got "
            f"{type(seed).__name__}")
    settings = run_settings(objective, bounds, budget=budget, population=population, seed=seed,
                            x0=x0, samba_options=samba_options)
    if replay is not None:
        check_settings(replay, settings, resume_from)
    state = Checkpoint(settings=replay.settings if replay is not None else settings)
    replayed = {"batches": 0, "iterations": 0}
    started = time.perf_counter() - (replay.elapsed_s if replay is not None else 0.0)
    records: list[IterationRecord] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=budget, desc="tune", unit="eval",
                   initial=replay.nfev if replay is not None else 0)
        if replay is not None and replay.entries:
            bar.set_postfix(best=f"{min(e.cost for e in replay.entries):.4g}")

    in_process = isinstance(executor, SerialExecutor) and objective.compiled

    def save() -> None:
        if log_dir is None:
            return
        state.iterations = [asdict(r) for r in records]
        state.elapsed_s = time.perf_counter() - started
        state.write(log_dir)

    def batch(X: np.ndarray) -> np.ndarray:
        X = np.array(X, dtype=float)
        k = replayed["batches"]
        if replay is not None and k < len(replay.batches):
            journaled = replay.batches[k]
            if X.shape != journaled.shape or X.tobytes() != journaled.tobytes():
                raise ResumeMismatchError(
                    f"replaying the checkpoint in {resume_from}, batch {k + 1} asks for other "
                    f"points than the journal holds (shape {X.shape} against "
                    f"{journaled.shape}, max difference "
                    f"{_max_difference(X, journaled)}); the optimizer or the objective is not "
                    f"the one that wrote it. Resume needs the same code and settings")
            replayed["batches"] += 1
            entries = replay.batch_entries(k)
            state.batches.append(X)
            state.entries.extend(entries)
            return np.array([e.cost for e in entries], dtype=float)
        if in_process:  # one compiled batch over this process's threads
            results = safe_evaluations(objective, X, threads=threads)
        else:
            results = [_checked(e) for e in executor.map(_evaluate, [(objective, x) for x in X])]
        state.batches.append(X)
        state.entries.extend(results)
        save()
        if log_dir is not None and any(e.failure is not None for e in results):
            atomic_write_text(Path(log_dir) / "failures.jsonl",
                              _failures_text(_failure_records(state)))
        if bar is not None:
            bar.update(len(results))
            bar.set_postfix(best=f"{min(e.cost for e in state.entries):.4g}")
        return np.array([e.cost for e in results], dtype=float)

    def on_iteration(intermediate) -> bool:
        pr1 = float(intermediate.pr1_history[-1]) if len(intermediate.pr1_history) else math.nan
        pr2 = float(intermediate.pr2_history[-1]) if len(intermediate.pr2_history) else math.nan
        record = IterationRecord(int(intermediate.nit), int(intermediate.nfev),
                                 float(intermediate.fun), pr1, pr2,
                                 time.perf_counter() - started)
        k = replayed["iterations"]
        if replay is not None and k < len(replay.iterations):
            stored = IterationRecord(**replay.iterations[k])
            if _iteration_key(stored) != _iteration_key(record):
                raise ResumeMismatchError(
                    f"replaying the checkpoint in {resume_from}, iteration {record.iteration} "
                    f"ended at {_iteration_key(record)} (iteration, nfev, best cost, pr1, pr2) "
                    f"but the journal says {_iteration_key(stored)}; resume needs the same "
                    f"code and settings")
            replayed["iterations"] += 1
            records.append(stored)  # its original wall time
            return False
        records.append(record)
        save()
        if log_dir is not None:
            atomic_write_text(Path(log_dir) / "iterations.jsonl",
                              "".join(json.dumps(asdict(r)) + "\n" for r in records))
        return False

    try:
        res = samba(batch, list(zip(bounds.low, bounds.high, strict=True)), max_evals=budget,
                    population=population, seed=seed, vectorized=True, callback=on_iteration,
                    x0=x0, **samba_options)
    finally:
        if bar is not None:
            bar.close()
    state.finished, state.message = True, res.message
    save()
    best = _journaled_evaluation(state, np.asarray(res.x, dtype=float))
    if best is None:  # the optimizer's best point is always one it evaluated; just in case
        best = objective.evaluate(res.x)
    failed = _failure_records(state)
    return TuningResult(
        gains=p.decode(res.x), cost=float(res.fun), evaluation=best, bounds=bounds,
        parameter_names=p.names(), iterations=records, nfev=int(res.nfev),
        failures=len(failed), message=res.message,
        wall_time_s=time.perf_counter() - started,
        executor=(f"this process, compiled kernel on {threads or 'all'} threads" if in_process
                  else getattr(executor, "description", type(executor).__name__)),
        seed=seed, failed_evaluations=failed,
        replayed_evaluations=replay.nfev if replay is not None else 0)


def run_settings(objective: TuningObjective, bounds: StabilityBounds, *, budget: int,
                 population: int, seed: int, x0: np.ndarray | None,
                 samba_options: dict) -> dict:
    """What a run's result depends on, as the checkpoint records it (executors excluded)."""
    from taskspace_fsmc import __version__
    from taskspace_fsmc.checkpoint import describe, normalised

    kind = f"{type(objective).__module__}.{type(objective).__qualname__}"
    return normalised({
        "package_version": __version__,
        "objective": {"type": kind, **{k: describe(v) for k, v in sorted(vars(objective).items())
                                       if k != "key" and not k.startswith("_")}},
        "search_box": describe({"low": bounds.low, "high": bounds.high}),
        "budget": budget, "population": population, "seed": seed,
        "start": describe(x0), "samba_options": describe(samba_options),
    })


def _max_difference(X: np.ndarray, Y: np.ndarray) -> str:
    if X.shape != Y.shape:
        return "n/a"
    return f"{float(np.max(np.abs(X - Y))):.3g}" if X.size else "0"


def _iteration_key(r: IterationRecord) -> tuple:
    """What a replayed iteration must reproduce (NaN compared as equal to NaN)."""

    def exact(v: float) -> float | str:
        return "nan" if math.isnan(v) else v

    return (r.iteration, r.nfev, exact(r.best_cost), exact(r.pr1), exact(r.pr2))


def _rows(state) -> list[np.ndarray]:
    return [x for b in state.batches for x in b]


def _journaled_evaluation(state, x: np.ndarray) -> Evaluation | None:
    """The journal's evaluation of the point ``x`` (bit for bit), or None."""
    for row, e in zip(_rows(state), state.entries, strict=True):
        if row.tobytes() == x.tobytes():
            return e
    return None


def _failure_records(state) -> list[FailureRecord]:
    return [FailureRecord(i + 1, x.tolist(), e.cost, e.failure)
            for i, (x, e) in enumerate(zip(_rows(state), state.entries, strict=True))
            if e.failure is not None]


def _failures_text(records: list[FailureRecord]) -> str:
    return "".join(json.dumps(asdict(f)) + "\n" for f in records)


def write_tuning_outputs(result: TuningResult, out_dir: str | Path) -> dict[str, Path]:
    """best_gains.json, iterations.jsonl, failures.jsonl and convergence.png in out_dir."""
    from taskspace_fsmc.viz.figures import save
    from taskspace_fsmc.viz.tuning_figures import convergence_figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {
        "best_gains": atomic_write_json(out / "best_gains.json", result.best_gains_json()),
        "iterations": atomic_write_text(out / "iterations.jsonl", "".join(
            json.dumps(asdict(r)) + "\n" for r in result.iterations)),
        "failures": atomic_write_text(out / "failures.jsonl",
                                      _failures_text(result.failed_evaluations)),
    }
    files["convergence"] = save(convergence_figure({"SAMBA": result.iterations}),
                                out / "convergence.png")
    return files
