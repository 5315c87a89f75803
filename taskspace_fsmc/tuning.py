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
"""

from __future__ import annotations

import json
import math
import time
import uuid
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from taskspace_fsmc.controllers import FSMCGains, FuzzySlidingModeController
from taskspace_fsmc.disturbances import Disturbance
from taskspace_fsmc.errors import InvalidParameterError, SimulationError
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


@dataclass(frozen=True)
class Evaluation:
    """One cost evaluation: the cost, the metrics it came from, and why it failed if it did."""

    cost: float
    mrse_m: float | None
    rms_torque_Nm: float | None
    chattering_Nm: float | None
    failure: str | None = None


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
        if self.key not in _MODEL_CACHE:
            _MODEL_CACHE[self.key] = self.spec.build()
        return _MODEL_CACHE[self.key]

    def rollout(self, gains: FSMCGains, plant: TaskSpaceModel, estimate: TaskSpaceModel):
        """The full time series of one rollout (compiled when the kernel is built)."""
        spec = self.spec
        controller = FuzzySlidingModeController(estimate, gains)
        qd0 = None if spec.qd0 is None else np.asarray(spec.qd0)
        return simulate(plant, controller, spec.reference, spec.disturbance,
                        q0=np.asarray(spec.q0), qd0=qd0, settings=spec.settings)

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
                return Evaluation(PENALTY + missed, None, None, None,
                                  f"{m['error_type']}: {m['error']}")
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


def _evaluate(job: tuple[TuningObjective, np.ndarray]) -> Evaluation:
    objective, x = job
    return objective.evaluate(x)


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
class TuningResult:
    """Best gains, their evaluation, the search box and the history of the run."""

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
    **samba_options: Any,
) -> TuningResult:
    """Run SAMBA on ``objective`` inside ``bounds``.

    Args:
        budget: evaluations (rollouts per plant sample).
        population: bats.
        seed: the run's seed: same seed, same result on any executor.
        executor: where batches run (see taskspace_fsmc.parallel); None: this process, where
            with the compiled kernel each batch runs as one call spread over ``threads``
            (default: every core); elsewhere each worker runs its rollouts single-threaded.
        start: a point to seed the first bat with (clipped into the box), e.g. Table II.
        progress: a tqdm bar with evaluations, best cost and elapsed time.
        log_dir: write iterations.jsonl there as the run goes (atomically rewritten).
        samba_options: passed to :func:`taskspace_fsmc.optimize.samba`.
    """
    from taskspace_fsmc.parallel import SerialExecutor

    executor = executor or SerialExecutor()
    p = objective.parameterization
    started = time.perf_counter()
    records: list[IterationRecord] = []
    evaluations: list[Evaluation] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=budget, desc="tune", unit="eval")

    in_process = isinstance(executor, SerialExecutor) and objective.compiled

    def batch(X: np.ndarray) -> np.ndarray:
        if in_process:  # one compiled batch over this process's threads
            results = objective.evaluate_many(X, threads=threads)
        else:
            results = executor.map(_evaluate, [(objective, x) for x in X])
        evaluations.extend(results)
        if bar is not None:
            bar.update(len(results))
            finite = [e.cost for e in evaluations]
            bar.set_postfix(best=f"{min(finite):.4g}")
        return np.array([e.cost for e in results])

    def on_iteration(intermediate) -> bool:
        pr1 = float(intermediate.pr1_history[-1]) if len(intermediate.pr1_history) else math.nan
        pr2 = float(intermediate.pr2_history[-1]) if len(intermediate.pr2_history) else math.nan
        records.append(IterationRecord(int(intermediate.nit), int(intermediate.nfev),
                                       float(intermediate.fun), pr1, pr2,
                                       time.perf_counter() - started))
        if log_dir is not None:
            atomic_write_text(Path(log_dir) / "iterations.jsonl",
                              "".join(json.dumps(asdict(r)) + "\n" for r in records))
        return False

    x0 = None if start is None else np.clip(p.encode(start), bounds.low, bounds.high)
    try:
        res = samba(batch, list(zip(bounds.low, bounds.high, strict=True)), max_evals=budget,
                    population=population, seed=seed, vectorized=True, callback=on_iteration,
                    x0=x0, **samba_options)
    finally:
        if bar is not None:
            bar.close()
    best = objective.evaluate(res.x)
    return TuningResult(
        gains=p.decode(res.x), cost=float(res.fun), evaluation=best, bounds=bounds,
        parameter_names=p.names(), iterations=records, nfev=int(res.nfev),
        failures=sum(e.failure is not None for e in evaluations), message=res.message,
        wall_time_s=time.perf_counter() - started,
        executor=(f"this process, compiled kernel on {threads or 'all'} threads" if in_process
                  else getattr(executor, "description", type(executor).__name__)))


def write_tuning_outputs(result: TuningResult, out_dir: str | Path) -> dict[str, Path]:
    """best_gains.json, iterations.jsonl and convergence.png in out_dir."""
    from taskspace_fsmc.viz.figures import save
    from taskspace_fsmc.viz.tuning_figures import convergence_figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {
        "best_gains": atomic_write_json(out / "best_gains.json", result.best_gains_json()),
        "iterations": atomic_write_text(out / "iterations.jsonl", "".join(
            json.dumps(asdict(r)) + "\n" for r in result.iterations)),
    }
    files["convergence"] = save(convergence_figure({"SAMBA": result.iterations}),
                                out / "convergence.png")
    return files
