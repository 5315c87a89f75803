"""The tuning run: an optimizer (SAMBA by default) on a tuning objective, journaled.

Fault tolerance: the executors re-run the work of a worker that dies (see
:mod:`taskspace_fsmc.tuning.executors`), and :func:`tune` keeps a checkpoint in its
``log_dir``: the journal is the state. Every batch the optimizer asks for is journaled (X bit
for bit, the evaluations) and the checkpoint rewritten atomically after every batch and every
iteration; ``tune(..., resume_from=DIR)`` re-runs the optimizer from the same seed, and a
:class:`~taskspace_fsmc.tuning.checkpoint.JournalReplay` serves each batch from the journal
while the requested points equal the journaled ones; then the run goes on live. The optimizer
being deterministic given its seed and the costs, the resumed run reaches the uninterrupted
run's result bit for bit (details in :mod:`taskspace_fsmc.tuning.checkpoint`).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from taskspace_fsmc.errors import CheckpointMismatchError, InvalidParameterError
from taskspace_fsmc.io import atomic_write_json, atomic_write_text
from taskspace_fsmc.optimize import OPTIMIZERS, samba
from taskspace_fsmc.tuning.checkpoint import (
    Checkpoint,
    Evaluation,
    JournalReplay,
    check_settings,
    describe,
    iteration_key,
    normalised,
    read_checkpoint,
)
from taskspace_fsmc.tuning.executors import SerialExecutor
from taskspace_fsmc.tuning.problem import (
    StabilityBounds,
    TuningObjective,
    evaluate_job,
    penalise_invalid,
    safe_evaluations,
)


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

    gains: Any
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
    #: the registry name of the tuned controller
    controller: str
    seed: int | None = None
    failed_evaluations: list[FailureRecord] = field(default_factory=list)
    replayed_evaluations: int = 0
    #: the tuned scenario (RolloutSpec.to_document()) and the cost's weights
    scenario: dict = field(default_factory=dict)
    cost_weights: dict = field(default_factory=dict)
    #: the optimizer's name in :data:`~taskspace_fsmc.optimize.OPTIMIZERS` (or its qualname)
    optimizer: str = "samba"
    #: the named cost the weights are (COSTS), or "custom"
    cost_name: str = "custom"

    def best_gains_json(self) -> dict:
        """The best_gains.json document (loadable by ``simulate --gains``): the gains, what
        they cost, the search box, and the scenario they were tuned on."""
        return {"controller": self.controller, "optimizer": self.optimizer,
                "gains": self.gains.to_dict(), "cost": self.cost,
                "scenario": self.scenario, "cost_name": self.cost_name,
                "cost_weights": self.cost_weights,
                "mrse_m": self.evaluation.mrse_m, "rms_torque_Nm": self.evaluation.rms_torque_Nm,
                "chattering_Nm": self.evaluation.chattering_Nm, "nfev": self.nfev,
                "search_box": {"names": self.parameter_names, "low": self.bounds.low.tolist(),
                               "high": self.bounds.high.tolist()},
                "stability": {"max_abs_delta_f_N": self.bounds.max_abs_delta_f_N,
                              "max_abs_dDx_ii_dt": self.bounds.max_abs_dDx_ii_dt,
                              "margin": self.bounds.margin}}


#: an optimizer as tune() calls it: SciPy-style ``(fun, bounds, **options) -> result`` with
#: ``max_evals``, ``population``, ``seed``, ``vectorized=True``, ``callback`` and ``x0``
#: (every optimizer of :data:`taskspace_fsmc.optimize.OPTIMIZERS` is such)
Optimizer = Callable[..., Any]


def resolve_optimizer(optimizer: Optimizer | str) -> tuple[str, Optimizer]:
    """(name, function) of an optimizer given by its name in OPTIMIZERS or as a function."""
    if isinstance(optimizer, str):
        if optimizer not in OPTIMIZERS:
            raise InvalidParameterError(
                f"optimizer {optimizer!r} is not known; choose one of {', '.join(OPTIMIZERS)}")
        return optimizer, OPTIMIZERS[optimizer]  # type: ignore[return-value]
    if not callable(optimizer):
        raise InvalidParameterError(
            f"optimizer must be a name ({', '.join(OPTIMIZERS)}) or a function, got "
            f"{type(optimizer).__name__}")
    for name, fn in OPTIMIZERS.items():
        if fn is optimizer:
            return name, fn
    return f"{optimizer.__module__}.{optimizer.__qualname__}", optimizer


def settings_optimizer(settings: dict) -> str:
    """The name of the optimizer a checkpoint's settings were written by."""
    if "samba_options" in settings:
        return "samba"
    qualname = settings.get("optimizer")
    for name, fn in OPTIMIZERS.items():
        if qualname == f"{fn.__module__}.{fn.__qualname__}":
            return name
    return str(qualname)


def tune(
    objective: TuningObjective,
    bounds: StabilityBounds,
    *,
    budget: int = 1000,
    population: int = 20,
    seed: int | None = 0,
    executor: Any = None,
    start: Any = None,
    progress: bool = False,
    log_dir: str | Path | None = None,
    threads: int | None = None,
    resume_from: str | Path | None = None,
    optimizer: Optimizer | str = samba,
    **optimizer_options: Any,
) -> TuningResult:
    """Run ``optimizer`` (SAMBA by default) on ``objective`` inside ``bounds``.

    Args:
        budget: evaluations (rollouts per plant sample).
        population: the optimizer's population (bats for SAMBA).
        seed: the run's seed: same seed, same result on any executor. None: a fresh one,
            recorded in the checkpoint (and ``result.seed``) so the run can still be resumed.
        executor: where batches run (see taskspace_fsmc.tuning.executors); None: this
            process, where with the compiled kernel each batch runs as one call spread over
            ``threads`` (default: every core); elsewhere each worker runs its rollouts
            single-threaded.
        start: gains to seed the first member with (clipped into the box), e.g. Table II.
        progress: a tqdm bar with evaluations, best cost and elapsed time.
        log_dir: the run's folder: checkpoint.npz (after every batch and iteration),
            iterations.jsonl and failures.jsonl are written there as the run goes, each
            atomically. Default: ``resume_from``.
        resume_from: the log_dir of an earlier run with the same settings (seed None: the
            checkpoint's) to continue; its journaled evaluations are replayed, not re-run.
        optimizer: a name of :data:`~taskspace_fsmc.optimize.OPTIMIZERS` ("samba", "bat",
            "cmaes", "de", "random") or a function as :data:`Optimizer` says; it must be
            deterministic given its seed and the costs for resume to reproduce a run. Every
            one gets the same ``budget`` of evaluations, ``population`` and executor.
        optimizer_options: passed to ``optimizer``, e.g. ``tol`` for an early stop (samba,
            bat, random: once the best cost stalls; cmaes: CMA-ES's tolfun; de: SciPy's tol).

    Warns:
        BudgetWarning: when ``budget`` is below ``population``, or (samba) too small to
            pay for its polish.

    Raises:
        CheckpointNotFoundError: ``resume_from`` holds no checkpoint.
        CheckpointMismatchError: its checkpoint is of a run with other settings (another
            optimizer included).
        ResumeMismatchError: replaying it, the optimizer asked for other points than it
            journaled.
    """
    optimizer_label, optimizer = resolve_optimizer(optimizer)
    executor = executor or SerialExecutor()
    _check_memory(objective, bounds, population)
    objective.models()  # a scenario error (e.g. an unreachable reference) stops here, once
    p = objective.parameterization
    x0 = None if start is None else np.clip(p.encode(start), bounds.low, bounds.high)
    journal = read_checkpoint(resume_from) if resume_from is not None else None
    if seed is None:
        seed = (journal.settings.get("seed") if journal is not None
                else int(np.random.SeedSequence().entropy))  # type: ignore[arg-type]
    if log_dir is None:
        log_dir = resume_from
    if (log_dir is not None or journal is not None) and not isinstance(seed, int):
        raise InvalidParameterError(
            f"a run with a checkpoint needs an int seed (or None for a fresh one), got "
            f"{type(seed).__name__}")
    settings = run_settings(objective, bounds, budget=budget, population=population,
                            seed=seed,  # type: ignore[arg-type]  # an int from here on
                            x0=x0, optimizer=optimizer, optimizer_options=optimizer_options)
    replay = None
    if journal is not None and resume_from is not None:
        journaled = settings_optimizer(journal.settings)
        if journaled != optimizer_label:
            raise CheckpointMismatchError(
                f"the checkpoint in {resume_from} is of a run with the optimizer {journaled}, "
                f"not {optimizer_label}: a run resumes only with the optimizer it was started "
                f"with (give optimizer={journaled!r}, or start a new run in another folder)")
        check_settings(journal, settings, resume_from)
        replay = JournalReplay(journal, resume_from)
    state = Checkpoint(settings=journal.settings if journal is not None else settings)
    started = time.perf_counter() - (journal.elapsed_s if journal is not None else 0.0)
    records: list[IterationRecord] = []
    bar = _progress_bar(budget, journal) if progress else None
    in_process = isinstance(executor, SerialExecutor) and objective.compiled

    def save() -> None:
        if log_dir is None:
            return
        state.iterations = [asdict(r) for r in records]
        state.elapsed_s = time.perf_counter() - started
        state.write(log_dir)

    def batch(X: np.ndarray) -> np.ndarray:
        X = np.array(X, dtype=float)
        served = replay.batch(X) if replay is not None else None
        if served is not None:
            state.batches.append(X)
            state.entries.extend(served)
            return np.array([e.cost for e in served], dtype=float)
        if in_process:  # one compiled batch over this process's threads
            results = safe_evaluations(objective, X, threads=threads)
        else:
            results = [penalise_invalid(e)
                       for e in executor.map(evaluate_job, [(objective, x) for x in X])]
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
        record = IterationRecord(
            int(intermediate.nit), int(intermediate.nfev), float(intermediate.fun),
            _last(getattr(intermediate, "pr1_history", ())),
            _last(getattr(intermediate, "pr2_history", ())), time.perf_counter() - started)
        stored = (replay.iteration(iteration_key(asdict(record)), record.iteration)
                  if replay is not None else None)
        if stored is not None:
            records.append(IterationRecord(**stored))  # its original wall time
            return False
        records.append(record)
        save()
        if log_dir is not None:
            atomic_write_text(Path(log_dir) / "iterations.jsonl",
                              "".join(json.dumps(asdict(r)) + "\n" for r in records))
        return False

    try:
        res = optimizer(batch, list(zip(bounds.low, bounds.high, strict=True)),
                        max_evals=budget, population=population, seed=seed, vectorized=True,
                        callback=on_iteration, x0=x0, **optimizer_options)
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
        replayed_evaluations=journal.nfev if journal is not None else 0,
        controller=objective.controller_name, scenario=objective.spec.to_document(),
        cost_weights=asdict(objective.weights), optimizer=optimizer_label,
        cost_name=objective.weights.name)


def _check_memory(objective: Any, bounds: StabilityBounds, population: int) -> None:
    """Refuse, before the plant samples are built, a run that cannot fit in memory."""
    from taskspace_fsmc import resources

    spec = getattr(objective, "spec", None)
    if spec is None or not isinstance(population, int):
        return
    resources.check_tuning(population, len(bounds.low), spec.plant_samples,
                           spec.settings.n_steps, len(spec.axes or "xyz"))


def _last(history: Any) -> float:
    return float(history[-1]) if len(history) else math.nan


def _progress_bar(budget: int, journal: Checkpoint | None):
    from tqdm import tqdm

    bar = tqdm(total=budget, desc="tune", unit="eval",
               initial=journal.nfev if journal is not None else 0)
    if journal is not None and journal.entries:
        bar.set_postfix(best=f"{min(e.cost for e in journal.entries):.4g}")
    return bar


def run_settings(objective: TuningObjective, bounds: StabilityBounds, *, budget: int,
                 population: int, seed: int, x0: np.ndarray | None,
                 optimizer: Optimizer | str = samba,
                 optimizer_options: dict | None = None) -> dict:
    """What a run's result depends on, as the checkpoint records it (executors excluded).

    The default optimizer's options keep their historical key ``samba_options``, so the
    checkpoints of earlier runs still resume.
    """
    from taskspace_fsmc import __version__

    kind = f"{type(objective).__module__}.{type(objective).__qualname__}"
    optimizer = resolve_optimizer(optimizer)[1]
    options = describe(optimizer_options or {})
    settings: dict[str, Any] = {
        "package_version": __version__,
        "objective": {"type": kind, **{k: describe(v) for k, v in sorted(vars(objective).items())
                                       if k != "key" and not k.startswith("_")}},
        "search_box": describe({"low": bounds.low, "high": bounds.high}),
        "budget": budget, "population": population, "seed": seed,
        "start": describe(x0),
    }
    if optimizer is samba:
        settings["samba_options"] = options
    else:
        settings["optimizer"] = f"{optimizer.__module__}.{optimizer.__qualname__}"
        settings["optimizer_options"] = options
    return normalised(settings)


def _rows(state: Checkpoint) -> list[np.ndarray]:
    return [x for b in state.batches for x in b]


def _journaled_evaluation(state: Checkpoint, x: np.ndarray) -> Evaluation | None:
    """The journal's evaluation of the point ``x`` (bit for bit), or None."""
    for row, e in zip(_rows(state), state.entries, strict=True):
        if row.tobytes() == x.tobytes():
            return e
    return None


def _failure_records(state: Checkpoint) -> list[FailureRecord]:
    return [FailureRecord(i + 1, x.tolist(), e.cost, e.failure)
            for i, (x, e) in enumerate(zip(_rows(state), state.entries, strict=True))
            if e.failure is not None]


def _failures_text(records: list[FailureRecord]) -> str:
    return "".join(json.dumps(asdict(f)) + "\n" for f in records)


def write_tuning_outputs(result: TuningResult, out_dir: str | Path) -> dict[str, Path]:
    """best_gains.json, iterations.jsonl and failures.jsonl in out_dir.

    Figures are not the tuner's job: the command line and the paper's report draw the
    convergence from ``result.iterations`` (taskspace_fsmc.viz.tuning_figures).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return {
        "best_gains": atomic_write_json(out / "best_gains.json", result.best_gains_json()),
        "iterations": atomic_write_text(out / "iterations.jsonl", "".join(
            json.dumps(asdict(r)) + "\n" for r in result.iterations)),
        "failures": atomic_write_text(out / "failures.jsonl",
                                      _failures_text(result.failed_evaluations)),
    }
