"""A Pareto front of tracking error, effort and chattering, from a sweep of scalarisations.

The three objectives of a gain set are those every rollout already measures (see
:class:`~taskspace_fsmc.tuning.Evaluation`): the MRSE (m), the RMS torque (N m, mean over the
joints) and the chattering index (N m, mean over the joints: the sum divided by the joint
count, so the same front as the sum).

The front is searched by K scalarisations of one shared budget, each a SAMBA run of
``budget // K`` rollouts through :func:`~taskspace_fsmc.tuning.tune` (so executors, progress
and checkpoints apply): the first is the objective's own cost (the "default cost"), the others
add to it a torque and a chattering term whose weights, relative to the start gains' values,
lie on a golden-ratio lattice over a log-spaced square, so that K runs spread over the
surface of a three-objective front rather than along one line. Every evaluated point of
every run is kept (not only each run's best); the front is the non-dominated set among them.

With a ``log_dir`` each scalarisation keeps its own checkpoint in ``DIR/scalarisation-K``
and a union journal of every evaluation so far is kept in ``DIR/checkpoint.npz``; resuming
replays the finished runs from their checkpoints and continues the interrupted one.
"""

from __future__ import annotations

import copy
import math
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.io import atomic_write_json
from taskspace_fsmc.tuning.checkpoint import (
    Checkpoint,
    Evaluation,
    check_settings,
    checkpoint_path,
    normalised,
    read_checkpoint,
)
from taskspace_fsmc.tuning.problem import CostWeights, StabilityBounds, TuningObjective
from taskspace_fsmc.tuning.run import TuningResult, tune

#: the objectives, in the order of the arrays below
OBJECTIVES = ("mrse_m", "rms_torque_Nm", "chattering_Nm")
#: the relative weights of the torque and chattering terms span [low, high] (log-spaced)
DEFAULT_SPAN = (1e-3, 10.0)
DEFAULT_RUNS = 6
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def non_dominated(points: np.ndarray) -> np.ndarray:
    """The mask of the rows of ``points`` (n x m, all minimised) that no other row dominates.

    Row j dominates row i when it is no worse in every column and better in one. Equal rows
    do not dominate one another, so duplicates of a front point all stay on it. O(n^2 m),
    in blocks of rows to bound the memory.
    """
    P = np.asarray(points, dtype=float)
    if P.ndim != 2:
        raise InvalidParameterError(f"points must be a 2-D array (n x m), got shape {P.shape}")
    if not np.all(np.isfinite(P)):
        raise InvalidParameterError("points must be finite (leave failed rollouts out)")
    keep = np.ones(len(P), dtype=bool)
    block = max(1, 2_000_000 // max(1, len(P) * max(1, P.shape[1])))
    for a in range(0, len(P), block):
        rows = P[a:a + block, None, :]  # (b, 1, m) against every point (1, n, m)
        no_worse = np.all(P[None, :, :] <= rows, axis=2)
        better = np.any(P[None, :, :] < rows, axis=2)
        keep[a:a + block] = ~np.any(no_worse & better, axis=1)
    return keep


@dataclass(frozen=True)
class Scalarisation:
    """One run of the sweep: the base cost plus relative torque and chattering terms.

    ``torque`` and ``chattering`` are relative weights: 1 makes the term as large as the MRSE
    term at the start gains. ``weights`` are the absolute ones the run's objective uses.
    """

    index: int
    torque: float
    chattering: float
    weights: CostWeights

    def to_dict(self) -> dict[str, Any]:
        return {"index": self.index, "relative_torque_weight": self.torque,
                "relative_chattering_weight": self.chattering,
                "weights": self.weights.__dict__}


def scalarisations(runs: int, base: CostWeights, reference: Evaluation,
                   span: tuple[float, float] = DEFAULT_SPAN) -> list[Scalarisation]:
    """``runs`` scalarisations: the base cost first, then a golden-ratio lattice of relative
    (torque, chattering) weights over ``span`` x ``span``, log-spaced.

    The absolute weights are scaled by the ``reference`` (start) evaluation: weight =
    relative * MRSE / value, with a value floored at 1e-3 of the RMS torque so that a start
    free of chattering does not make its weight unbounded.
    """
    if not (isinstance(runs, int) and runs >= 2):
        raise InvalidParameterError(f"a Pareto sweep needs at least 2 scalarisations, got "
                                    f"{runs!r}")
    low, high = span
    if not 0 < low < high < math.inf:
        raise InvalidParameterError(f"span must satisfy 0 < low < high < inf, got {span}")
    if reference.mrse_m is None or reference.rms_torque_Nm is None:
        raise InvalidParameterError(
            f"the start gains' rollout failed ({reference.failure}), so the objectives have "
            "no scale; start from gains that track the reference")
    mrse = reference.mrse_m * base.mrse
    torque_scale = max(reference.rms_torque_Nm, 1e-12)
    chatter_scale = max(reference.chattering_Nm or 0.0, 1e-3 * torque_scale)
    out = [Scalarisation(0, 0.0, 0.0, base)]
    lo, hi = math.log10(low), math.log10(high)
    for i in range(runs - 1):
        u = (i + 0.5) / (runs - 1)
        v = (0.5 + i * _GOLDEN) % 1.0
        a, b = 10 ** (lo + (hi - lo) * u), 10 ** (lo + (hi - lo) * v)
        weights = replace(base, rms_torque=base.rms_torque + a * mrse / torque_scale,
                          chattering=base.chattering + b * mrse / chatter_scale)
        out.append(Scalarisation(i + 1, a, b, weights))
    return out


@dataclass(frozen=True)
class ParetoPoint:
    """One evaluated gain set: its decision vector, gains and three objectives."""

    x: list[float]
    gains: dict
    mrse_m: float
    rms_torque_Nm: float
    chattering_Nm: float
    scalarisation: int
    evaluation: int  # its number within its scalarisation's run, from 1

    @property
    def objectives(self) -> tuple[float, float, float]:
        return self.mrse_m, self.rms_torque_Nm, self.chattering_Nm


@dataclass(frozen=True)
class ParetoResult:
    """Every evaluated point, the non-dominated ones, and the marked gains.

    Attributes:
        points: every finished evaluation of every run (failed rollouts are counted in
            ``failures`` and left out: they have no objectives).
        front: indices into ``points`` of the non-dominated ones.
        runs: the TuningResult of each scalarisation, in order.
        marks: name -> ParetoPoint-like dict of gains evaluated through the same objective
            (e.g. the paper's tables, or the start gains); scalarisation -1.
        default_choice: index into ``points`` of the default cost's (scalarisation 0's) best.
    """

    points: list[ParetoPoint]
    front: list[int]
    scalarisations: list[Scalarisation]
    runs: list[TuningResult]
    marks: dict[str, ParetoPoint]
    default_choice: int | None
    budget: int
    failures: int
    parameter_names: list[str] = field(default_factory=list)

    def objectives(self) -> np.ndarray:
        return np.array([p.objectives for p in self.points], dtype=float).reshape(-1, 3)

    def front_points(self) -> list[ParetoPoint]:
        return [self.points[i] for i in self.front]

    def document(self) -> dict[str, Any]:
        """pareto.json: the front (gains, objectives, which scalarisation found it), the
        scalarisations, the marks and the default cost's choice."""
        def row(p: ParetoPoint) -> dict[str, Any]:
            return {"gains": p.gains, "mrse_m": p.mrse_m, "rms_torque_Nm": p.rms_torque_Nm,
                    "chattering_Nm": p.chattering_Nm, "scalarisation": p.scalarisation,
                    "evaluation": p.evaluation}

        choice = None if self.default_choice is None else self.points[self.default_choice]
        return {
            "objectives": {"mrse_m": "MRSE (m)", "rms_torque_Nm": "RMS torque, mean over the "
                           "joints (N m)", "chattering_Nm": "chattering index, mean over the "
                           "joints (N m)"},
            "budget": self.budget, "evaluated": len(self.points), "failed": self.failures,
            "front_size": len(self.front),
            "scalarisations": [s.to_dict() for s in self.scalarisations],
            "front": [row(self.points[i]) for i in self.front],
            "default_choice": None if choice is None else {
                **row(choice), "on_front": self.default_choice in self.front},
            "marks": {name: {**row(p), "dominated_by_front": _dominated(p, self.front_points())}
                      for name, p in self.marks.items()},
        }

    def points_document(self) -> dict[str, Any]:
        """pareto_points.json: every evaluated point's scalarisation and objectives."""
        return {"parameter_names": self.parameter_names,
                "columns": ["scalarisation", "evaluation", *OBJECTIVES, "x"],
                "rows": [[p.scalarisation, p.evaluation, *p.objectives, p.x]
                         for p in self.points]}


def _dominated(p: ParetoPoint, front: list[ParetoPoint]) -> bool:
    a = np.array(p.objectives)
    return any(np.all(np.array(q.objectives) <= a) and np.any(np.array(q.objectives) < a)
               for q in front)


def minimum_budget(runs: int, population: int) -> int:
    """The smallest shared budget: each scalarisation gets its swarm and one more swarm."""
    return runs * 2 * population


def check_budget(runs: int, budget: int, population: int, runs_name: str = "runs",
                 budget_name: str = "budget") -> None:
    """InvalidParameterError, in one line, unless ``budget`` pays for ``runs`` SAMBA runs."""
    if not (isinstance(runs, int) and runs >= 2):
        raise InvalidParameterError(f"{runs_name} needs at least 2 scalarisations, got "
                                    f"{runs!r}")
    if budget < minimum_budget(runs, population):
        raise InvalidParameterError(
            f"{budget_name} {budget} shared by {runs} scalarisations ({runs_name} {runs}) "
            f"leaves {budget // runs} rollouts per SAMBA run, under twice the population "
            f"({2 * population}); give {budget_name} >= {minimum_budget(runs, population)} "
            f"or fewer scalarisations")


def pareto_front(objective: TuningObjective, bounds: StabilityBounds, *, runs: int = DEFAULT_RUNS,
                 budget: int = 1200, population: int = 20, seed: int = 0, start: Any = None,
                 marks: dict[str, Any] | None = None, span: tuple[float, float] = DEFAULT_SPAN,
                 executor: Any = None, progress: bool = False, log_dir: str | Path | None = None,
                 resume_from: str | Path | None = None, threads: int | None = None,
                 log=None, optimizer: Any = "samba") -> ParetoResult:
    """The non-dominated (MRSE, RMS torque, chattering) set of ``runs`` optimizer runs
    (SAMBA by default; ``optimizer`` as :func:`~taskspace_fsmc.tuning.run.tune` takes it).

    Args:
        objective: the tuning objective; its weights are the default cost (scalarisation 0).
        bounds: the search box, shared by every run.
        runs: scalarisations (K); each gets ``budget // runs`` rollouts and seed ``seed + k``.
        start: gains the runs start from and the objectives are scaled by (default: the
            box's centre).
        marks: name -> gains to evaluate through the same objective and show on the front
            (rollouts beyond ``budget``).
        log_dir, resume_from: as :func:`~taskspace_fsmc.tuning.tune` takes them, per run in
            ``DIR/scalarisation-K``; ``resume_from`` must hold this sweep's union journal.
        log: a callable given one line per run (default: silent).

    Raises:
        CheckpointNotFoundError, CheckpointMismatchError: ``resume_from`` holds no journal,
            or one of another run (a single tune run's, or a sweep with other settings).
        InvalidParameterError: fewer than 2 runs, or a budget below
            :func:`minimum_budget` (every run needs its swarm and one more).
    """
    check_budget(runs, budget, population)
    p = objective.parameterization
    x_start = (np.clip(p.encode(start), bounds.low, bounds.high) if start is not None
               else (bounds.low + bounds.high) / 2)
    reference = objective.evaluate(x_start)
    sweep = scalarisations(runs, objective.weights, reference, span)
    given = log_dir if log_dir is not None else resume_from
    temporary = None
    if given is None:  # the runs still journal: the points are read from their journals
        temporary = tempfile.TemporaryDirectory(prefix="pareto-")
        given = temporary.name
    folder = Path(given)
    union = Checkpoint(settings=normalised({"pareto": {
        "runs": runs, "budget": budget, "seed": seed, "population": population,
        "span": list(span)}}))
    if resume_from is not None:  # the folder's journal must be of this very sweep
        check_settings(read_checkpoint(resume_from), union.settings, resume_from)
    else:  # a new sweep: an earlier one's runs in this folder are not ours
        for s in sweep:
            checkpoint_path(folder / f"scalarisation-{s.index}").unlink(missing_ok=True)
    _write_union(union, folder, 0, runs)
    results: list[TuningResult] = []
    try:
        for s in sweep:
            sub = folder / f"scalarisation-{s.index}"
            resume = (sub if resume_from is not None and checkpoint_path(sub).is_file()
                      else None)
            obj = copy.copy(objective)  # a copy shares the built models and plans
            obj.weights = s.weights
            results.append(tune(obj, bounds, budget=budget // runs, population=population,
                                seed=seed + s.index, executor=executor,
                                start=p.decode(x_start), progress=progress, log_dir=sub,
                                resume_from=resume, threads=threads, optimizer=optimizer))
            _write_union(union, folder, len(results), runs)
            if log is not None:
                r = results[-1]
                log(f"  scalarisation {s.index} (torque x{s.torque:.3g}, chattering "
                    f"x{s.chattering:.3g}): {r.nfev} rollouts, best cost {r.cost:.4g}")
        points, failures = _points(folder, sweep, p)
    except BaseException:
        _write_union(union, folder, len(results), runs)  # what the message on Ctrl-C counts
        raise
    finally:
        if temporary is not None:
            temporary.cleanup()
    front = np.flatnonzero(non_dominated(np.array([q.objectives for q in points])
                                         .reshape(-1, 3))).tolist() if points else []
    best = results[0].evaluation  # the journal's own entry: its values match bit for bit
    choice = next((i for i, q in enumerate(points) if q.scalarisation == 0
                   and q.objectives == (best.mrse_m, best.rms_torque_Nm, best.chattering_Nm)),
                  None)
    marked = {name: _mark(objective, p, gains) for name, gains in (marks or {}).items()}
    return ParetoResult(points, front, sweep, results,
                        {k: v for k, v in marked.items() if v is not None}, choice, budget,
                        failures, p.names())


def _write_union(union: Checkpoint, folder: Path, done: int, runs: int) -> None:
    """DIR/checkpoint.npz: every journaled evaluation of every run so far."""
    union.batches, union.entries = [], []
    for k in range(runs):
        sub = folder / f"scalarisation-{k}"
        if checkpoint_path(sub).is_file():
            part = read_checkpoint(sub)
            union.batches += part.batches
            union.entries += part.entries
    union.finished = done == runs
    union.message = f"{done} of {runs} scalarisations finished"
    union.write(folder)


def _points(folder: Path, sweep: list[Scalarisation], p) -> tuple[list[ParetoPoint], int]:
    points, failures = [], 0
    for s in sweep:
        journal = read_checkpoint(folder / f"scalarisation-{s.index}")
        rows = [x for b in journal.batches for x in b]
        for n, (x, e) in enumerate(zip(rows, journal.entries, strict=True), start=1):
            if e.failure is not None or e.mrse_m is None or e.rms_torque_Nm is None \
                    or e.chattering_Nm is None:
                failures += 1
                continue
            points.append(ParetoPoint(x.tolist(), p.decode(x).to_dict(), e.mrse_m,
                                      e.rms_torque_Nm, e.chattering_Nm, s.index, n))
    return points, failures


def _mark(objective: TuningObjective, p, gains: Any) -> ParetoPoint | None:
    """``gains`` evaluated through ``objective`` (None if their rollout fails)."""
    x = np.asarray(p.encode(gains), dtype=float)
    e = objective.evaluate(x)
    if e.mrse_m is None or e.rms_torque_Nm is None or e.chattering_Nm is None:
        return None
    return ParetoPoint(x.tolist(), gains.to_dict(), e.mrse_m, e.rms_torque_Nm, e.chattering_Nm,
                       -1, 0)


def write_pareto_outputs(result: ParetoResult, out_dir: str | Path) -> dict[str, Path]:
    """pareto.json (the front) and pareto_points.json (every evaluated point), atomically."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return {"pareto": atomic_write_json(out / "pareto.json", result.document()),
            "points": atomic_write_json(out / "pareto_points.json", result.points_document())}
