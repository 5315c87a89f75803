"""Command line: ``taskspace-fsmc reproduce | simulate | tune | inspect``.

User errors (bad arguments, unknown robots or frames, bad numbers, work that would not fit in
memory, a folder another command writes into) print one line and exit 2; no traceback.
SIGINT, SIGTERM and SIGHUP print one line and exit 128 + the signal (130, 143, 129); an
interrupted tune saves its checkpoint first and names the command that resumes it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import warnings
from pathlib import Path

from taskspace_fsmc.errors import TaskspaceFsmcError

# What --help needs is imported here; the commands import numpy, Pinocchio, SciPy and
# matplotlib when they run, so that help answers at once.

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


def _floats(text: str):
    import numpy as np

    try:
        values = np.array([float(v) for v in text.split(",") if v.strip() != ""])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers like 0.5,1.2, got {text!r}") from None
    if values.size == 0 or not np.all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"expected finite comma-separated numbers, got {text!r}")
    return values


def _lock(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        number = float(value)
    except ValueError:
        number = float("nan")
    if not sep or not name.strip() or not math.isfinite(number):
        raise argparse.ArgumentTypeError(
            f"expected NAME=VALUE with a finite value in rad or m, like finger_joint1=0.02, "
            f"got {text!r}")
    return name.strip(), number


def _arm_options(parser: argparse.ArgumentParser, task_flag: str | None = "--task") -> None:
    """The options that say which arm, task and start: the same on simulate, tune, inspect."""
    if task_flag == "--task":
        parser.add_argument("--task", default=None,
                            help="position, pose, or axes like x,z,ry or x,y,z,rz (default: "
                                 "the axes the arm can move: x,y,z for a spatial arm, its "
                                 "plane's axes for a planar one)")
    if task_flag is None:  # inspect: its --q is the configuration
        parser.add_argument("--lock", type=_lock, action="append", default=None,
                            metavar="NAME=VALUE",
                            help="hold a joint fixed at VALUE (rad or m) (default: none)")
        parser.add_argument("--allow-nonphysical-inertia", action="store_true", default=None,
                            help="load a URDF whose link inertias no rigid body has")
        return
    parser.add_argument("--q0", type=_floats, default=None,
                        help="start configuration, one value per joint (rad, m for prismatic; "
                             "one angle per continuous joint); default: robot.json's home_q, "
                             "else one chosen for the arm (metrics.json says how)")
    parser.add_argument("--lock", type=_lock, action="append", default=None,
                        metavar="NAME=VALUE",
                        help="hold a joint fixed at VALUE (rad or m), e.g. a gripper's "
                             "finger_joint1=0.02; repeat for more joints (default: none)")
    parser.add_argument("--allow-nonphysical-inertia", action="store_true", default=None,
                        help="load a URDF whose link inertias no rigid body has (refused "
                             "otherwise, naming the link)")


def _locks(args) -> dict[str, float]:
    return dict(args.lock or [])


def _count(low: int):
    """An argparse type: a whole number >= low (0 and negative counts are refused)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number >= {low}, got "
                                             f"{text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected a whole number >= {low}, got {value}")
        return value

    return parse


def _size(text: str) -> int:
    from taskspace_fsmc.resources import parse_size

    try:
        return parse_size(text)
    except TaskspaceFsmcError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds > 0, got "
                                         f"{text!r}")
    return value


def _add_max_memory(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--max-memory", type=_size, default=None, metavar="SIZE",
                        help="refuse, before it starts, work estimated to need more memory "
                             "than SIZE (e.g. 2G); default: the memory available")


class ControllerChoices:
    """--controller's choices: --help lists them without importing the controllers, a value
    is checked against the full registry (a controller registered at run time included)."""

    def __iter__(self):
        from taskspace_fsmc.controllers.registry import known_names

        return iter(known_names())

    def __contains__(self, name: object) -> bool:
        from taskspace_fsmc.controllers import import_controllers
        from taskspace_fsmc.controllers.registry import CONTROLLERS

        import_controllers()
        return name in CONTROLLERS


def build_parser() -> argparse.ArgumentParser:
    # the names alone, so that --help imports neither numpy nor SciPy (a test holds them
    # equal to the registries)
    from taskspace_fsmc.controllers import DEFAULT_CONTROLLER
    from taskspace_fsmc.controllers.registry import known_names
    from taskspace_fsmc.optimize import OPTIMIZER_NAMES as OPTIMIZERS

    controller_names = known_names()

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
    rep.add_argument("--population", type=_count(4), default=20,
                     help="SAMBA bats (default 20)")
    rep.add_argument("--seed", type=int, default=0, help="SAMBA seed (default 0)")
    rep.add_argument("--workers", type=_count(1), default=None,
                     help="worker processes for tuning (default: one per core)")
    _add_max_memory(rep)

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
                     help="robots/ name, URDF path or example-robot-data arm (default two_link)")
    sim.add_argument("--frame", default=None, help="end-effector frame (default: the robot's; "
                                                   "by path the tip of the longest chain)")
    _arm_options(sim)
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
    sim.add_argument("--controller", default=DEFAULT_CONTROLLER,
                     choices=ControllerChoices(),
                     help="control law: " + ", ".join(controller_names) + " (default "
                          f"{DEFAULT_CONTROLLER})")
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
                          "Step 3 profile (steps, a 0.5 Hz sinusoid, an 8 Hz burst); none "
                          "(default: constant)")
    sim.add_argument("--radius", type=float, default=None,
                     help="circle radius (m), default 0.1 (halved when it does not fit the "
                          "arm)")
    sim.add_argument("--duration", type=float, default=6.0, help="simulated seconds (default 6)")
    sim.add_argument("--dt", type=float, default=1e-3, help="control period (s), default 0.001")
    sim.add_argument("--out", required=True, type=Path, help="output folder (created)")
    sim.add_argument("--progress", action="store_true", help="show a progress bar")
    sim.add_argument("--no-reference-check", action="store_true",
                     help="skip the check, before the run, that the trajectory stays within "
                          "the arm's reach and away from singularities")
    sim.add_argument("--ideal-plant", action="store_true",
                     help="a plant without the URDF's limits (no effort saturation, no joint "
                          "stops), for studies of the control law alone; by default the plant "
                          "enforces them")
    sim.add_argument("--torque-rate-limit", type=float, default=None, metavar="NM_PER_S",
                     help="limit the rate of change of every joint's torque command (N m/s), "
                          "as real drives do (Franka: 1000) (default: no limit)")
    sim.add_argument("--html", type=Path, default=None, metavar="PATH",
                     help="also write the run as a self-contained HTML animation (opens from "
                          "file://, no server; play/pause, scrubber, time and error readout) "
                          "(default: none)")
    sim.add_argument("--no-figures", action="store_true",
                     help="write metrics.json and timeseries.npz only, no PNG figures (for "
                          "scripts that run many simulations: matplotlib is not loaded); "
                          "`taskspace-fsmc plot DIR` draws them later")
    _add_max_memory(sim)

    tun = sub.add_parser(
        "tune", help="tune a controller's gains (an FSMC with SAMBA by default)",
        description="Tune lambda, K, A, gamma1, gamma2 of an FSMC (or the gains of another "
                    "--controller) with SAMBA (or another --optimizer) inside the box the "
                    "stability conditions allow. two_link tunes on the paper's scenario (Step "
                    "3's disturbance); any other arm on simulate's default experiment. Writes "
                    "best_gains.json (for simulate --gains), iterations.jsonl, failures.jsonl, "
                    "convergence.png, and a checkpoint after every batch: an interrupted run "
                    "(Ctrl-C, kill -9, a lost machine) continues with --resume DIR and ends "
                    "with the result of an uninterrupted one.")
    # the settings a run's result depends on default to None here, so that --resume can tell
    # the ones given on its command line (TUNE_DEFAULTS fills in the rest)
    tun.add_argument("--robot", default=None, help="robot (default two_link)")
    tun.add_argument("--frame", default=None, help="end-effector frame (default: the robot's)")
    _arm_options(tun)
    tun.add_argument("--no-reference-check", action="store_true", default=None,
                     help="skip the check, before the run, that the trajectory stays within "
                          "the arm's reach and away from singularities")
    tun.add_argument("--budget", type=int, default=None, help="rollouts (default 200)")
    tun.add_argument("--population", type=_count(4), default=None, help="bats (default 20)")
    tun.add_argument("--seed", type=int, default=None, help="seed (default 0)")
    tun.add_argument("--optimizer", default=None, choices=list(OPTIMIZERS),
                     help="samba (the paper's), bat (Yang's), cmaes (CMA-ES with restarts), de "
                          "(SciPy's differential evolution) or random (uniform search); each "
                          "gets the same budget, executors and checkpoint (default samba)")
    tun.add_argument("--controller", default=None, choices=ControllerChoices(),
                     help="the controller to tune: fsmc, smc and bl-smc within the stability "
                          "conditions' box, ct-pd around its default gains (default fsmc)")
    tun.add_argument("--tol", type=float, default=None,
                     help="stop early when the best cost improves by at most this much "
                          "(relative) over 20 iterations (default: none, the budget decides)")
    where = tun.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_count(1), default=None,
                       help="local worker processes (default: one process running the compiled "
                            "kernel on every core, or one process per core without it)")
    where.add_argument("--dask-scheduler", default=None, metavar="ADDR",
                       help="run on an existing Dask cluster, e.g. tcp://10.0.0.5:8786 "
                            "(default: none, local worker processes)")
    where.add_argument("--local-dask", type=_count(1), default=None, metavar="N",
                       help="start a local Dask cluster of N workers on 127.0.0.1 (default: "
                            "none)")
    tun.add_argument("--tls-ca", default=None, metavar="FILE",
                     help="TLS CA file (PEM) for --dask-scheduler tls://... (default: none)")
    tun.add_argument("--tls-cert", default=None, metavar="FILE",
                     help="TLS client certificate (PEM) (default: none)")
    tun.add_argument("--tls-key", default=None, metavar="FILE",
                     help="TLS client key (PEM) (default: none)")
    tun.add_argument("--duration", type=float, default=None,
                     help="rollout length (s); default: the scenario's")
    tun.add_argument("--disturbance", default=None, choices=["constant", "challenging", "none"],
                     help="default: challenging for two_link's paper scenario, constant "
                          "otherwise")
    tun.add_argument("--full-A", action="store_true", default=None,
                     help="tune a full positive-definite A (default: diagonal)")
    tun.add_argument("--cost", default=None, choices=["default", "paper"],
                     help="the cost: default (MRSE + the growth of the worst joint's "
                          "chattering over the start gains' + steep penalties for effort "
                          "saturation and joint-limit contact) or paper (MRSE alone, eq 53); "
                          "the weight options below change its weights")
    tun.add_argument("--torque-weight", type=float, default=None,
                     help="cost weight on mean RMS torque (m per N m; default 0)")
    tun.add_argument("--chattering-weight", type=float, default=None,
                     help="absolute cost weight on the mean chattering index (m per N m; "
                          "default 0)")
    tun.add_argument("--chattering-growth-weight", type=float, default=None,
                     help="scale-free cost weight: the start gains' MRSE per unit growth of "
                          "the worst joint's chattering index over the start gains' "
                          "(default: the cost's, 0.1 for default, 0 for paper)")
    tun.add_argument("--violation-weight", type=float, default=None,
                     help="cost weight on torque above the URDF limits (m per N m; default 0)")
    tun.add_argument("--samples", type=_count(0), default=None,
                     help="perturbed plants to take the cost over (masses +-10 %%; default 0: "
                          "the nominal plant only)")
    tun.add_argument("--aggregate", default=None, choices=["mean", "worst"],
                     help="how --samples' costs combine (default mean)")
    tun.add_argument("--margin", type=float, default=None,
                     help="stability margin on the K and A lower bounds (default 1.2)")
    tun.add_argument("--pareto", type=_count(2), nargs="?", const=6, default=None, metavar="K",
                     help="explore MRSE against RMS torque and chattering: K SAMBA runs "
                          "(default 6) of scalarised costs share --budget; writes pareto.json, "
                          "pareto_points.json and pareto.png (default: one run of the cost)")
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
    tun.add_argument("--worker-timeout", type=_seconds, default=None, metavar="S",
                     help="seconds without any result after which worker processes count as "
                          "hung and are replaced, their rollouts rerun (default 300)")
    _add_max_memory(tun)

    plo = sub.add_parser(
        "plot", help="draw the figures of a saved simulate run",
        description="Draw the figures (PNG) and figures.md of a run that simulate wrote into "
                    "RUN_DIR, from its metrics.json and timeseries.npz: the figures of a run "
                    "made with --no-figures, or the same figures again. Nothing is "
                    "simulated again.")
    plo.add_argument("run", type=Path, metavar="RUN_DIR",
                     help="the --out folder of a simulate run")
    plo.add_argument("--out", type=Path, default=None, metavar="DIR",
                     help="output folder for the figures (created; files in it are "
                          "replaced); default: RUN_DIR")
    _add_max_memory(plo)

    ins = sub.add_parser("inspect", help="print the task-space model terms at a state",
                         description="Print x, J, Jdot qd, M, h, D_x, H_x (world frame) "
                                     "at (q, qd).")
    ins.add_argument("--robot", required=True, help="robots/ name, URDF path or "
                                                     "example-robot-data arm (ur5, panda, ...)")
    ins.add_argument("--frame", default=None, help="end-effector frame (default: the robot's)")
    ins.add_argument("--axes", "--task", dest="axes", default=None,
                     help="task axes, e.g. xz, x,z,ry or x,y,z,rz (default: the robot's)")
    ins.add_argument("--q", "--q0", dest="q", required=True, type=_floats,
                     help="joint positions, one per joint (rad; one angle per continuous "
                          "joint), comma-separated")
    _arm_options(ins, task_flag=None)
    ins.add_argument("--qd", type=_floats, default=None, help="joint velocities (default 0)")
    ins.add_argument("--estimated", action="store_true", help="use the estimated model")
    ins.add_argument("--json", action="store_true", help="print JSON")
    _add_max_memory(ins)
    return parser


def cmd_reproduce(args) -> int:
    from dataclasses import replace

    import numpy as np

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
    from taskspace_fsmc import resources
    from taskspace_fsmc.outdir import OutputFolder

    resources.check_simulation(scenario.duration_s, scenario.dt_s, 2, 2, 2)
    if plan is not None:
        resources.check_tuning(args.population, 8, 0, int(scenario.duration_s / scenario.dt_s),
                               2)
    with OutputFolder(args.out):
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
        write_timeseries,
    )
    from taskspace_fsmc.lazy import import_in_background

    # on the second core while the compiled run holds no GIL: not waited for after it
    imports = import_in_background("scipy.linalg.lapack", *(
        () if args.no_figures else ("taskspace_fsmc.viz.figures",)))
    gains, scenario = None, None
    given: set[str] = getattr(args, "given", set())
    if args.gains is not None:
        controller, gains, scenario = load_gains_file(args.gains)
        if controller is not None and "controller" not in given:
            args.controller = controller  # the file's controller, unless one is asked for
        elif controller is not None and controller != args.controller:
            raise UserError(f"--gains file {args.gains} holds {controller} gains but "
                            f"--controller is {args.controller}")
    perturbation = plant_effects = None
    if args.uncertainty is not None:
        perturbation, plant_effects = load_uncertainty_file(args.uncertainty)
    spec = ExperimentSpec(
        robot=args.robot, frame=args.frame, task=args.task, trajectory=args.trajectory,
        controller=args.controller, gains=gains, perturbation=perturbation,
        plant_effects=plant_effects, radius_m=0.1 if args.radius is None else args.radius,
        fit_radius=args.radius is None, duration_s=args.duration,
        dt_s=args.dt, disturbance=args.disturbance,
        q0=tuple(args.q0) if args.q0 is not None else None,
        settling_window_s=min(1.0, args.duration / 2),
        check_reference=not args.no_reference_check, plant=args.plant,
        mujoco_limits=not args.mujoco_ideal, locked_joints=_locks(args),
        allow_nonphysical_inertia=bool(args.allow_nonphysical_inertia),
        ideal_plant=args.ideal_plant, torque_rate_limit=args.torque_rate_limit,
        extra={"gains_source": f"file {args.gains}"} if args.gains is not None else {})
    if scenario is not None:
        spec = _rerun_scenario(spec, scenario, given, args)
    from taskspace_fsmc.outdir import OutputFolder, prepare

    with OutputFolder(args.out):  # created, writable and ours before the run
        if args.html is not None:  # its folder and the meshes checked before the run too
            prepare(Path(args.html).parent, "--html's folder")
            _check_meshes(args.robot, args.frame)
        outcome = run_experiment(spec, progress=args.progress,
                                 notify=lambda text: print(f"taskspace-fsmc: note: {text}",
                                                           file=sys.stderr))
        summary = write_metrics(outcome, args.out)
        if args.no_figures:
            write_timeseries(outcome, args.out)
        else:
            imports.join()  # done before the drawing forks: no import half-way in the child
            from taskspace_fsmc.viz.figures import write_run_figures

            # the time series is written while a forked process draws half of the figures
            write_run_figures(outcome.result, outcome.robot.name, args.out,
                              spec.settling_window_s, model=outcome.plant,
                              trace=outcome.stability_trace,
                              alongside=lambda: write_timeseries(outcome, args.out))
        if args.html is not None:
            from taskspace_fsmc.viz.animation import write_animation

            write_animation(outcome.result, outcome.robot, args.html,
                            title=f"{outcome.robot.name}: {outcome.result.controller}")
    start = summary["start"]
    print(f"{summary['robot']} {summary['controller']} ({summary['frame']}, "
          f"{','.join(summary['axes'])}): {_error_summary(summary)}; "
          f"{_limits_summary(summary)}; start: "
          f"{start['how']} q0 = {[round(v, 3) for v in start['q_rad']]} rad; "
          f"wrote {args.out / 'metrics.json'} and {args.out / 'timeseries.npz'}")
    ran = summary["ran"]
    print(f"  ran: plant {ran['plant']}; estimate {ran['estimate']}; gains {ran['gains']}; "
          f"start {ran['start_configuration']}, q0 = "
          f"({', '.join(f'{v:.4g}' for v in ran['initial_q_rad'])}) rad")
    return 0


def _limits_summary(metrics: dict) -> str:
    """Within limits or not, then the tightest joint of each limit."""
    lim = metrics.get("limits")
    if not lim:
        return "limits: n/a"
    names = lim["joint_names"]

    def worst(values, key=max):
        pairs = [(v, j) for j, v in enumerate(values) if v is not None]
        return key(pairs) if pairs else (None, None)

    parts = [f"within limits: {lim['within_limits']}"
             + ("" if lim["enforced"] else " (ideal plant: limits not enforced)")]
    margin, j = worst(lim["min_margin"], min)
    if margin is not None:
        unit = lim.get("position_units", ["rad"] * len(names))[j]
        parts.append(f"smallest position margin {margin:.3g} {unit} ({names[j]})")
    ratio, j = worst(lim["peak_torque_over_limit"])
    if ratio is not None:
        parts.append(f"peak torque {100 * ratio:.3g} % of its limit ({names[j]})")
    rate, j = worst(lim["peak_torque_rate_Nm_s"])
    parts.append(f"peak torque rate {rate:.3g} N m/s ({names[j]})")
    parts.append(f"time on stops {sum(lim['time_at_position_limit_s']):.3g} s")
    parts.append(f"ticks at effort limit {100 * max(lim['effort_limit_fraction']):.3g} %")
    return ", ".join(parts)


#: simulate's options that describe another scenario than a gains file's tuned one
_SCENARIO_OPTIONS = ("robot", "frame", "task", "trajectory", "radius", "q0", "lock",
                     "uncertainty", "allow_nonphysical_inertia")
#: ... and those that change only part of it
_SCENARIO_OVERRIDES = {"duration": "duration_s", "dt": "dt_s", "disturbance": "disturbance"}


def _rerun_scenario(spec, scenario: dict, given: set[str], args):
    """The spec that reruns a gains file's tuned scenario, with the options given on top."""
    from dataclasses import replace

    from taskspace_fsmc.experiment import with_tuned_scenario

    replaced = [o for o in _SCENARIO_OPTIONS if o in given]
    if replaced:
        print(f"taskspace-fsmc: note: {_option(replaced[0])} given: running the scenario of "
              f"the options, not the one {args.gains} was tuned on", file=sys.stderr)
        return spec
    tuned = with_tuned_scenario(spec, scenario)
    changes = {field: getattr(spec, field) for option, field in _SCENARIO_OVERRIDES.items()
               if option in given}
    if "duration_s" in changes:
        changes["settling_window_s"] = spec.settling_window_s
    differ = [f"{_option(o)} {getattr(args, o)}" for o in _SCENARIO_OVERRIDES if o in given]
    print(f"taskspace-fsmc: note: rerunning the scenario {args.gains} was tuned on"
          + (f", except {', '.join(differ)}" if differ else ""), file=sys.stderr)
    return replace(tuned, **changes)


def _check_meshes(robot_name: str, frame: str | None) -> None:
    """The visual meshes of the URDF load (--html draws them), checked before any output."""
    import pinocchio as pin

    from taskspace_fsmc.errors import InvalidParameterError
    from taskspace_fsmc.robots import load_robot
    from taskspace_fsmc.urdf import capture_native_stderr

    robot = load_robot(robot_name, frame=frame)
    if robot.urdf_path is None:
        return
    with capture_native_stderr():
        try:
            pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.VISUAL,
                                  package_dirs=list(robot.package_dirs))
        except Exception as exc:  # noqa: BLE001 - the binding raises ValueError or RuntimeError
            raise InvalidParameterError(
                f"--html cannot draw {robot.name}: {str(exc).splitlines()[0]} (a <mesh> of "
                f"{robot.urdf_path}); fix the mesh path or leave out --html") from None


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
    "robot": "two_link", "frame": None, "task": None, "q0": None, "lock": None,
    "allow_nonphysical_inertia": False, "no_reference_check": False,
    "budget": 200, "population": 20, "optimizer": "samba", "controller": None,
    "seed": 0, "duration": None, "disturbance": None, "full_A": False, "cost": "default",
    "torque_weight": 0.0, "chattering_weight": None, "chattering_growth_weight": None,
    "violation_weight": 0.0, "samples": 0, "aggregate": "mean",
    "margin": 1.2, "pareto": None, "tol": None,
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


def _as_json(value):
    """A setting as tune_command.json stores it (--q0's array and --lock's pairs as lists)."""
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, list):
        return [list(v) if isinstance(v, tuple) else v for v in value]
    return value


def _tune_settings(args) -> None:
    """Fill in args from the defaults, or on --resume from the run's stored command line."""
    from taskspace_fsmc.errors import CheckpointMismatchError, CheckpointNotFoundError
    from taskspace_fsmc.tuning.checkpoint import checkpoint_path

    given = {k: _as_json(getattr(args, k)) for k in TUNE_DEFAULTS
             if getattr(args, k) is not None}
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
        stored_settings, stored_executor = _read_tune_command(command)
        stored_or_default = {**TUNE_DEFAULTS, **stored_settings}
        stored_or_default["controller"] = _tuned_controller(stored_or_default["controller"])
        conflicts = [f"{_option(k)} {v} (the run has {stored_or_default.get(k)})"
                     for k, v in given.items() if stored_or_default.get(k) != v]
        if conflicts:
            raise CheckpointMismatchError(
                f"--resume {folder} keeps the run's settings, but {'; '.join(conflicts)}; "
                f"drop those options (only --workers, --dask-scheduler, --local-dask, --tls-* "
                f"and --no-progress may change), or start a new run with another --out")
        # a run stored before --cost existed was tuned on the paper's cost
        settings = {**TUNE_DEFAULTS, "cost": "paper", **stored_settings}
        if not any(v is not None for v in executor.values()):
            executor = {k: stored_executor.get(k) for k in TUNE_EXECUTOR_OPTIONS}
        args.out = Path(folder)
    problem = _settings_problem(settings) or _executor_problem(executor)
    if problem is not None:
        raise UserError(f"taskspace-fsmc tune: {problem}")
    for k, v in {**settings, **executor}.items():
        setattr(args, k, v)
    args.settings, args.executor_options = settings, executor


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v) -> bool:
    return (isinstance(v, int | float) and not isinstance(v, bool)
            and abs(v) < float("inf") and v == v)


#: tune's settings: what each may be (the command line's and tune_command.json's rules)
_SETTING_RULES = {
    "robot": (lambda v: isinstance(v, str) and v != "", "a robot name or URDF path"),
    "frame": (lambda v: v is None or isinstance(v, str), "a frame name"),
    "task": (lambda v: v is None or isinstance(v, str), "position, pose or axes"),
    "budget": (lambda v: _is_int(v) and v >= 1, "a whole number >= 1"),
    "population": (lambda v: _is_int(v) and v >= 4, "a whole number >= 4"),
    "optimizer": (lambda v: v in ("samba", "bat", "cmaes", "de", "random"),
                  "samba, bat, cmaes, de or random"),
    # None: the FSMC (the registry spells the names: controllers/registry.py)
    "controller": (lambda v: v is None or v in _tunable_controllers(),
                   "a controller the tuner knows (see tune --help)"),
    "seed": (lambda v: _is_int(v) and v >= 0, "a whole number >= 0"),
    # a number; its range is the simulation settings' to check (duration_s > 0)
    "duration": (lambda v: v is None or (isinstance(v, int | float) and not isinstance(v, bool)),
                 "a number of seconds"),
    "disturbance": (lambda v: v in (None, "constant", "challenging", "none"),
                    "constant, challenging or none"),
    "full_A": (lambda v: isinstance(v, bool), "true or false"),
    "torque_weight": (lambda v: _is_real(v) and 0 <= v <= 1e12, "a number in [0, 1e12]"),
    "cost": (lambda v: v in ("default", "paper"), "default or paper"),
    "chattering_weight": (lambda v: v is None or (_is_real(v) and 0 <= v <= 1e12),
                          "a number in [0, 1e12]"),
    "chattering_growth_weight": (lambda v: v is None or (_is_real(v) and 0 <= v <= 1e12),
                                 "a number in [0, 1e12]"),
    "violation_weight": (lambda v: _is_real(v) and 0 <= v <= 1e12, "a number in [0, 1e12]"),
    "samples": (lambda v: _is_int(v) and v >= 0, "a whole number >= 0"),
    "aggregate": (lambda v: v in ("mean", "worst"), "mean or worst"),
    "margin": (lambda v: _is_real(v) and v > 0, "a finite number > 0"),
    "tol": (lambda v: v is None or (_is_real(v) and v >= 0), "a finite number >= 0"),
    "q0": (lambda v: v is None or (not isinstance(v, str | bytes | dict)
                                   and hasattr(v, "__len__") and len(v) > 0
                                   and all(_is_real(x) for x in list(v))), "a list of numbers"),
    "lock": (lambda v: v is None or (isinstance(v, list | tuple) and all(
        isinstance(p, list | tuple) and len(p) == 2 and isinstance(p[0], str)
        and _is_real(p[1]) for p in v)), "a list of [joint name, value] pairs"),
    "allow_nonphysical_inertia": (lambda v: isinstance(v, bool), "true or false"),
    "no_reference_check": (lambda v: isinstance(v, bool), "true or false"),
    "pareto": (lambda v: v is None or (_is_int(v) and v >= 2), "a whole number >= 2"),
}
_EXECUTOR_RULES = {
    "workers": (lambda v: v is None or (_is_int(v) and v >= 1), "a whole number >= 1"),
    "dask_scheduler": (lambda v: v is None or isinstance(v, str), "an address"),
    "local_dask": (lambda v: v is None or (_is_int(v) and v >= 1), "a whole number >= 1"),
    "tls_ca": (lambda v: v is None or isinstance(v, str), "a file path"),
    "tls_cert": (lambda v: v is None or isinstance(v, str), "a file path"),
    "tls_key": (lambda v: v is None or isinstance(v, str), "a file path"),
}


def _tunable_controllers() -> list[str]:
    from taskspace_fsmc.controllers import CONTROLLERS

    return list(CONTROLLERS)


def _tuned_controller(name: str | None) -> str:
    """The controller a tune setting names (None: the FSMC, tune's default)."""
    from taskspace_fsmc.controllers import FuzzySlidingModeController

    return FuzzySlidingModeController.name if name is None else name


def _problem(values: dict, rules: dict) -> str | None:
    for key, value in values.items():
        ok, allowed = rules[key]
        if not ok(value):
            shown = json.dumps(value) if not isinstance(value, float) else repr(value)
            return f"{_option(key)} must be {allowed}, got {shown[:60]}"
    return None


def _settings_problem(settings: dict) -> str | None:
    return _problem(settings, _SETTING_RULES)


def _executor_problem(executor: dict) -> str | None:
    problem = _problem(executor, _EXECUTOR_RULES)
    if problem is None and sum(executor[k] is not None for k in
                               ("workers", "dask_scheduler", "local_dask")) > 1:
        problem = "--workers, --dask-scheduler and --local-dask exclude one another"
    return problem


def _read_tune_command(command: Path) -> tuple[dict, dict]:
    """(settings, executor options) of tune_command.json, every key and type checked."""
    from taskspace_fsmc.errors import CheckpointCorruptError
    from taskspace_fsmc.inputs import load_json

    def corrupt(why: str) -> CheckpointCorruptError:
        return CheckpointCorruptError(
            f"{command} is not a valid tune command file: {why}; it is damaged or was edited. "
            f"Start a new run with --overwrite, or in another --out")

    try:
        stored = load_json(command, "tune command file")
    except TaskspaceFsmcError as exc:
        raise corrupt(str(exc)) from None
    if not isinstance(stored, dict) or not {"settings", "executor"} <= set(stored):
        raise corrupt("it must be a JSON object with 'settings' and 'executor'")
    unknown = set(stored) - {"command", "package_version", "settings", "executor"}
    if unknown:
        raise corrupt(f"unknown keys {sorted(unknown)}")
    settings, executor = stored["settings"], stored["executor"]
    for name, part, rules in (("settings", settings, _SETTING_RULES),
                              ("executor", executor, _EXECUTOR_RULES)):
        if not isinstance(part, dict):
            raise corrupt(f"'{name}' must be an object, got {json.dumps(part)[:40]}")
        unknown = set(part) - set(rules)
        if unknown:
            raise corrupt(f"unknown {name} keys {sorted(unknown)}; allowed: {sorted(rules)}")
    problem = _settings_problem(settings) or _executor_problem(
        {k: executor.get(k) for k in TUNE_EXECUTOR_OPTIONS})
    if problem is not None:
        raise corrupt(problem.replace("--", "", 1).replace("-", "_"))
    return settings, executor


def _check_tune_options(args) -> None:
    """Options that need another option, and files that must exist, before any work."""
    from taskspace_fsmc.inputs import read_bounded

    tls = [k for k in ("tls_ca", "tls_cert", "tls_key") if getattr(args, k) is not None]
    if tls and args.dask_scheduler is None:
        raise UserError(f"taskspace-fsmc tune: {', '.join(map(_option, tls))} need "
                        f"--dask-scheduler tls://HOST:PORT (a local cluster uses no TLS)")
    if args.tls_key is not None and args.tls_cert is None:
        raise UserError("taskspace-fsmc tune: --tls-key needs --tls-cert (the key of that "
                        "certificate)")
    for key in tls:
        try:
            read_bounded(getattr(args, key), 1 << 20, f"{_option(key)} file")
        except TaskspaceFsmcError as exc:
            raise UserError(f"taskspace-fsmc tune: {exc}") from None
    if args.overwrite and args.resume is not None:
        raise UserError("taskspace-fsmc tune: --overwrite starts a new run; it cannot go with "
                        "--resume, which continues one")


def cmd_tune(args) -> int:
    from taskspace_fsmc.outdir import OutputFolder

    folder = args.resume if args.resume is not None else args.out
    if folder is None:
        raise UserError("taskspace-fsmc tune: --out DIR is required (or --resume DIR to "
                        "continue an interrupted run)")
    _check_tune_options(args)
    if args.resume is not None and not Path(folder).is_dir():
        from taskspace_fsmc.errors import CheckpointNotFoundError

        raise CheckpointNotFoundError(
            f"{folder} holds no tuning run to resume (no such folder); --resume takes the "
            f"--out folder of an interrupted 'taskspace-fsmc tune' run")
    # the lock first: a live run's folder (its --resume included) is refused, naming it
    with OutputFolder(folder, option="--resume" if args.resume is not None else "--out"):
        return _run_tune(args)


def _run_tune(args) -> int:
    import os
    from dataclasses import replace

    from taskspace_fsmc import resources
    from taskspace_fsmc.errors import AllEvaluationsFailedError, BudgetWarning
    from taskspace_fsmc.io import atomic_write_json
    from taskspace_fsmc.lifecycle import exit_status
    from taskspace_fsmc.tuning import (
        GainBounds,
        TuningObjective,
        cost_weights,
        tune,
        write_tuning_outputs,
    )
    from taskspace_fsmc.tuning.executors import WORKER_TIMEOUT_S, make_executor
    from taskspace_fsmc.tuning.parameterizations import (
        parameterization_for,
        search_bounds,
        start_gains,
    )

    _tune_settings(args)
    args.controller = _tuned_controller(args.controller)
    if args.budget < 1 or args.population < 4:
        raise UserError("--budget must be >= 1 and --population >= 4")
    if args.pareto is not None:  # refused before any set-up
        from taskspace_fsmc.tuning.pareto import check_budget

        check_budget(args.pareto, args.budget, args.population, "--pareto", "--budget")
    if args.resume is not None:  # a damaged checkpoint is found now, not after the set-up
        from taskspace_fsmc.tuning.checkpoint import read_checkpoint

        read_checkpoint(args.resume)
    chosen = cost_weights(args.cost)
    weights = replace(chosen, rms_torque=args.torque_weight,
                      torque_violation=args.violation_weight,
                      chattering=(chosen.chattering if args.chattering_weight is None
                                  else args.chattering_weight),
                      chattering_growth=(chosen.chattering_growth
                                         if args.chattering_growth_weight is None
                                         else args.chattering_growth_weight))
    paper_scenario = (args.robot == "two_link" and args.task is None and args.frame is None
                      and args.q0 is None and not args.lock)
    if paper_scenario:
        from taskspace_fsmc.paper import arm as paper
        from taskspace_fsmc.paper.scenario import PaperScenario, paper_rollout_spec, table_gains

        rollout = paper_rollout_spec(PaperScenario(), args.disturbance or "challenging",
                                     args.duration, args.samples, args.aggregate)
        start = table_gains(paper.TABLE_II, fuzzy=True)
        limits = load_robot_limits("two_link")
    else:
        from taskspace_fsmc.experiment import ExperimentSpec, tuning_setup

        spec = ExperimentSpec(robot=args.robot, frame=args.frame, task=args.task,
                              disturbance=args.disturbance or "constant",
                              q0=tuple(args.q0) if args.q0 is not None else None,
                              locked_joints=dict(args.lock or []),
                              allow_nonphysical_inertia=bool(args.allow_nonphysical_inertia),
                              check_reference=not getattr(args, "no_reference_check", False))
        if args.duration is not None:
            spec = replace(spec, duration_s=args.duration,
                           settling_window_s=min(1.0, args.duration / 2))
        rollout, start, limits = tuning_setup(spec, args.samples, args.aggregate)
    import numpy as np

    # the default gains' A couples the axes as the task inertia does: dropping its
    # off-diagonal terms can destabilise the start, so it is searched in full (Cholesky)
    coupled = not np.allclose(start.A, np.diag(np.diag(start.A)), rtol=0, atol=1e-12)
    parameterization = parameterization_for(args.controller, len(start.lam),
                                            full_A=args.full_A or coupled)
    fsmc_start, start = start, start_gains(parameterization, start)
    resources.check_tuning(args.population, len(parameterization.names()), args.samples,
                           rollout.settings.n_steps, len(rollout.axes or "xyz"))
    print("evaluating the start gains and the stability bounds along the motion ...",
          file=sys.stderr)
    objective = TuningObjective(rollout, parameterization, weights, torque_limits=limits,
                                reference_gains=start)
    # the paper's arm keeps the paper's box; any other arm is searched at its own scale
    user_box = None if paper_scenario else GainBounds.around(fsmc_start)
    bounds = search_bounds(objective, start, user=user_box, margin=args.margin)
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
    timeout = args.worker_timeout if args.worker_timeout is not None else WORKER_TIMEOUT_S
    executor = make_executor(workers, args.dask_scheduler, args.local_dask is not None, security,
                             timeout_s=timeout)
    interrupted = False
    try:
        print(f"{'resuming' if args.resume else 'tuning'} {args.controller} with "
              f"{args.optimizer} on "
              f"{executor.description}: budget {args.budget}, population {args.population}, "
              f"seed {args.seed}", file=sys.stderr)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", BudgetWarning)
            options = {"tol": args.tol} if args.tol is not None else {}
            if args.pareto is not None:
                from taskspace_fsmc.tuning.pareto import pareto_front

                front = pareto_front(
                    objective, bounds, runs=args.pareto, budget=args.budget,
                    population=args.population, seed=args.seed, start=start,
                    marks=_pareto_marks(paper_scenario, start), executor=executor,
                    progress=not args.no_progress, log_dir=args.out, resume_from=args.resume,
                    log=lambda msg: print(msg, file=sys.stderr), optimizer=args.optimizer)
                result = front.runs[0]
            else:
                result = tune(objective, bounds, budget=args.budget,
                              population=args.population, seed=args.seed, executor=executor,
                              start=start, progress=not args.no_progress, log_dir=args.out,
                              resume_from=args.resume, optimizer=args.optimizer, **options)
        _note_budget_warnings(caught)
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM, SIGHUP: the checkpoint is saved
        interrupted = True
        executor.terminate()
        print(_interrupted_message(args.out, exc), file=sys.stderr)
        return exit_status(exc)
    finally:
        if not interrupted:
            executor.close()
    if result.failures == result.nfev:
        first = result.failed_evaluations[0].reason if result.failed_evaluations else "?"
        raise AllEvaluationsFailedError(
            f"all {result.nfev} rollouts failed, so there are no best gains (first: "
            f"{first[:160]}); no best_gains.json written. Check the cost weights and the "
            f"scenario (e.g. --torque-weight so large that every cost overflows)")
    write_tuning_outputs(result, args.out)
    binding = bounds.binding(result.parameter_names, parameterization.encode(result.gains))
    from taskspace_fsmc.viz.figures import save
    from taskspace_fsmc.viz.tuning_figures import convergence_figure

    if args.pareto is not None:
        return _write_pareto(front, Path(args.out))
    save(convergence_figure({args.optimizer: result.iterations}),
         Path(args.out) / "convergence.png")
    atomic_write_json(args.out / "tuning.json", {
        "robot": args.robot, "controller": args.controller, "optimizer": args.optimizer,
        "budget": args.budget, "population": args.population,
        "seed": args.seed, "executor": result.executor, "wall_time_s": result.wall_time_s,
        "nfev": result.nfev, "failed_rollouts": result.failures, "message": result.message,
        "replayed_evaluations": result.replayed_evaluations,
        "cost": args.cost, "cost_name": weights.name, "weights": weights.__dict__,
        "start_reference": (None if objective.reference is None
                            else objective.reference.__dict__),
        "binding_bounds": binding, "best": result.best_gains_json()})
    replayed = (f", {result.replayed_evaluations} replayed from the checkpoint"
                if args.resume else "")
    print(f"best cost {result.cost:.6g} (MRSE {_mm(result.evaluation.mrse_m)} mm) after "
          f"{result.nfev} rollouts ({result.failures} failed{replayed}) in "
          f"{result.wall_time_s:.1f} s; wrote {args.out / 'best_gains.json'}")
    print(_binding_summary(binding))
    return 0


def _pareto_marks(paper_scenario: bool, start) -> dict:
    """The gains a front marks: the paper's tables on its arm, else the start gains."""
    if not paper_scenario:
        return {"start gains": start}
    from taskspace_fsmc.paper import arm as paper
    from taskspace_fsmc.paper.scenario import table_gains

    return {"Table II": table_gains(paper.TABLE_II, fuzzy=True),
            "Table III": table_gains(paper.TABLE_III, fuzzy=True)}


def _write_pareto(front, out: Path) -> int:
    """pareto.json, pareto_points.json, pareto.png and the runs' convergence."""
    from taskspace_fsmc.tuning.pareto import write_pareto_outputs
    from taskspace_fsmc.viz.figures import save
    from taskspace_fsmc.viz.tuning_figures import convergence_figure, pareto_figure

    write_pareto_outputs(front, out)
    save(pareto_figure(front), out / "pareto.png")
    save(convergence_figure({f"scalarisation {s.index}": r.iterations
                             for s, r in zip(front.scalarisations, front.runs, strict=True)},
                            relative=True), out / "convergence.png")
    F = front.objectives()[front.front]
    print(f"Pareto front: {len(front.front)} non-dominated of {len(front.points)} evaluated "
          f"points ({front.failures} failed) from {len(front.runs)} scalarisations; MRSE "
          f"{F[:, 0].min() * 1e3:.4g}-{F[:, 0].max() * 1e3:.4g} mm, RMS torque "
          f"{F[:, 1].min():.4g}-{F[:, 1].max():.4g} N m, chattering {F[:, 2].min():.3g}-"
          f"{F[:, 2].max():.3g} N m; wrote {out / 'pareto.json'} and {out / 'pareto.png'}")
    return 0


def _binding_summary(binding: list[dict]) -> str:
    """One line: the bounds the best point sits on (within 1 % of the box's width)."""
    if not binding:
        return "no bound binds: the best point is inside the search box"
    parts = [f"{b['name']} {b['side']} {b['value']:.4g} ({b['source']})" for b in binding]
    widen = any(b["source"] == "search box" for b in binding)
    return ("bounds that bind (within 1 % of the width): " + ", ".join(parts)
            + ("; a wider search box may give a better point" if widen else ""))


def _note_budget_warnings(caught: list) -> None:
    """One "note:" line per BudgetWarning of the run; other warnings are shown as usual."""
    from taskspace_fsmc.errors import BudgetWarning

    for w in caught:
        if issubclass(w.category, BudgetWarning):
            print(f"note: {w.message}", file=sys.stderr)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)


def _mm(value: float | None) -> str:
    return "n/a" if value is None else f"{value * 1e3:.4g}"


def _interrupted_message(out: Path, exc: BaseException | None = None) -> str:
    """One line: what the checkpoint holds and the command that continues the run."""
    from taskspace_fsmc.errors import ResumeError
    from taskspace_fsmc.lifecycle import Terminated, signal_name
    from taskspace_fsmc.tuning.checkpoint import checkpoint_path, read_checkpoint

    how = f" by {signal_name(exc)}" if isinstance(exc, Terminated) else ""

    try:
        nfev = read_checkpoint(out).nfev if checkpoint_path(out).is_file() else 0
    except ResumeError:
        nfev = 0
    if nfev == 0:
        return (f"taskspace-fsmc: interrupted{how} before the first batch was saved; nothing "
                f"to resume in {out}, run the command again")
    return (f"taskspace-fsmc: interrupted{how}; {nfev} evaluations are saved in "
            f"{checkpoint_path(out)}; continue with: taskspace-fsmc tune --resume {out}")


def load_robot_limits(name: str):
    from taskspace_fsmc.robots import load_robot

    return load_robot(name).effort_limits


def cmd_inspect(args) -> int:
    import numpy as np

    from taskspace_fsmc.robots import check_task, load_robot

    robot = load_robot(args.robot, frame=args.frame, estimated=args.estimated,
                       locked_joints=_locks(args),
                       allow_nonphysical_inertia=bool(args.allow_nonphysical_inertia))
    task = robot.task_model(axes=args.axes)
    check_task(robot.model, robot.frame, task.axes)
    q = robot.configuration(args.q, "--q")
    qd = np.zeros(task.nv) if args.qd is None else args.qd
    task.check_state(q, qd)
    terms = task.evaluate(q, qd)
    out = {
        "robot": robot.name, "frame": task.frame, "axes": list(task.axes), "reference_frame":
        "world (LOCAL_WORLD_ALIGNED)", "q": robot.angles(q).tolist(), "qd": qd.tolist(),
        "joints": robot.joint_names, "locked_joints": robot.locked_joints,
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


def cmd_plot(args) -> int:
    from taskspace_fsmc.outdir import OutputFolder
    from taskspace_fsmc.saved_run import load_run
    from taskspace_fsmc.stability import has_sliding_gains

    run = load_run(args.run)
    out = args.run if args.out is None else args.out
    if run.stability_trace is None and has_sliding_gains(run.result.gains):
        print(f"taskspace-fsmc: note: {args.run / 'timeseries.npz'} holds no stability trace "
              "(written by an older taskspace-fsmc): no stability figure", file=sys.stderr)
    from taskspace_fsmc.viz.figures import write_run_figures

    with OutputFolder(out):
        paths = write_run_figures(run.result, run.robot, out, run.settling_window_s,
                                  trace=run.stability_trace)
    print(f"{run.robot} {run.result.controller}: wrote {len(paths)} figures and "
          f"{out / 'figures.md'}")
    return 0


COMMANDS = {"reproduce": cmd_reproduce, "simulate": cmd_simulate, "tune": cmd_tune,
            "plot": cmd_plot, "inspect": cmd_inspect}


def _given_options(parser: argparse.ArgumentParser, argv: list[str]) -> set[str]:
    """The destinations of the options written on the command line (not their defaults)."""
    given: set[str] = set()
    words = {w.split("=", 1)[0] for w in argv if w.startswith("-")}
    for action in parser._actions:  # the subcommands' options are one level down
        choices = getattr(action, "choices", None)
        if not isinstance(choices, dict):
            continue
        for subparser in choices.values():
            if not isinstance(subparser, argparse.ArgumentParser):
                continue
            for a in subparser._actions:
                if any(o in words for o in a.option_strings):
                    given.add(a.dest)
    return given


#: the variables with which a user chooses OpenBLAS' thread count; any one set is respected
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")


def one_blas_thread() -> None:
    """Let NumPy's and SciPy's OpenBLAS run on the calling thread only (unless the user chose).

    Every matrix of a command is at most nv x nv, far below the size at which BLAS threads pay;
    but each of the two OpenBLAS copies (NumPy's, SciPy's) starts a worker per core that
    spins after each call, on the core the compiled run, the imports and the second figure
    process need: 0.2-0.45 s of a 60 s Panda ``simulate`` (3 alternating rounds). Takes
    effect only before NumPy is first imported, as at the start of :func:`main`.
    """
    if not any(name in os.environ for name in BLAS_THREAD_VARIABLES):
        os.environ["OPENBLAS_NUM_THREADS"] = "1"


def main(argv: list[str] | None = None) -> int:
    one_blas_thread()
    from taskspace_fsmc.lifecycle import forget_handled_interrupt

    status = _run_command(argv)
    forget_handled_interrupt()  # any interruption was handled: the status above is the exit's
    return status


def _run_command(argv: list[str] | None) -> int:
    from taskspace_fsmc import resources
    from taskspace_fsmc.lifecycle import Terminated, exit_status, termination_as_interrupt

    parser = build_parser()
    try:
        # run as the program (argv None), a signal after the command has finished is ignored
        with termination_as_interrupt(ignore_after=argv is None):
            args = parser.parse_args(argv)
            args.given = _given_options(parser, argv if argv is not None else sys.argv[1:])
            resources.set_memory_limit(getattr(args, "max_memory", None))
            try:
                return COMMANDS[args.command](args)
            finally:
                resources.set_memory_limit(None)
    except (UserError, TaskspaceFsmcError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        prefix = "" if isinstance(exc, UserError) else f"taskspace-fsmc: {type(exc).__name__}: "
        print(f"{prefix}{message}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt as exc:
        how = f" by {exc.args[0]}" if isinstance(exc, Terminated) else ""
        print(f"taskspace-fsmc: interrupted{how}", file=sys.stderr)
        return exit_status(exc)
    except (OSError, MemoryError, RecursionError) as exc:  # the system's refusal, in a line
        message = str(exc).splitlines()[0] if str(exc) else "no details"
        print(f"taskspace-fsmc: {type(exc).__name__}: {message}", file=sys.stderr)
        return EXIT_USER_ERROR


if __name__ == "__main__":
    sys.exit(main())
