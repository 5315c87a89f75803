"""CPU cost of drawing the ten figures of a run, per figure and arm, against a baseline.

``taskspace-fsmc simulate --duration 60`` writes ten PNGs (``viz.figures.figure_builders``,
each saved with ``save(fig, path, crop=False)`` as ``write_run_figures`` does). This times,
per arm and figure, the build (the builder: a Figure laid out) and the save (drawing it on
an Agg canvas and encoding the PNG) in CPU seconds (``time.process_time``: a shared
machine's other load does not count). Each pass draws the ten once, in a process forked
from one that ran the experiment and imported matplotlib, as write_run_figures' processes
do: so the first figures pay the font and text caches, as in the command. Per figure, the
least of ``--repeats`` passes; ``least pass``: the least total of one pass.

Both trees are timed in the same run, each in its own interpreter (``--worker``): the
package of this checkout and a baseline (``--baseline REV``, default: the merge base with
``main``), exported with ``git archive`` to a temporary directory, with this checkout's
compiled kernel copied in. Each worker runs the same experiment (the simulation is not
timed); the two trees' passes alternate. The table: before (baseline), after (this
tree) and after / before.

    python -m benchmarks.figures                          # panda, two_link, ur5: 60 s runs
    python -m benchmarks.figures --arms panda --repeats 5 --png /tmp/figs
    python -m benchmarks.figures --baseline none          # this tree only

With an editable install (scikit-build-core), set ``SKBUILD_EDITABLE_SKIP`` to its build
directory so that the trees on ``PYTHONPATH`` are the ones imported; each worker checks the
package it imported is under its tree.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FIGURES = ("trajectory", "errors", "error_norm", "torques", "joints", "torque_spectrum",
           "disturbance", "phase", "sliding", "stability")


def prepare(arm: str, duration: float):
    """The figure builders of a run of ``arm`` (the simulation is not timed)."""
    from taskspace_fsmc import experiment
    from taskspace_fsmc.viz import figures

    spec = experiment.ExperimentSpec(robot=arm, duration_s=duration, settling_window_s=1.0)
    out = experiment.run_experiment(spec)
    return figures.figure_builders(out.result, arm, spec.settling_window_s, out.plant,
                                   out.stability_trace)


def one_pass(builders: dict, target: Path) -> dict[str, list[float]]:
    """{key: [build s, save s]}: each figure built and saved once, in :data:`FIGURES`' order,
    in a process forked for it: as write_run_figures' processes do, each starts with
    matplotlib imported and nothing drawn yet (so it pays the font and text caches)."""
    from taskspace_fsmc.viz import figures

    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: time, report, leave without running the parent's cleanup
        os.close(read)
        times: dict[str, list[float]] = {}
        for key in FIGURES:
            if key in builders:
                t0 = time.process_time()
                fig = builders[key]()
                t1 = time.process_time()
                figures.save(fig, target / f"{key}.png", crop=False)
                times[key] = [t1 - t0, time.process_time() - t1]
                del fig
        with os.fdopen(write, "w") as pipe:
            pipe.write(json.dumps(times))
        os._exit(0)
    os.close(write)
    with os.fdopen(read) as pipe:
        text = pipe.read()
    _, status = os.waitpid(pid, 0)
    if status != 0:
        raise RuntimeError(f"the forked pass failed ({status})")
    return json.loads(text)


def worker(args: argparse.Namespace) -> int:
    """Run the experiment, then one pass per line read on stdin, its times on stdout."""
    import taskspace_fsmc

    tree = Path(args.tree).resolve()
    where = Path(taskspace_fsmc.__file__).resolve()
    if tree not in where.parents:
        print(f"imported {where}, not the tree {tree}: set SKBUILD_EDITABLE_SKIP",
              file=sys.stderr)
        return 2
    builders = prepare(args.arm, args.duration)
    with tempfile.TemporaryDirectory() as tmp:
        target = Path(args.png) if args.png else Path(tmp)
        target.mkdir(parents=True, exist_ok=True)
        print("ready", flush=True)
        for _ in sys.stdin:
            print(json.dumps(one_pass(builders, target)), flush=True)
    return 0


def export_baseline(rev: str, into: Path) -> Path:
    """The package (and robots/) at ``rev`` under ``into``, with this checkout's compiled
    kernel."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "taskspace_fsmc",
                              "robots"],
                             check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    # in the checkout, or in site-packages where an editable install builds it
    places = (ROOT / "taskspace_fsmc", Path(sysconfig.get_paths()["platlib"]) / "taskspace_fsmc")
    kernels = [k for place in places for k in sorted(place.glob("_kernel*.so"))]
    if not kernels:
        raise SystemExit("the compiled kernel is not built: the baseline would run without it")
    shutil.copy2(kernels[0], into / "taskspace_fsmc" / kernels[0].name)
    return into


class Worker:
    """A ``--worker`` interpreter on ``tree``, ready to time passes of one arm."""

    def __init__(self, tree: Path, arm: str, args: argparse.Namespace, label: str):
        env = dict(os.environ, PYTHONPATH=str(tree))
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--tree", str(tree),
               "--arm", arm, "--duration", str(args.duration)]
        if args.png:
            cmd += ["--png", str(Path(args.png) / label / arm)]
        self.label = f"{label} {arm}"
        self.proc = subprocess.Popen(cmd, env=env, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True,
                                     cwd=tempfile.gettempdir())
        if self._line() != "ready":
            raise RuntimeError(f"{self.label}: the worker did not start")

    def _line(self) -> str:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"{self.label}: the worker ended (exit {self.proc.wait()})")
        return line.strip()

    def one_pass(self) -> dict[str, list[float]]:
        assert self.proc.stdin is not None
        self.proc.stdin.write("pass\n")
        self.proc.stdin.flush()
        return json.loads(self._line())

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait()


def best(passes: list[dict[str, list[float]]]) -> dict:
    """Per figure, the least build and the least save over the passes; and the least total
    of a pass."""
    figures = {key: [min(p[key][0] for p in passes), min(p[key][1] for p in passes)]
               for key in passes[0]}
    return {"figures": figures, "pass": min(sum(map(sum, p.values())) for p in passes)}


def measure(arm: str, trees: dict[str, Path], args: argparse.Namespace) -> dict[str, dict]:
    """{label: best(...)}: the trees' passes alternate, so a change in the machine's load
    falls on both."""
    workers = {label: Worker(tree, arm, args, label) for label, tree in trees.items()}
    passes: dict[str, list] = {label: [] for label in trees}
    try:
        for _ in range(args.repeats):
            for label, w in workers.items():
                passes[label].append(w.one_pass())
    finally:
        for w in workers.values():
            w.close()
    return {label: best(p) for label, p in passes.items()}


def table(arm: str, after: dict, before: dict | None) -> list[str]:
    rows = [f"{arm}: CPU s per figure, least of the passes (build + save)",
            f"  {'figure':<16}" + (f"{'before':>20}" if before else "") + f"{'after':>20}"
            + ("   after/before" if before else "")]
    total_a, total_b = 0.0, 0.0
    for key in FIGURES:
        if key not in after["figures"]:
            continue
        ba, sa = after["figures"][key]
        total_a += ba + sa
        line = f"  {key:<16}"
        if before:
            bb, sb = before["figures"][key]
            total_b += bb + sb
            line += f"{bb:>8.3f} + {sb:.3f} = {bb + sb:.2f}"
        line += f"{ba:>8.3f} + {sa:.3f} = {ba + sa:.2f}"
        if before:
            line += f"   {(ba + sa) / (bb + sb):>6.2f}"
        rows.append(line)
    line = f"  {'total':<16}" + (f"{total_b:>20.2f}" if before else "") + f"{total_a:>20.2f}"
    if before:
        line += f"   {total_a / total_b:>6.2f}"
    rows.append(line)
    line = f"  {'least pass':<16}" + (f"{before['pass']:>20.2f}" if before else "")
    line += f"{after['pass']:>20.2f}"
    if before:
        line += f"   {after['pass'] / before['pass']:>6.2f}"
    rows.append(line)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arms", nargs="+", default=["panda", "two_link", "ur5"])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--repeats", type=int, default=5, help="passes per tree")
    parser.add_argument("--baseline", default=None,
                        help="git revision to compare with (default: merge base with main; "
                             "'none': this tree only)")
    parser.add_argument("--png", default=None, help="also keep the PNGs under this directory")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--tree", default=str(ROOT), help=argparse.SUPPRESS)
    parser.add_argument("--arm", default="panda", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        return worker(args)
    rev = args.baseline
    if rev is None:
        rev = subprocess.run(["git", "-C", str(ROOT), "merge-base", "HEAD", "main"],
                             check=True, capture_output=True, text=True).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        base = None if rev == "none" else export_baseline(rev, Path(tmp))
        if base is not None:
            print(f"before: {rev[:12]} (exported); after: {ROOT}")
        trees = {"after": ROOT} if base is None else {"before": base, "after": ROOT}
        for arm in args.arms:
            timed = measure(arm, trees, args)
            print("\n".join(table(arm, timed["after"], timed.get("before"))), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
