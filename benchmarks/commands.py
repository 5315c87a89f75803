"""The user's commands end to end, against the baselines of issue 18, measured in one run.

Rows (all timed on this machine, in this run, so the ratios hold for its load at that time):

- ``simulate ARM``: ``taskspace-fsmc simulate --robot ARM --duration T --out DIR`` run as a
  subprocess (``python -m taskspace_fsmc.cli``: imports, the run, metrics.json,
  timeseries.npz and the figures included), against benchmarks/rollout.py's
  ``baseline_loop`` (the idiomatic Python loop) over the same experiment: the same arm,
  estimate, start, reference, disturbance and gains, for the same T seconds. Ratio:
  baseline / measured (target: at least 10 on two_link, 5 on Panda; the issue states none
  for UR5, Panda's is used). A second line: the same command with ``--no-figures`` (the
  imports, the run, metrics.json and timeseries.npz), as a fraction of the whole.
- ``python engine ARM``: ``simulate(..., engine="python")`` per 1 ms step against the same
  idiomatic loop per step, on benchmarks/rollout.py's FSMC scenarios. Ratio: measured /
  baseline (target at most 1). On a redundant arm (UR5, Panda) a second line: against the
  same loop with the textbook null-space posture term, which the engine's controller has
  there and the textbook loop has not (the same control work).
- ``tune --budget N``: ``taskspace-fsmc tune --budget N`` on the paper's arm (its Step 3
  scenario, 10 s rollouts at 1 kHz) as a subprocess, against the compiled batch floor: N
  times the per-rollout cost of ``RolloutPlan.run`` of one population (20 rollouts of the
  same scenario) on 2 threads. Ratio: measured / floor (target at most 1.3). A second line
  splits the overhead: the SAMBA loop's own wall time (tuning.json) against the rest
  (imports, the stability bounds, writing the outputs).
- ``--help``: ``taskspace-fsmc [COMMAND] --help`` as a subprocess, best of 3; baseline: the
  bare interpreter's start (``python -c pass``). Ratio: measured / 0.3 s (target at most 1).

    python -m benchmarks.commands            # the issue's sizes: 60 s runs, tune --budget 1000
    python -m benchmarks.commands --quick    # 10 s runs, tune --budget 60: about a minute
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path

import numpy as np

import taskspace_fsmc as tf
from benchmarks.rollout import baseline_loop, scenarios
from taskspace_fsmc import experiment
from taskspace_fsmc.controllers import FSMCGains
from taskspace_fsmc.paper import arm as paper
from taskspace_fsmc.paper.scenario import PaperScenario, paper_rollout_spec
from taskspace_fsmc.simulation import compiled as kernel
from taskspace_fsmc.tuning import FSMCParameterization, TuningObjective

CLI = [sys.executable, "-m", "taskspace_fsmc.cli"]
SUBCOMMANDS = ("reproduce", "simulate", "tune", "plot", "inspect")
#: the issue's speed-up targets of simulate (baseline / measured)
SIMULATE_TARGETS = {"two_link": 10.0, "ur5": 5.0, "panda": 5.0}
POPULATION = 20
HELP_LIMIT_S = 0.3


@dataclass
class Row:
    target: str
    measured: str
    baseline: str
    ratio: float
    met: bool


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def run_cli(args: list[str]) -> float:
    """Wall seconds of one CLI call as a subprocess (which must succeed)."""
    start = time.perf_counter()
    done = subprocess.run(CLI + args, capture_output=True, text=True, env=os.environ.copy())
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed ({done.returncode}):\n{done.stderr}")
    return wall


def idiomatic_experiment(arm: str, duration: float) -> float:
    """Wall seconds of the idiomatic loop over simulate's default experiment on ``arm``."""
    spec = experiment.ExperimentSpec(robot=arm, duration_s=duration,
                                     settling_window_s=min(1.0, duration / 2))
    setup = experiment.prepare(spec)
    plant, estimate = setup.plant, setup.estimate
    disturbance = experiment.build_disturbance(setup.spec, plant)
    return timed(lambda: baseline_loop(plant.model, estimate.model, plant.frame, plant.rows,
                                       setup.gains, True, setup.reference, disturbance,
                                       setup.start.q, duration))


def simulate_rows(duration: float, work: Path, arms: list[str], repeat: int) -> list[Row]:
    """The simulate rows; each time the best of ``repeat``, command and baseline alternating
    (the same treatment for both, so a busy moment of the machine hits neither alone)."""
    rows = []
    for arm in arms:
        target = SIMULATE_TARGETS[arm]
        words = ["simulate", "--robot", arm, "--duration", f"{duration:g}",
                 "--out", str(work / f"simulate-{arm}")]
        walls, bares, bases = [], [], []
        for _ in range(repeat):
            walls.append(run_cli(words))
            bares.append(run_cli([*words, "--no-figures"]))
            bases.append(idiomatic_experiment(arm, duration))
        wall, bare, base = min(walls), min(bares), min(bases)
        rows.append(Row(f"simulate {arm} {duration:g} s: >= {target:g}x faster",
                        f"{wall:.2f} s", f"{base:.2f} s", base / wall, base / wall >= target))
        rows.append(Row("  the same with --no-figures (share of the above)", f"{bare:.2f} s",
                        "-", bare / wall, True))
    return rows


def python_engine_rows(duration: float) -> list[Row]:
    rows = []
    settings = tf.SimulationSettings(duration_s=duration)
    for name, plant, est, q0, ref, dist, gains in scenarios():
        g = gains["fsmc"]
        ctrl = tf.FuzzySlidingModeController(est, g)
        steps = settings.n_steps
        py = timed(partial(tf.simulate, plant, ctrl, ref, dist, q0=q0, engine="python",
                           settings=settings)) / steps
        base = timed(partial(baseline_loop, plant.model, est.model, plant.frame, plant.rows, g,
                             True, ref, dist, q0, duration)) / steps
        rows.append(Row(f"python engine {name}: per step <= idiomatic",
                        f"{py * 1e6:.0f} us", f"{base * 1e6:.0f} us", py / base, py <= base))
        if est.is_redundant:  # the engine's controller has a null-space term there
            null = timed(partial(baseline_loop, plant.model, est.model, plant.frame,
                                 plant.rows, g, True, ref, dist, q0, duration,
                                 null_space=True)) / steps
            rows.append(Row("  against the loop with a textbook null-space term",
                            f"{py * 1e6:.0f} us", f"{null * 1e6:.0f} us", py / null,
                            py <= null))
    return rows


def batch_floor_per_rollout() -> tuple[float, float]:
    """Seconds per rollout of one population of tune's own compiled plan on 2 threads, and
    on 1 thread (their ratio says whether both cores were free).

    The plan is the one ``tune`` runs on the paper's arm (Step 3's scenario, the effort
    clip), its gains Table III's with K spread over +-20 %.
    """
    spec = paper_rollout_spec(PaperScenario(), "challenging")
    objective = TuningObjective(spec, FSMCParameterization(2))
    (plan,) = objective._plans()  # the tuner's plan, sampled once as in tune
    gains = FSMCGains(**paper.TABLE_III)
    batch = [replace(gains, K=np.asarray(gains.K) * f)
             for f in np.linspace(0.8, 1.2, POPULATION)]
    two = min(timed(lambda: plan.run(batch, threads=2)) for _ in range(2)) / POPULATION
    one = timed(lambda: plan.run(batch[:4], threads=1)) / 4
    return two, one


def tune_rows(budget: int, work: Path) -> list[Row]:
    out = work / "tune"
    wall = run_cli(["tune", "--budget", str(budget), "--out", str(out), "--no-progress"])
    loop = json.loads((out / "tuning.json").read_text())["wall_time_s"]
    nfev = json.loads((out / "tuning.json").read_text())["nfev"]
    rollout_s = PaperScenario().duration_s
    per_rollout, per_rollout_1 = batch_floor_per_rollout()
    floor = budget * per_rollout
    return [
        Row(f"tune --budget {budget} (paper arm, {rollout_s:g} s): <= 1.3x the batch floor",
            f"{wall:.2f} s", f"{floor:.2f} s", wall / floor, wall / floor <= 1.3),
        Row(f"  of which the SAMBA loop ({nfev} rollouts)", f"{loop:.2f} s", f"{floor:.2f} s",
            loop / floor, True),
        Row("  and the rest (imports, stability bounds, outputs)", f"{wall - loop:.2f} s", "-",
            (wall - loop) / floor, True),
        Row("  floor per rollout, 1 thread / 2 threads (2: both cores free)",
            f"{per_rollout_1 * 1e3:.0f} ms", f"{per_rollout * 1e3:.0f} ms",
            per_rollout_1 / per_rollout, True),
    ]


def help_rows() -> list[Row]:
    interpreter = min(timed(lambda: subprocess.run([sys.executable, "-c", "pass"], check=True))
                      for _ in range(3))
    rows = []
    for words in ([], *([c] for c in SUBCOMMANDS)):
        wall = min(run_cli([*words, "--help"]) for _ in range(3))
        rows.append(Row(f"{' '.join(['taskspace-fsmc', *words, '--help'])}: < 0.3 s",
                        f"{wall:.3f} s", f"{interpreter:.3f} s", wall / HELP_LIMIT_S,
                        wall < HELP_LIMIT_S))
    return rows


def print_table(rows: list[Row]) -> None:
    width = max(len(r.target) for r in rows)
    header = f"{'target':{width}s} {'measured':>10s} {'baseline':>10s} {'ratio':>7s} met"
    print(header)
    print("-" * len(header))
    for r in rows:
        met = ("yes" if r.met else "no") if not r.target.startswith("  ") else ""
        print(f"{r.target:{width}s} {r.measured:>10s} {r.baseline:>10s} {r.ratio:7.2f} {met}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="smaller sizes (10 s simulate runs, 0.5 s engine runs, tune "
                             "--budget 60): about a minute")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated s of the simulate rows (default 60, quick 10)")
    parser.add_argument("--engine-duration", type=float, default=None,
                        help="simulated s of the Python engine rows (default 2, quick 0.5)")
    parser.add_argument("--budget", type=int, default=None,
                        help="tune's rollouts (default 1000, quick 60)")
    parser.add_argument("--only", default="simulate,engine,tune,help",
                        help="comma-separated groups to run (default all)")
    parser.add_argument("--repeat", type=int, default=2,
                        help="simulate rows: best of this many runs of each (default 2)")
    parser.add_argument("--arms", default=",".join(SIMULATE_TARGETS),
                        help="arms of the simulate rows (default two_link,ur5,panda)")
    args = parser.parse_args(argv)
    if not kernel.available():
        raise SystemExit(f"the compiled kernel is not built: {kernel.IMPORT_ERROR}")
    duration = args.duration or (10.0 if args.quick else 60.0)
    engine_duration = args.engine_duration or (0.5 if args.quick else 2.0)
    budget = args.budget or (60 if args.quick else 1000)
    groups = set(args.only.split(","))
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="bench-commands-") as tmp:
        work = Path(tmp)
        if "simulate" in groups:
            rows += simulate_rows(duration, work, args.arms.split(","), args.repeat)
        if "engine" in groups:
            rows += python_engine_rows(engine_duration)
        if "tune" in groups:
            rows += tune_rows(budget, work)
        if "help" in groups:
            rows += help_rows()
    print("ratio: simulate baseline/measured; python engine, tune and --help measured/"
          "(baseline or limit)")
    print_table(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
