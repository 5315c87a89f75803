"""Command line: ``taskspace-fsmc reproduce | simulate | tune | inspect``.

User errors (bad arguments, unknown robots or frames, bad numbers) print one line and exit 2;
no traceback.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

from taskspace_fsmc.controllers import CONTROLLERS, FuzzySlidingModeController
from taskspace_fsmc.errors import TaskspaceFsmcError

EXIT_USER_ERROR = 2
#: Step 3's SAMBA budget in reproduce (rollouts per tuning run), with and without the
#: compiled kernel: both fit the two-minute target on two cores
DEFAULT_REPRODUCE_BUDGET = {"compiled": 400, "python": 40}


class UserError(Exception):
    """A bad command-line value, reported in one line."""


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every option's help ends with its default, unless the help already says it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if action.required and "required" not in text:
            return f"{text} (required)"
        if ("default" in text.lower() or action.default is None or action.default is False
                or action.default is argparse.SUPPRESS):
            return text
        if action.option_strings or action.nargs in (argparse.OPTIONAL, argparse.ZERO_OR_MORE):
            return f"{text} (default: %(default)s)"
        return text


#: a value that starts like a negative number: -0.3, -.5, -1e-3, -0.3,1.2
_NEGATIVE_VALUE = re.compile(r"^-(\d|\.\d)")


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad argument in one line instead of usage plus message, shows
    defaults in --help, and takes negative values after an option (``--q -0.3,1.2``)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", DefaultsHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # noqa: D102
        raise UserError(f"{self.prog}: {message} (see --help)")

    def parse_known_args(self, args=None, namespace=None):  # noqa: D102
        return super().parse_known_args(self._join_negative_values(args), namespace)

    def _join_negative_values(self, args):
        """``--opt -0.3,1.2`` -> ``--opt=-0.3,1.2`` for options that take one value.

        argparse reads a token that starts with '-' and is not a plain number (a
        comma-separated vector is not) as an option, so ``--q -0.3,1.2`` failed with
        "expected one argument"; joining the two is what ``--q=-0.3,1.2`` always did.
        """
        if args is None:
            args = sys.argv[1:]
        args = list(args)
        out, i = [], 0
        while i < len(args):
            token = args[i]
            action = self._option_string_actions.get(token) if isinstance(token, str) else None
            if (action is not None and action.nargs is None and i + 1 < len(args)
                    and isinstance(args[i + 1], str) and _NEGATIVE_VALUE.match(args[i + 1])):
                out.append(f"{token}={args[i + 1]}")
                i += 2
                continue
            if token == "--":
                out.extend(args[i:])
                break
            out.append(token)
            i += 1
        return out


def _floats(text: str) -> np.ndarray:
    try:
        values = np.array([float(v) for v in text.split(",") if v.strip() != ""])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers like 0.5,1.2, got {text!r}") from None
    if values.size == 0 or not np.all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"expected finite comma-separated numbers, got {text!r}")
    return values


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="taskspace-fsmc",
        description="Robust task-space control of robot arms: SMC, fuzzy SMC, SAMBA tuning.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    sub.required = True

    rep = sub.add_parser("reproduce", help="run the paper's three simulation steps",
                         description="Run Steps 1-3 of the paper on its two-link arm and write "
                                     "metrics.json, report.md, report.html, the figures and "
                                     "one HTML animation per step into --out. Takes about two "
                                     "minutes on two cores with the default budget.")
    rep.add_argument("--out", required=True, type=Path, metavar="DIR",
                     help="output folder (created; files in it are replaced)")
    rep.add_argument("--progress", action="store_true", help="show a progress bar per run")
    rep.add_argument("--duration", type=float, default=None, metavar="SECONDS",
                     help="simulated seconds per step, > the 1 s settling window (default: "
                          "the scenario's 10 s)")
    rep.add_argument("--budget", type=int, default=None,
                     help="SAMBA rollouts per tuning run in Step 3 (default: "
                          f"{DEFAULT_REPRODUCE_BUDGET['compiled']} with the compiled kernel, "
                          f"{DEFAULT_REPRODUCE_BUDGET['python']} without); 0 keeps the paper's "
                          "Table III gains")
    rep.add_argument("--population", type=int, default=20, help="SAMBA bats, >= 4")
    rep.add_argument("--seed", type=int, default=0, help="SAMBA's random seed")
    rep.add_argument("--workers", type=int, default=None,
                     help="worker processes for tuning (default: one per core)")

    sim = sub.add_parser(
        "simulate", help="closed-loop simulation of any arm",
        description="Simulate a task-space controller on any arm. Every option has a default: "
                    "a 10 cm circle starting at the end-effector's home position, gains from "
                    "the task-space inertia, link masses of the estimate 10 % too heavy (unless "
                    "the robot ships an estimate), 5 N "
                    "on each position axis. Writes metrics.json, the figures (PNG) and "
                    "figures.md (their captions) into --out. Vectors are comma-separated, "
                    "negative values welcome: --q0 -0.3,1.2.")
    sim.add_argument("--robot", default="two_link",
                     help="robots/ name (two_link, ...), URDF path, or example-robot-data arm "
                          "(ur5, panda, xarm7, ...); default two_link")
    sim.add_argument("--frame", default=None, help="end-effector frame (default: the robot's)")
    sim.add_argument("--task", default=None,
                     help="position, pose, or task axes from x,y,z,rx,ry,rz like x,z,rz "
                          "(default: the robot's position axes)")
    sim.add_argument("--trajectory", default="circle",
                     help="circle, point-to-point, or a CSV file with a header: t (s), then "
                          "one column per position axis of the task (m), e.g. "
                          "examples/circle_xz.csv")
    sim.add_argument("--plant", default="pinocchio", choices=("pinocchio", "mujoco"),
                     help="what integrates the true arm: ours (pinocchio, default) or the same "
                          "URDF compiled by MuJoCo (needs pip install 'taskspace-fsmc[mujoco]')")
    sim.add_argument("--mujoco-ideal", action="store_true",
                     help="with --plant mujoco: no joint ranges, damping or torque saturation "
                          "(the ideal arm our plant integrates)")
    sim.add_argument("--controller", default=FuzzySlidingModeController.name,
                     choices=list(CONTROLLERS),
                     help="control law: " + ", ".join(CONTROLLERS) + " (default "
                          f"{FuzzySlidingModeController.name})")
    sim.add_argument("--gains", type=Path, default=None, metavar="FILE",
                     help='JSON gains file: {"controller": "fsmc", "gains": {"lam": [...], '
                          '"K": [...], "A": [[...]], "gamma1": g, "gamma2": g}}, one value per '
                          "task axis, e.g. tune's best_gains.json or examples/gains_two_link."
                          "json (default: derived from the task-space inertia)")
    sim.add_argument("--uncertainty", type=Path, default=None, metavar="FILE",
                     help='JSON {"model": {mass_scale, com_shift_m, length_scale, payload_kg, '
                          '...}, "plant": {viscous, coulomb, position_noise_m, delay_steps, '
                          '...}}, e.g. examples/unc.json (default: the robot\'s shipped '
                          "estimate, else link masses x 1.1)")
    sim.add_argument("--disturbance", default="constant", choices=["constant", "challenging",
                                                                   "none"],
                     help="constant: 5 N on every position axis; challenging: the paper's "
                          "Step 3 profile (steps, a 0.5 Hz sinusoid, an 8 Hz burst); none")
    sim.add_argument("--radius", type=float, default=0.1, metavar="M",
                     help="circle radius (m)")
    sim.add_argument("--duration", type=float, default=6.0, metavar="SECONDS",
                     help="simulated seconds")
    sim.add_argument("--dt", type=float, default=1e-3, metavar="SECONDS",
                     help="control period (s)")
    sim.add_argument("--q0", type=_floats, default=None, metavar="Q1,Q2,...",
                     help="start configuration, comma-separated, one value per joint "
                          "coordinate (rad or m), e.g. --q0 -0.3,1.2 (default: the robot's "
                          "home)")
    sim.add_argument("--out", required=True, type=Path, metavar="DIR",
                     help="output folder (created)")
    sim.add_argument("--progress", action="store_true", help="show a progress bar")
    sim.add_argument("--no-reference-check", action="store_true",
                     help="skip the check, before the run, that the trajectory stays within "
                          "the arm's reach and away from singularities")
    sim.add_argument("--html", type=Path, default=None, metavar="PATH",
                     help="also write the run as a self-contained HTML animation (opens from "
                          "file://, no server; play/pause, scrubber, time and error readout) "
                          "(default: none)")

    tun = sub.add_parser(
        "tune", help="tune an FSMC with SAMBA",
        description="Tune lambda, K, A, gamma1, gamma2 of an FSMC with SAMBA inside the box the "
                    "stability conditions allow. two_link tunes on the paper's scenario (Step "
                    "3's disturbance); any other arm on simulate's default experiment. Writes "
                    "best_gains.json (for simulate --gains), iterations.jsonl, failures.jsonl, "
                    "convergence.png, and a checkpoint after every batch: an interrupted run "
                    "(Ctrl-C, kill -9, a lost machine) continues with --resume DIR and ends "
                    "with the result of an uninterrupted one.")
    # the settings a run's result depends on default to None here, so that --resume can tell
    # the ones given on its command line (TUNE_DEFAULTS fills in the rest)
    tun.add_argument("--robot", default=None,
                     help="robots/ name, URDF path or example-robot-data arm (default "
                          "two_link)")
    tun.add_argument("--frame", default=None, help="end-effector frame (default: the robot's)")
    tun.add_argument("--task", default=None,
                     help="position, pose or axes like x,z,rz (default: position)")
    tun.add_argument("--budget", type=int, default=None, metavar="N",
                     help="rollouts, >= 1 (default 200)")
    tun.add_argument("--population", type=int, default=None, metavar="N",
                     help="bats, >= 4 (default 20)")
    tun.add_argument("--seed", type=int, default=None, help="random seed (default 0)")
    where = tun.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None,
                       help="local worker processes (default: one process running the compiled "
                            "kernel on every core, or one process per core without it)")
    where.add_argument("--dask-scheduler", default=None, metavar="ADDR",
                       help="run on an existing Dask cluster, e.g. tcp://10.0.0.5:8786 "
                            "(default: none, local worker processes)")
    where.add_argument("--local-dask", type=int, default=None, metavar="N",
                       help="start a local Dask cluster of N workers on 127.0.0.1 (default: "
                            "none)")
    tun.add_argument("--tls-ca", default=None, metavar="FILE",
                     help="TLS CA file (PEM) for --dask-scheduler tls://... (default: none)")
    tun.add_argument("--tls-cert", default=None, metavar="FILE",
                     help="TLS client certificate (PEM) (default: none)")
    tun.add_argument("--tls-key", default=None, metavar="FILE",
                     help="TLS client key (PEM) (default: none)")
    tun.add_argument("--duration", type=float, default=None, metavar="SECONDS",
                     help="rollout length (s); default: the scenario's (10 s for two_link, "
                          "6 s otherwise)")
    tun.add_argument("--disturbance", default=None, choices=["constant", "challenging", "none"],
                     help="default: challenging for two_link's paper scenario, constant "
                          "otherwise")
    tun.add_argument("--full-A", action="store_true", default=None,
                     help="tune a full positive-definite A (default: diagonal)")
    tun.add_argument("--torque-weight", type=float, default=None,
                     help="cost weight on mean RMS torque (m per N m; default 0)")
    tun.add_argument("--chattering-weight", type=float, default=None,
                     help="cost weight on the chattering index (m per N m; default 0)")
    tun.add_argument("--violation-weight", type=float, default=None,
                     help="cost weight on torque above the URDF limits (m per N m; default 0)")
    tun.add_argument("--samples", type=int, default=None, metavar="N",
                     help="perturbed plants to take the cost over (masses +-10 %%; default 0: "
                          "the nominal plant only)")
    tun.add_argument("--aggregate", default=None, choices=["mean", "worst"],
                     help="how --samples' costs combine (default mean)")
    tun.add_argument("--margin", type=float, default=None,
                     help="stability margin on the K and A lower bounds (default 1.2)")
    tun.add_argument("--out", default=None, type=Path, metavar="DIR",
                     help="output folder (created); required unless --resume")
    tun.add_argument("--overwrite", action="store_true",
                     help="start a new run in --out even if it holds an unfinished one "
                     "(its checkpoint is discarded; without this flag the run is refused)")
    tun.add_argument("--resume", default=None, type=Path, metavar="DIR",
                     help="continue the interrupted run whose --out was DIR, with its settings "
                          "(executor options may be given anew); the result is the one of an "
                          "uninterrupted run (default: none, a new run)")
    tun.add_argument("--no-progress", action="store_true", help="hide the progress bar")

    ins = sub.add_parser("inspect", help="print the task-space model terms at a state",
                         description="Print x, J, Jdot qd, M, h, D_x, H_x (world frame) "
                                     "at (q, qd).")
    ins.add_argument("--robot", required=True, help="robots/ name, URDF path or "
                                                     "example-robot-data arm (ur5, panda, ...)")
    ins.add_argument("--frame", default=None, help="end-effector frame (default: the robot's)")
    ins.add_argument("--axes", default=None,
                     help="task axes, e.g. xz, xyz or x,y,z,rz (default: the robot's)")
    ins.add_argument("--q", required=True, type=_floats, metavar="Q1,Q2,...",
                     help="joint positions (rad or m), comma-separated, e.g. --q -0.3,1.2")
    ins.add_argument("--qd", type=_floats, default=None, metavar="V1,V2,...",
                     help="joint velocities (rad/s or m/s), comma-separated (default: zeros)")
    ins.add_argument("--estimated", action="store_true", help="use the estimated model")
    ins.add_argument("--json", action="store_true", help="print JSON")
    return parser


def cmd_reproduce(args) -> int:
    from dataclasses import replace

    from taskspace_fsmc.paper.reproduce import reproduce
    from taskspace_fsmc.paper.scenario import PaperScenario

    scenario = PaperScenario()
    if args.duration is not None:
        if not (np.isfinite(args.duration) and args.duration > scenario.settling_window_s):
            raise UserError(f"--duration must be a number of seconds > the settling window "
                            f"({scenario.settling_window_s} s), got {args.duration}")
        scenario = replace(scenario, duration_s=args.duration)
    from taskspace_fsmc.paper.scenario import TuningPlan
    from taskspace_fsmc.simulation import compiled as kernel

    engine = "compiled" if kernel.available() else "python"
    budget = DEFAULT_REPRODUCE_BUDGET[engine] if args.budget is None else args.budget
    if budget < 0 or args.population < 4:
        raise UserError("--budget must be >= 0 and --population >= 4")
    plan = (TuningPlan(budget=budget, population=args.population, seed=args.seed,
                       workers=args.workers) if budget > 0 else None)
    reproduce(args.out, scenario, progress=args.progress,
              log=lambda msg: print(msg, file=sys.stderr), tuning=plan)
    print(args.out / "report.md")
    return 0


def cmd_simulate(args) -> int:
    from taskspace_fsmc.experiment import (
        ExperimentSpec,
        load_gains_file,
        load_uncertainty_file,
        run_experiment,
        write_metrics,
    )
    from taskspace_fsmc.viz.figures import write_run_figures

    gains = None
    if args.gains is not None:
        controller, gains = load_gains_file(args.gains)
        if controller is not None and controller != args.controller:
            raise UserError(f"--gains file {args.gains} holds {controller} gains but "
                            f"--controller is {args.controller}")
    perturbation = plant_effects = None
    if args.uncertainty is not None:
        perturbation, plant_effects = load_uncertainty_file(args.uncertainty)
    spec = ExperimentSpec(
        robot=args.robot, frame=args.frame, task=args.task, trajectory=args.trajectory,
        controller=args.controller, gains=gains, perturbation=perturbation,
        plant_effects=plant_effects, radius_m=args.radius, duration_s=args.duration,
        dt_s=args.dt, disturbance=args.disturbance,
        q0=tuple(args.q0) if args.q0 is not None else None,
        settling_window_s=min(1.0, args.duration / 2),
        check_reference=not args.no_reference_check, plant=args.plant,
        mujoco_limits=not args.mujoco_ideal,
        extra={"gains_source": f"file {args.gains}"} if args.gains is not None else {})
    outcome = run_experiment(spec, progress=args.progress)
    summary = write_metrics(outcome, args.out)
    write_run_figures(outcome.result, outcome.robot.name, args.out, spec.settling_window_s,
                      model=outcome.plant)
    if args.html is not None:
        from taskspace_fsmc.viz.animation import write_animation

        write_animation(outcome.result, outcome.robot, args.html,
                        title=f"{outcome.robot.name}: {outcome.result.controller}")
    print(f"{summary['robot']} {summary['controller']}: {_error_summary(summary)}; "
          f"torques within the URDF's effort limits: {summary['effort']['within_limits']}; "
          f"wrote {args.out / 'metrics.json'}")
    ran = summary["ran"]
    print(f"  ran: plant {ran['plant']}; estimate {ran['estimate']}; gains {ran['gains']}; "
          f"start {ran['start_configuration']}, q0 = "
          f"({', '.join(f'{v:.4g}' for v in ran['initial_q_rad'])}) rad")
    return 0


def _error_summary(metrics: dict) -> str:
    """Per axis, the max |e| after settling with its unit, then the norm-based MRSE."""
    after = metrics["settling_window_s"]
    parts = [f"{a} {v * 1e3:.3g} mm" for a, v in zip(
        metrics["position_axes"], metrics["max_abs_error_after_settling_m"], strict=True)]
    parts += [f"{a} {v * 1e3:.3g} mrad" for a, v in zip(
        metrics["orientation_axes"], metrics["max_abs_error_after_settling_rad"], strict=True)]
    text = f"max |e| per axis after {after:g} s: {', '.join(parts)}"
    if metrics["mrse_m"] is not None:
        text += f"; MRSE (mean norm of the position error) {metrics['mrse_m'] * 1e3:.3g} mm"
    return text


#: tune's settings that its result depends on, with their defaults
TUNE_DEFAULTS = {
    "robot": "two_link", "frame": None, "task": None, "budget": 200, "population": 20,
    "seed": 0, "duration": None, "disturbance": None, "full_A": False, "torque_weight": 0.0,
    "chattering_weight": 0.0, "violation_weight": 0.0, "samples": 0, "aggregate": "mean",
    "margin": 1.2,
}
#: tune's executor options: stored for --resume, which may change them
TUNE_EXECUTOR_OPTIONS = ("workers", "dask_scheduler", "local_dask", "tls_ca", "tls_cert",
                         "tls_key")
#: where tune keeps its command line for --resume
TUNE_COMMAND_FILE = "tune_command.json"


def _option(name: str) -> str:
    return "--" + name.replace("_", "-").replace("full-a", "full-A")


def _refuse_to_discard(out: Path) -> None:
    """A new run would overwrite the checkpoint of an unfinished one: say how to keep it."""
    from taskspace_fsmc.errors import CheckpointExistsError, ResumeError
    from taskspace_fsmc.tuning.checkpoint import read_checkpoint

    try:
        saved = read_checkpoint(out)
    except ResumeError:
        return  # not a checkpoint we could resume: nothing to keep
    if not saved.finished:
        raise CheckpointExistsError(
            f"{out} holds an unfinished tuning run ({saved.nfev} evaluations saved); continue "
            f"it with 'taskspace-fsmc tune --resume {out}', or pass --overwrite to discard it "
            f"and start a new run there")


def _tune_settings(args) -> None:
    """Fill in args from the defaults, or on --resume from the run's stored command line."""
    from taskspace_fsmc.errors import CheckpointMismatchError, CheckpointNotFoundError
    from taskspace_fsmc.tuning.checkpoint import checkpoint_path

    given = {k: getattr(args, k) for k in TUNE_DEFAULTS if getattr(args, k) is not None}
    executor = {k: getattr(args, k) for k in TUNE_EXECUTOR_OPTIONS}
    if args.resume is None:
        if args.out is None:
            raise UserError("taskspace-fsmc tune: --out DIR is required (or --resume DIR to "
                            "continue an interrupted run)")
        settings = {**TUNE_DEFAULTS, **given}
        if checkpoint_path(args.out).is_file() and not args.overwrite:
            _refuse_to_discard(args.out)
    else:
        folder = args.resume
        if args.out is not None and Path(args.out).resolve() != Path(folder).resolve():
            raise UserError(f"taskspace-fsmc tune: --resume {folder} continues the run in "
                            f"{folder} and writes there; drop --out {args.out}")
        command = Path(folder) / TUNE_COMMAND_FILE
        if not command.is_file() or not checkpoint_path(folder).is_file():
            missing = TUNE_COMMAND_FILE if not command.is_file() else checkpoint_path(
                folder).name
            raise CheckpointNotFoundError(
                f"{folder} holds no tuning run to resume ({missing} is missing); --resume "
                f"takes the --out folder of an interrupted 'taskspace-fsmc tune' run")
        try:
            stored = json.loads(command.read_text())
            stored_settings, stored_executor = stored["settings"], stored["executor"]
        except (ValueError, KeyError, TypeError) as exc:
            raise CheckpointMismatchError(
                f"{command} is not a tune command file ({type(exc).__name__}: {exc})") from None
        conflicts = [f"{_option(k)} {v} (the run has {stored_settings.get(k)})"
                     for k, v in given.items() if stored_settings.get(k) != v]
        if conflicts:
            raise CheckpointMismatchError(
                f"--resume {folder} keeps the run's settings, but {'; '.join(conflicts)}; "
                f"drop those options (only --workers, --dask-scheduler, --local-dask, --tls-* "
                f"and --no-progress may change), or start a new run with another --out")
        settings = {**TUNE_DEFAULTS, **stored_settings}
        if not any(v is not None for v in executor.values()):
            executor = {k: stored_executor.get(k) for k in TUNE_EXECUTOR_OPTIONS}
        args.out = Path(folder)
    for k, v in {**settings, **executor}.items():
        setattr(args, k, v)
    args.settings, args.executor_options = settings, executor


def cmd_tune(args) -> int:
    import os
    from dataclasses import replace

    from taskspace_fsmc.io import atomic_write_json
    from taskspace_fsmc.tuning import (
        CostWeights,
        FSMCParameterization,
        TuningObjective,
        stability_bounds,
        tune,
        write_tuning_outputs,
    )
    from taskspace_fsmc.tuning.executors import make_executor

    _tune_settings(args)
    if args.budget < 1 or args.population < 4:
        raise UserError("--budget must be >= 1 and --population >= 4")
    weights = CostWeights(rms_torque=args.torque_weight, chattering=args.chattering_weight,
                          torque_violation=args.violation_weight)
    if args.robot == "two_link" and args.task is None and args.frame is None:
        from taskspace_fsmc.paper import arm as paper
        from taskspace_fsmc.paper.scenario import PaperScenario, paper_rollout_spec, table_gains

        rollout = paper_rollout_spec(PaperScenario(), args.disturbance or "challenging",
                                     args.duration, args.samples, args.aggregate)
        start = table_gains(paper.TABLE_II, fuzzy=True)
        limits = load_robot_limits("two_link")
    else:
        from taskspace_fsmc.experiment import ExperimentSpec, tuning_setup

        spec = ExperimentSpec(robot=args.robot, frame=args.frame, task=args.task,
                              disturbance=args.disturbance or "constant")
        if args.duration is not None:
            spec = replace(spec, duration_s=args.duration,
                           settling_window_s=min(1.0, args.duration / 2),
        check_reference=not args.no_reference_check)
        rollout, start, limits = tuning_setup(spec, args.samples, args.aggregate)
    parameterization = FSMCParameterization(len(start.lam), full_A=args.full_A)
    objective = TuningObjective(rollout, parameterization, weights, torque_limits=limits)
    print("evaluating the stability bounds along the motion ...", file=sys.stderr)
    bounds = stability_bounds(objective, start, margin=args.margin)
    security = None
    if args.tls_ca or args.tls_cert:
        from distributed.security import Security

        security = Security(tls_ca_file=args.tls_ca, tls_client_cert=args.tls_cert,
                            tls_client_key=args.tls_key, require_encryption=True)
    from taskspace_fsmc import __version__
    from taskspace_fsmc.simulation import compiled as kernel

    if args.resume is None:  # what --resume needs to rebuild this run
        atomic_write_json(args.out / TUNE_COMMAND_FILE, {
            "command": "tune", "package_version": __version__, "settings": args.settings,
            "executor": args.executor_options})
    # default: the compiled kernel's threads in this process, else one process per core
    default_workers = 1 if kernel.available() else (os.cpu_count() or 1)
    workers = args.workers if args.workers is not None else (args.local_dask or default_workers)
    executor = make_executor(workers, args.dask_scheduler, args.local_dask is not None, security)
    try:
        print(f"{'resuming' if args.resume else 'tuning'} with SAMBA on "
              f"{executor.description}: budget {args.budget}, population {args.population}, "
              f"seed {args.seed}", file=sys.stderr)
        result = tune(objective, bounds, budget=args.budget, population=args.population,
                      seed=args.seed, executor=executor, start=start,
                      progress=not args.no_progress, log_dir=args.out,
                      resume_from=args.resume)
    except KeyboardInterrupt:
        print(_interrupted_message(args.out), file=sys.stderr)
        return 130
    finally:
        executor.close()
    write_tuning_outputs(result, args.out)
    from taskspace_fsmc.viz.figures import save
    from taskspace_fsmc.viz.tuning_figures import convergence_figure

    save(convergence_figure({"SAMBA": result.iterations}), Path(args.out) / "convergence.png")
    atomic_write_json(args.out / "tuning.json", {
        "robot": args.robot, "budget": args.budget, "population": args.population,
        "seed": args.seed, "executor": result.executor, "wall_time_s": result.wall_time_s,
        "nfev": result.nfev, "failed_rollouts": result.failures, "message": result.message,
        "replayed_evaluations": result.replayed_evaluations,
        "weights": weights.__dict__, "best": result.best_gains_json()})
    replayed = (f", {result.replayed_evaluations} replayed from the checkpoint"
                if args.resume else "")
    print(f"best cost {result.cost:.6g} (MRSE {_mm(result.evaluation.mrse_m)} mm) after "
          f"{result.nfev} rollouts ({result.failures} failed{replayed}) in "
          f"{result.wall_time_s:.1f} s; wrote {args.out / 'best_gains.json'}")
    return 0


def _mm(value: float | None) -> str:
    return "n/a" if value is None else f"{value * 1e3:.4g}"


def _interrupted_message(out: Path) -> str:
    """One line: what the checkpoint holds and the command that continues the run."""
    from taskspace_fsmc.errors import ResumeError
    from taskspace_fsmc.tuning.checkpoint import checkpoint_path, read_checkpoint

    try:
        nfev = read_checkpoint(out).nfev if checkpoint_path(out).is_file() else 0
    except ResumeError:
        nfev = 0
    if nfev == 0:
        return (f"taskspace-fsmc: interrupted before the first batch was saved; nothing to "
                f"resume in {out}, run the command again")
    return (f"taskspace-fsmc: interrupted; {nfev} evaluations are saved in "
            f"{checkpoint_path(out)}; continue with: taskspace-fsmc tune --resume {out}")


def load_robot_limits(name: str):
    from taskspace_fsmc.robots import load_robot

    return load_robot(name).effort_limits


def cmd_inspect(args) -> int:
    from taskspace_fsmc.robots import load_robot

    robot = load_robot(args.robot, frame=args.frame, estimated=args.estimated)
    task = robot.task_model(axes=args.axes)
    q = args.q
    qd = np.zeros(task.nv) if args.qd is None else args.qd
    task.check_state(q, qd)
    terms = task.evaluate(q, qd)
    out = {
        "robot": robot.name, "frame": task.frame, "axes": list(task.axes), "reference_frame":
        "world (LOCAL_WORLD_ALIGNED)", "q": q.tolist(), "qd": qd.tolist(),
        "x": terms.x.tolist(), "xdot": terms.xdot.tolist(), "J": terms.J.tolist(),
        "Jdot_qd": terms.Jdot_qd.tolist(), "M": terms.M.tolist(), "h": terms.h.tolist(),
        "D_x": terms.D_x.tolist(), "H_x": terms.H_x.tolist(),
    }
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        with np.printoptions(precision=6, suppress=True):
            for key in ("x", "xdot", "J", "Jdot_qd", "M", "h", "D_x", "H_x"):
                print(f"{key} =\n{np.asarray(out[key])}")
    return 0


COMMANDS = {"reproduce": cmd_reproduce, "simulate": cmd_simulate, "tune": cmd_tune,
            "inspect": cmd_inspect}


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        return COMMANDS[args.command](args)
    except (UserError, TaskspaceFsmcError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        prefix = "" if isinstance(exc, UserError) else f"taskspace-fsmc: {type(exc).__name__}: "
        print(f"{prefix}{message}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("taskspace-fsmc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
