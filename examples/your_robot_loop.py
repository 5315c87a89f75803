"""The skeleton to adapt to a real torque interface: read the state, call the loop, send.

`FakeRobot` stands in for your robot's driver (here our own plant, integrated at 1 kHz);
replace its two methods with your interface's calls. The loop's safety checks raise on a
non-finite state, a stale or repeated timestamp, or a late tick: catch them and stop the
robot, never send a torque you did not compute.
"""

import time

import numpy as np

import taskspace_fsmc as tf
from taskspace_fsmc.simulation.python_loop import Plant

TICKS = 2000


class FakeRobot:
    """read_state() -> (q, qd, t); send_torque(tau). Yours talks to the hardware."""

    def __init__(self, robot: str, q0: np.ndarray, dt: float):
        self.plant = Plant(tf.load_robot(robot).task_model(), tf.NoDisturbance(3))
        self.q, self.qd, self.t, self.dt = q0.copy(), np.zeros(len(q0)), 0.0, dt

    def read_state(self):
        return self.q.copy(), self.qd.copy(), self.t

    def send_torque(self, tau: np.ndarray) -> None:
        self.q, self.qd = self.plant.step(self.t, self.q, self.qd, tau, self.dt, "rk4")
        self.t += self.dt


loop = tf.ControlLoop.from_defaults("ur5", torque_rate_limit=1000.0)  # N m/s, like a drive
robot = FakeRobot("ur5", loop.q0, loop.dt)
loop.reset()
compute_us = []
try:
    for _ in range(TICKS):
        q, qd, t = robot.read_state()
        start = time.perf_counter()
        tau = loop(q, qd, t)               # joint torques in the order of loop.joint_names
        compute_us.append((time.perf_counter() - start) * 1e6)
        robot.send_torque(tau)
except (tf.ControlLoopInputError, tf.TickTimingError) as fault:
    print(f"stopping the robot: {fault}")   # a real loop commands zero torque or brakes here
    raise
p50, p99 = np.percentile(compute_us, [50, 99])
print(f"{TICKS} ticks ({loop.engine} engine): compute p50 {p50:.0f} us, p99 {p99:.0f} us, "
      f"max {max(compute_us):.0f} us; last error {np.linalg.norm(loop.command.e) * 1e3:.3f} mm")
