"""Drive the Panda in MuJoCo with taskspace_fsmc's FSMC, one tick at a time (5 s at 1 kHz)."""

import numpy as np

import taskspace_fsmc as tf
from taskspace_fsmc.simulation.mujoco_plant import MujocoPlant

DURATION = 5.0  # s
loop = tf.ControlLoop.from_defaults("panda", duration_s=DURATION)   # what simulate builds
robot = tf.load_robot("panda")
arm = robot.task_model()                                            # the true arm's kinematics
mujoco_arm = MujocoPlant(robot.urdf_path, arm, tf.NoDisturbance(3))  # URDF limits enforced
q, qd = loop.q0.copy(), np.zeros(len(loop.joint_names))
loop.reset()
worst = 0.0
for k in range(int(DURATION / loop.dt) + 1):
    t = k * loop.dt
    tau = loop(q, qd, t, measurement=arm.measure(q, qd))           # sensed end-effector
    if t >= 1.0:
        worst = max(worst, float(np.linalg.norm(loop.command.e)))
    q, qd = mujoco_arm.step(t, q, qd, tau, loop.dt, "rk4")
print(f"max position error after 1 s: {worst * 1e3:.3f} mm")
