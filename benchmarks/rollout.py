"""How fast is a closed-loop step? Baseline loop, toolkit Python path, compiled kernel, floor.

For the paper's arm, UR5 and Panda with SMC and FSMC, prints microseconds per 1 ms control
step and simulated seconds per wall second for

  (a) baseline  an idiomatic loop a user would write: Python over Pinocchio calls, RK4;
  (b) python    the toolkit's Python path, taskspace_fsmc.simulate(engine="python");
  (c) kernel    the compiled kernel: simulate_compiled (one run, the Python sampling of the
                reference and disturbance included), and "batch": RolloutPlan.run of 8 gain
                sets on 1 thread, the scenario sampled once (the per-rollout cost of tuning);
  (d) floor     the Pinocchio calls one step needs, timed alone in C++ in the same process:
                4 ABA of the true model (RK4 stages) plus the estimated model's kinematics
                (with Jdot qd), joint Jacobians, CRBA and nonlinear effects;

and (d+) the floor plus what this formulation needs besides: the plant's kinematics with
velocity (the task-space sensor) and its frame Jacobian at every RK4 stage (u - J^T T_dx);
with the ratios against (a), (b) and (d), then the batch scaling of 32 rollouts on 1 and 2
threads (wall and CPU time: CPU ~ 2 x wall means both threads ran, and a speed-up below 2
then means the cores were shared with other work). All in one run, so the ratios hold for
this machine's load at that time.

    python benchmarks/rollout.py [--duration 2] [--batch 32]
"""

from __future__ import annotations

import argparse
import time
from functools import partial

import numpy as np
import pinocchio as pin

import taskspace_fsmc as tf
from taskspace_fsmc.controllers import default_gains
from taskspace_fsmc.controllers.gains import PostureGains
from taskspace_fsmc.paper import arm as paper
from taskspace_fsmc.paper.scenario import PaperScenario, table_gains
from taskspace_fsmc.simulation import compiled as kernel


def textbook_control(est: pin.Model, frame: str, rows, gains, fuzzy: bool,
                     posture: np.ndarray | None = None):
    """The control step a user writes first: the estimate's task-space terms, then the
    textbook SMC/FSMC law. Returns ``control(q, qd, ref, x=None, xdot=None) -> u``; without
    x and xdot the end effector is read from the estimate itself (a tick with no plant).

    ``posture`` (a redundant arm): also the textbook null-space term a user adds once the
    self-motion drifts, a joint PD toward ``posture`` with h, projected by the dynamically
    consistent N^T = I - J^T Jbar^T (Jbar = M^-1 J^T D_x), with the toolkit's default
    PostureGains (kp 25, kd 10) and without its joint-limit avoidance."""
    de, fe = est.createData(), est.getFrameId(frame)
    W = pin.LOCAL_WORLD_ALIGNED
    lam, K, A = np.asarray(gains.lam), np.asarray(gains.K), np.asarray(gains.A)
    zero = np.zeros(est.nv)
    posture_gains = PostureGains()
    kp, kd = posture_gains.kp, posture_gains.kd

    def control(q, qd, ref, x=None, xdot=None):
        pin.forwardKinematics(est, de, q, qd, zero)
        if x is None:
            pin.updateFramePlacement(est, de, fe)
            x = de.oMf[fe].translation[rows]
            xdot = pin.getFrameVelocity(est, de, fe, W).linear[rows]
        jdqd = pin.getFrameClassicalAcceleration(est, de, fe, W).linear[rows]
        J = pin.computeFrameJacobian(est, de, q, fe, W)[rows]
        M = pin.crba(est, de, q)
        M = np.triu(M) + np.triu(M, 1).T
        h = pin.nonLinearEffects(est, de, q, qd)
        MinvJT = np.linalg.solve(M, J.T)
        D = np.linalg.inv(J @ MinvJT)
        H = D @ (MinvJT.T @ h - jdqd)
        e, edot = x - ref.x, xdot - ref.xdot
        s = edot + lam * e
        sw = tf.fuzzy.switching_function(s, gains.gamma1, gains.gamma2) if fuzzy else np.sign(s)
        F = D @ (ref.xddot - lam * edot) + H - K * sw - A @ s
        if posture is None:
            return J.T @ F
        tau0 = M @ (-kp * (q - posture) - kd * qd) + h
        Jbar = MinvJT @ D
        return J.T @ F + tau0 - J.T @ (Jbar.T @ tau0)

    return control


def baseline_loop(plant: pin.Model, est: pin.Model, frame: str, rows, gains, fuzzy: bool,
                  reference, disturbance, q0, duration: float, dt: float = 1e-3,
                  null_space: bool = False) -> None:
    """What a user writes first: the textbook task-space SMC/FSMC and an RK4 plant.

    ``null_space``: with textbook_control's null-space posture term toward q0 where the arm
    is redundant (the toolkit's controllers have one there; on a square task it is None)."""
    dp, fp = plant.createData(), plant.getFrameId(frame)
    W = pin.LOCAL_WORLD_ALIGNED
    redundant = est.nv > len(rows)  # rows: the task's rows of the 6-D frame Jacobian
    control = textbook_control(est, frame, rows, gains, fuzzy,
                               np.array(q0, dtype=float) if null_space and redundant else None)
    q, qd = np.array(q0, dtype=float), np.zeros(plant.nv)

    def accel(q, qd, u, t):
        J = pin.computeFrameJacobian(plant, dp, q, fp, W)[rows]
        return pin.aba(plant, dp, q, qd, u - J.T @ disturbance(t))

    for k in range(int(round(duration / dt))):
        t = k * dt
        pin.forwardKinematics(plant, dp, q, qd)
        pin.updateFramePlacements(plant, dp)
        x = dp.oMf[fp].translation[rows]
        xdot = pin.getFrameVelocity(plant, dp, fp, W).linear[rows]
        u = control(q, qd, reference.sample(t), x, xdot)
        a1 = accel(q, qd, u, t)
        v2 = qd + 0.5 * dt * a1
        a2 = accel(q + 0.5 * dt * qd, v2, u, t + 0.5 * dt)
        v3 = qd + 0.5 * dt * a2
        a3 = accel(q + 0.5 * dt * v2, v3, u, t + 0.5 * dt)
        v4 = qd + dt * a3
        a4 = accel(q + dt * v3, v4, u, t + dt)
        q = q + dt / 6 * (qd + 2 * v2 + 2 * v3 + v4)
        qd = qd + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)


def scenarios():
    """(name, plant, estimate, q0, reference, disturbance, gains by kind)."""
    sc = PaperScenario()
    q0, _ = sc.initial_state()
    plant = tf.load_robot("two_link").task_model()
    est = tf.load_robot("two_link", estimated=True).task_model()
    yield ("two_link", plant, est, q0, sc.reference(), tf.ConstantDisturbance([5.0, 5.0]),
           {"smc": table_gains(paper.TABLE_II, False), "fsmc": table_gains(paper.TABLE_III, True)})
    for name in ("ur5", "panda"):
        robot = tf.load_robot(name)
        plant = robot.task_model()
        est = plant.with_model(tf.ModelPerturbation(mass_scale=1.1).estimated_model(robot.model))
        q0 = robot.home_q
        ref = tf.Circle(plant.position(q0) + np.array([0, 0.05, 0]), 0.05, 2.0, plane=(1, 2),
                        phase=-np.pi / 2, ramp=0.5)
        yield (name, plant, est, q0, ref, tf.ConstantDisturbance([2.0, 2.0, 2.0]),
               {k: default_gains(k, est, q0) for k in ("smc", "fsmc")})


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=2.0, help="simulated s per run")
    parser.add_argument("--batch", type=int, default=32, help="rollouts in the scaling test")
    parser.add_argument("--tuning-evals", type=int, default=0,
                        help="also time this many 10 s FSMC rollouts of the paper's Step 3 "
                             "(challenging disturbance) in batches of 25 on 2 threads, as a "
                             "tuner would run them (1000 for the issue's target)")
    args = parser.parse_args()
    if not kernel.available():
        raise SystemExit(f"the compiled kernel is not built: {kernel.IMPORT_ERROR}")
    T = args.duration
    settings = tf.SimulationSettings(duration_s=T)
    steps = settings.n_steps
    cls = {"smc": tf.SlidingModeController, "fsmc": tf.FuzzySlidingModeController}
    print(f"us per 1 ms closed-loop step ({T:g} s runs; sim s / wall s in brackets)")
    header = (f"{'arm':9s} {'ctrl':5s} {'(a) base':>14s} {'(b) python':>14s} "
              f"{'(c) kernel':>14s} {'(c) batch':>14s} {'(d) floor':>9s} {'(d+)':>6s} "
              f"{'a/batch':>7s} {'b/batch':>7s} {'c/d':>5s} {'batch/d':>7s} {'batch/d+':>8s}")
    print(header)
    print("-" * len(header))
    for name, plant, est, q0, ref, dist, gains in scenarios():
        problem = kernel._problem(plant, est)
        for kind in ("smc", "fsmc"):
            g = gains[kind]
            ctrl = cls[kind](est, g)
            base = timed(partial(baseline_loop, plant.model, est.model, plant.frame,
                                 plant.rows, g, kind == "fsmc", ref, dist, q0, T)) / steps
            py = timed(partial(tf.simulate, plant, ctrl, ref, dist, q0=q0, engine="python",
                               settings=settings)) / steps
            compiled = partial(kernel.simulate_compiled, plant, ctrl, ref, dist, q0=q0,
                               settings=settings)
            kern = min(timed(compiled) for _ in range(3)) / steps
            plan = kernel.RolloutPlan(plant, est, kind, ref, dist, q0, None, settings,
                                      settling_window=T / 2)
            batch = min(timed(partial(plan.run, [g] * 8, threads=1))
                        for _ in range(2)) / (8 * steps)
            args_floor = (q0, np.full(plant.nv, 0.1), np.ones(plant.nv), 20000)
            floor = min(problem.floor_us(*args_floor) for _ in range(3)) * 1e-6
            full = min(problem.floor_full_us(*args_floor) for _ in range(3)) * 1e-6
            row = [base, py, kern, batch]
            cells = " ".join(f"{v * 1e6:7.1f} [{1e-3 / v:4.0f}]" for v in row)
            print(f"{name:9s} {kind:5s} {cells} {floor * 1e6:9.2f} {full * 1e6:6.2f} "
                  f"{base / batch:7.1f} {py / batch:7.1f} {kern / floor:5.2f} "
                  f"{batch / floor:7.2f} {batch / full:8.2f}")
    print()
    name, plant, est, q0, ref, dist, gains = next(scenarios())
    B = args.batch
    base_g = paper.TABLE_III
    batch = [tf.FSMCGains(**{**base_g, "K": np.asarray(base_g["K"]) * f})
             for f in np.linspace(0.5, 1.5, B)]
    plan = kernel.RolloutPlan(plant, est, "fsmc", ref, dist, q0, None, settings,
                              settling_window=T / 2)
    times = {}
    for threads in (1, 2):
        cpu = time.process_time()
        times[threads] = timed(partial(plan.run, batch, threads=threads))
        cpu = time.process_time() - cpu
        print(f"batch of {B} FSMC rollouts ({T:g} s, two_link) on {threads} thread(s): "
              f"{times[threads]:.3f} s wall, {cpu:.3f} s CPU, "
              f"{times[threads] / (B * steps) * 1e6:.2f} us/step")
    print(f"speed-up 2 threads / 1: {times[1] / times[2]:.2f}x")
    per_10s = times[2] / B * (10.0 / T)
    print(f"estimate for tuning: 1000 evaluations of a 10 s rollout at 1 kHz on 2 threads "
          f"~ {1000 * per_10s:.0f} s of rollouts")
    if args.tuning_evals:
        tuning(plant, est, q0, args.tuning_evals)


def tuning(plant, est, q0, evals: int) -> None:
    """Rollouts as SAMBA asks for them: random FSMC gains around Table III, batch by batch."""
    sc = PaperScenario()
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    plan = kernel.RolloutPlan(plant, est, "fsmc", sc.reference(), sc.challenging_disturbance,
                              q0, None, tf.SimulationSettings(duration_s=10.0))
    prepared = time.perf_counter() - start
    done, ok = 0, 0
    while done < evals:
        size = min(25, evals - done)
        batch = [tf.FSMCGains(lam=rng.uniform(20, 120, 2), K=rng.uniform(50, 400, 2),
                              A=np.diag(rng.uniform(20, 200, 2)), gamma1=rng.uniform(0.05, 1),
                              gamma2=rng.uniform(0.05, 1)) for _ in range(size)]
        ok += sum(m["ok"] for m in plan.run(batch, threads=2))
        done += size
    total = time.perf_counter() - start
    print(f"tuning: {evals} FSMC rollouts of 10 s at 1 kHz (Step 3, challenging disturbance), "
          f"batches of 25 on 2 threads: {total:.1f} s ({prepared:.2f} s sampling the scenario "
          f"once), {ok} ran to the end")


if __name__ == "__main__":
    main()
