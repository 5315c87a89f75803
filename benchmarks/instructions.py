"""Instructions per call of the Python paths against their idiomatic baselines (callgrind).

Wall-clock ratios on this project's shared 2-core machines move from run to run: the same
code measured 0.93 to 1.09 times its baseline in ``benchmarks/tick.py`` on one day. Valgrind's
callgrind counts the instructions a call executes instead, and gives the same count for the
same code and inputs whatever else the machine runs. For code like these paths, whose time
goes to the interpreter and to small NumPy and Pinocchio calls, the instruction count follows
the CPU time; it does not see cache misses or branch mispredictions, so it is a companion to
the timed benchmarks, not a replacement. Rows, per arm:

- ``Python tick`` / ``idiomatic step``: the two rows of ``benchmarks/tick.py`` (``ControlLoop``
  with ``engine="python"``, everything included, against the control step a user writes
  first), on the same states of a closed-loop run; and ``Circle.sample``.
- ``Python engine`` / ``idiomatic loop``: ``simulate(engine="python")`` per 1 ms step
  against ``benchmarks/rollout.py``'s ``baseline_loop``, on its FSMC scenarios (the
  ``python engine`` rows of ``benchmarks/commands.py``). ``+ null space``: the same loop with
  the textbook null-space posture term that the toolkit's controllers have on a redundant arm
  (UR5 and Panda with a position task; on two_link it is the loop itself), so the engine's
  ratio to it compares the same control work.

Each count is ``(I(2n) - I(n)) / n``: a worker process runs n calls, another 2n, with the
instrumentation switched on only around the calls (``callgrind_control``), so start-up and
the switching cancel. Needs ``valgrind`` (Debian's package) on the PATH; takes a few minutes.

    python -m benchmarks.instructions      # tick: panda, ur5; engine: two_link, ur5, panda
    python -m benchmarks.instructions --calls 500 --tick-arms panda --engine-arms ur5
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

#: the measured kinds: (label, what one call is)
KINDS = {"tick": "Python tick", "step": "idiomatic step", "sample": "Circle.sample",
         "engine": "Python engine", "loop": "idiomatic loop",
         "loop+null": "+ null space"}
_COLLECTED = re.compile(r"Collected\s*:\s*(\d+)")


def _instrument(on: bool) -> None:
    subprocess.run(["callgrind_control", "-i", "on" if on else "off", str(os.getpid())],
                   capture_output=True, check=False)


def worker(kind: str, arm: str, n: int) -> None:
    """n calls of ``kind`` on ``arm``, counted: the set-up and a warm-up are not."""
    import numpy as np

    if kind in ("tick", "step", "sample"):
        from benchmarks.tick import idiomatic_step, visited_states

        loop, qs, qds = visited_states(arm, max(n, 1) + 30)
        step = idiomatic_step(loop)
        calls = {"tick": lambda k: loop(qs[k], qds[k], (k + 1) * loop.dt),
                 "step": lambda k: step(qs[k], qds[k], k * loop.dt),
                 "sample": lambda k: loop.reference.sample(k * loop.dt)}
        call = calls[kind]
        loop.reset()
        for k in range(30):  # first calls: caches, lazy imports
            call(k)
        loop.reset()
        _instrument(True)
        for k in range(n):
            call(k)
        _instrument(False)
        return
    import taskspace_fsmc as tf
    from benchmarks.rollout import baseline_loop, scenarios

    found = [s for s in scenarios() if s[0] == arm]
    if not found:
        raise SystemExit(f"no scenario named {arm}")
    _, plant, est, q0, ref, dist, gains = found[0]
    g = gains["fsmc"]
    controller = tf.FuzzySlidingModeController(est, g)

    def run(steps: int) -> None:
        duration = steps * 1e-3
        if kind == "engine":
            tf.simulate(plant, controller, ref, dist, q0=q0, engine="python",
                        settings=tf.SimulationSettings(duration_s=duration))
        else:
            baseline_loop(plant.model, est.model, plant.frame, plant.rows, g, True, ref, dist,
                          np.asarray(q0), duration, null_space=kind == "loop+null")

    run(20)
    _instrument(True)
    run(n)
    _instrument(False)


def count(kind: str, arm: str, n: int) -> int:
    """Instructions of n calls (plus the fixed cost of the switching) in a worker process."""
    cmd = ["valgrind", "--tool=callgrind", "--instr-atstart=no", "--callgrind-out-file=/dev/null",
           sys.executable, "-m", "benchmarks.instructions", "--worker", kind, arm, str(n)]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    found = _COLLECTED.findall(done.stderr)
    if done.returncode != 0 or not found:
        raise SystemExit(f"valgrind failed ({done.returncode}) for {kind} {arm}:\n"
                         f"{done.stderr[-2000:]}")
    return int(found[-1])


def per_call(kind: str, arm: str, n: int) -> float:
    return (count(kind, arm, 2 * n) - count(kind, arm, n)) / n


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tick-arms", default="panda,ur5")
    parser.add_argument("--engine-arms", default="two_link,ur5,panda")
    parser.add_argument("--calls", type=int, default=1000,
                        help="n of the tick rows (n and 2n calls; the engine rows: n / 4 steps)")
    parser.add_argument("--jobs", type=int, default=2, help="valgrind processes at a time")
    parser.add_argument("--worker", nargs=3, metavar=("KIND", "ARM", "N"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        kind, arm, n = args.worker
        worker(kind, arm, int(n))
        return 0
    if shutil.which("valgrind") is None or shutil.which("callgrind_control") is None:
        raise SystemExit("valgrind is not installed (Debian: apt-get install valgrind)")
    jobs = [(k, a, args.calls) for a in args.tick_arms.split(",") if a
            for k in ("tick", "step", "sample")]
    jobs += [(k, a, max(args.calls // 4, 10)) for a in args.engine_arms.split(",") if a
             for k in ("engine", "loop", "loop+null")]
    print(f"instructions per call (callgrind; n and 2n calls, n = {args.calls}, engine "
          f"rows n / 4 steps of 1 ms); {len(jobs) * 2} valgrind runs", flush=True)
    with ThreadPoolExecutor(args.jobs) as pool:
        counts = dict(zip(jobs, pool.map(lambda job: per_call(*job), jobs), strict=True))
    print(f"{'arm':9s} {'row':16s} {'instructions':>13s}")
    results = {(k, a): v for (k, a, _), v in counts.items()}
    for (kind, arm), value in results.items():
        print(f"{arm:9s} {KINDS[kind]:16s} {value:13,.0f}")
    for (kind, arm), value in results.items():
        base = {"tick": "step", "engine": "loop"}.get(kind)
        if base is not None:
            print(f"{arm:9s} {KINDS[kind]} / {KINDS[base]} = {value / results[(base, arm)]:.3f} "
                  "(target <= 1)")
        if kind == "engine" and ("loop+null", arm) in results:
            print(f"{arm:9s} {KINDS[kind]} / {KINDS['loop']} {KINDS['loop+null']} = "
                  f"{value / results[('loop+null', arm)]:.3f} (the same control work)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
