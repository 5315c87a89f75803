"""One control tick, timed as a user's 1 kHz loop calls it.

Rows, per arm (Panda: 7-DOF redundant, UR5: 6-DOF), FSMC with the default gains and posture:

- ``Python tick``: ``loop(q, qd, t)`` with ``engine="python"``, everything included (checks,
  reference, model terms, control law, limits).
- ``compiled tick``: the same call with ``engine="compiled"`` (one C++ call: the same checks,
  the reference sampled in C++, the rollout kernel's law), held to at most twice
  ``computeAllTerms``.
- ``idiomatic step``: the control part of the loop a user writes first
  (benchmarks/rollout.py's ``baseline_loop``: forward kinematics of the plant, the
  estimate's terms, the FSMC law), the baseline the Python tick is held to.
- ``Circle.sample``: the reference at one time.
- ``computeAllTerms``: one Python-bound ``pinocchio.computeAllTerms`` on the same model, the
  floor the compiled tick is held to (at most twice it); the two are timed in alternating
  blocks of 1,000 calls, so their ratio is not skewed by the load of a shared machine.

Each is timed per call over ``--ticks`` calls (default 100,000; a quarter of that for the
idiomatic step and ``Circle.sample``) and reported as p50 / p99 / p99.9 / max in
microseconds, plus the ratios the targets are stated in. The states visited are those of a
closed-loop run (the arm moving on its default circle), so branches (damping, fuzzy regions)
are exercised as in use.

Usage::

    python -m benchmarks.tick               # Panda and UR5, 100,000 ticks
    python -m benchmarks.tick --ticks 20000 --arms panda
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pinocchio as pin

import taskspace_fsmc as tf
from benchmarks.rollout import textbook_control
from taskspace_fsmc import experiment
from taskspace_fsmc.simulation import compiled
from taskspace_fsmc.simulation.python_loop import Plant


def visited_states(arm: str, n: int) -> tuple[tf.ControlLoop, np.ndarray, np.ndarray]:
    """The Python loop and n states of its own closed-loop run (repeated if n exceeds it)."""
    loop = tf.ControlLoop.from_defaults(arm, duration_s=4.0, engine="python")
    spec = experiment.ExperimentSpec(robot=arm, duration_s=4.0)
    robot, plant_model, _ = experiment.build_models(spec)
    plant = Plant(plant_model, experiment.build_disturbance(spec, plant_model))
    q, qd = loop.q0.copy(), np.zeros(len(loop.joint_names))
    qs, qds = [], []
    loop.reset()
    for k in range(min(n, 4000)):
        qs.append(q)
        qds.append(qd)
        tau = loop(q, qd, k * loop.dt, measurement=plant_model.measure(q, qd))
        q, qd = plant.step(k * loop.dt, q, qd, tau, loop.dt, "rk4")
    reps = -(-n // len(qs))
    return loop, np.tile(np.array(qs), (reps, 1))[:n], np.tile(np.array(qds), (reps, 1))[:n]


def timed(fn, n: int) -> np.ndarray:
    """Microseconds per call, one sample per call."""
    out = np.empty(n)
    clock = time.perf_counter
    for k in range(n):
        start = clock()
        fn(k)
        out[k] = clock() - start
    return out * 1e6


def timed_alternately(fns: dict, n: int, block: int = 1000) -> dict[str, np.ndarray]:
    """Microseconds per call of each fn, timed in alternating blocks of ``block`` calls, so
    that rows compared by a ratio see the same load of a shared machine."""
    out = {name: np.empty(n) for name in fns}
    clock = time.perf_counter
    for start in range(0, n, block):
        for name, fn in fns.items():
            samples = out[name]
            for k in range(start, min(start + block, n)):
                t0 = clock()
                fn(k)
                samples[k] = clock() - t0
    return {name: us * 1e6 for name, us in out.items()}


def idiomatic_step(loop: tf.ControlLoop):
    """The control part of benchmarks/rollout.py's baseline loop, for one tick (FSMC)."""
    model = loop.controller.model
    control = textbook_control(model.model, model.frame, model.rows, loop.controller.gains,
                               fuzzy=True)
    return lambda q, qd, t: control(q, qd, loop.reference.sample(t))


def measure(loop: tf.ControlLoop, fast: tf.ControlLoop | None, step, qs: np.ndarray,
            qds: np.ndarray, data, ticks: int) -> dict[str, np.ndarray]:
    """The rows of the table for one arm (``fast``: the compiled loop, None if not built)."""
    model = loop.controller.model.model
    rows = {
        "Python tick": timed(lambda k: loop(qs[k], qds[k], (k + 1) * loop.dt), ticks),
        "idiomatic step": timed(lambda k: step(qs[k], qds[k], k * loop.dt), ticks // 4),
        "Circle.sample": timed(lambda k: loop.reference.sample(k * loop.dt), ticks // 4),
    }
    floor = {"computeAllTerms": lambda k: pin.computeAllTerms(model, data, qs[k], qds[k])}
    if fast is not None:  # the compiled tick and its floor, alternately
        fast.reset()
        floor["compiled tick"] = lambda k: fast(qs[k], qds[k], (k + 1) * fast.dt)
    rows.update(timed_alternately(floor, ticks))
    return rows


def stats(us: np.ndarray) -> str:
    p50, p99, p999 = np.percentile(us, [50, 99, 99.9])
    return f"{p50:9.1f} {p99:9.1f} {p999:9.1f} {us.max():9.1f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arms", default="panda,ur5")
    parser.add_argument("--ticks", type=int, default=100_000)
    args = parser.parse_args(argv)
    print(f"microseconds per call ({args.ticks} ticks; p50 p99 p99.9 max)")
    print(f"{'arm':6s} {'row':18s} {'p50':>9s} {'p99':>9s} {'p99.9':>9s} {'max':>9s}")
    for arm in args.arms.split(","):
        loop, qs, qds = visited_states(arm, args.ticks)
        data = loop.controller.model.model.createData()
        step = idiomatic_step(loop)
        loop.reset()
        fast = None
        if compiled.available():
            fast = tf.ControlLoop.from_defaults(arm, duration_s=4.0, engine="compiled")
        rows = measure(loop, fast, step, qs, qds, data, args.ticks)
        for name, us in rows.items():
            print(f"{arm:6s} {name:18s} {stats(us)}")
        tick, base = np.median(rows["Python tick"]), np.median(rows["idiomatic step"])
        floor = np.median(rows["computeAllTerms"])
        print(f"{arm:6s} Python tick / idiomatic step = {tick / base:.2f} (target <= 1); "
              f"Circle.sample p50 {np.median(rows['Circle.sample']):.1f} us (target < 5)")
        if fast is None:
            print(f"{arm:6s} compiled tick: the kernel is not built ({compiled.IMPORT_ERROR})")
        else:
            ratio = np.median(rows["compiled tick"]) / floor
            print(f"{arm:6s} compiled tick / computeAllTerms = {ratio:.2f} (target <= 2, "
                  f"medians; the Python tick's is {tick / floor:.1f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
