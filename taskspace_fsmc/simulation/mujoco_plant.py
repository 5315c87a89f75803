"""MuJoCo as a second plant: the same URDF compiled by MuJoCo, stepped at the control period.

A plant that is not ours checks ours: with equal physics (limits, damping and friction off)
MuJoCo's RK4 and ours integrate the same rigid-body dynamics, so the tracking errors agree to
micrometres; with the URDF's limits on, MuJoCo enforces them its own way (soft constraints),
and the difference is what a real plant's limits do to the control law.

The URDF is prepared for MuJoCo's URDF compiler: visual and collision geometry is stripped
(only the inertias matter to the dynamics, and meshes are often unreachable), joints that the
Pinocchio model locked become fixed at their locked value, static bodies are kept (no fusing,
so every link's frame exists), and bodies without mass get MuJoCo's smallest admissible one
(1e-9 kg, far below anything that changes a trajectory). ``mapped`` lists what was carried
over from the URDF: joint ranges, damping, and the effort limits applied as saturation.

Needs the optional ``mujoco`` package (``pip install taskspace-fsmc[mujoco]``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from taskspace_fsmc.disturbances import Disturbance
from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.model import TaskSpaceModel

#: the smallest body mass MuJoCo is given for links that have none (kg)
MIN_BODY_MASS = 1e-9


def _mujoco():
    try:
        import mujoco
    except ImportError as exc:
        raise InvalidParameterError(
            f"the MuJoCo plant needs the mujoco package ({exc}); install it with "
            "pip install 'taskspace-fsmc[mujoco]'") from None
    return mujoco


def mujoco_urdf(urdf_path: str | Path, model: pin.Model,
                locked: dict[str, float] | None = None) -> str:
    """The URDF text MuJoCo's compiler gets: geometry stripped, locked joints fixed.

    ``locked`` maps joint names to the value they are locked at (rad or m); a moving URDF
    joint missing from the Pinocchio ``model`` is locked at 0 unless it is named there.
    """
    root = ET.parse(urdf_path).getroot()
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                link.remove(el)
    locked = dict(locked or {})
    for joint in root.iter("joint"):
        name, kind = joint.get("name", ""), joint.get("type", "fixed")
        if kind == "fixed" or model.existJointName(name):
            continue
        _fix_joint(joint, kind, locked.get(name, 0.0))
    extension = ET.SubElement(root, "mujoco")
    ET.SubElement(extension, "compiler", {
        "discardvisual": "true", "fusestatic": "false", "balanceinertia": "false",
        "autolimits": "true", "boundmass": repr(MIN_BODY_MASS),
        "boundinertia": repr(MIN_BODY_MASS)})
    return ET.tostring(root, encoding="unicode")


def _fix_joint(joint: ET.Element, kind: str, value: float) -> None:
    """Turn a moving joint into a fixed one at ``value``: the motion is folded into its origin."""
    origin = joint.find("origin")
    xyz = np.fromstring(origin.get("xyz", "0 0 0"), sep=" ") if origin is not None else np.zeros(3)
    rpy = np.fromstring(origin.get("rpy", "0 0 0"), sep=" ") if origin is not None else np.zeros(3)
    axis_el = joint.find("axis")
    axis = np.fromstring(axis_el.get("xyz", "1 0 0"), sep=" ") if axis_el is not None else (
        np.array([1.0, 0.0, 0.0]))
    axis = axis / np.linalg.norm(axis)
    placement = pin.SE3(pin.rpy.rpyToMatrix(*rpy), xyz)
    if kind == "prismatic":
        motion = pin.SE3(np.eye(3), axis * value)
    else:  # revolute, continuous
        motion = pin.SE3(pin.exp3(axis * value), np.zeros(3))
    fixed = placement * motion
    for el in list(joint):
        if el.tag in ("origin", "axis", "limit", "dynamics", "mimic", "safety_controller",
                      "calibration"):
            joint.remove(el)
    joint.set("type", "fixed")
    ET.SubElement(joint, "origin", {
        "xyz": " ".join(repr(float(v)) for v in fixed.translation),
        "rpy": " ".join(repr(float(v)) for v in pin.rpy.matrixToRpy(fixed.rotation))})


class MujocoPlant:
    """The arm in MuJoCo, stepped like :class:`~taskspace_fsmc.simulation.python_loop.Plant`.

    Args:
        urdf_path: the URDF the Pinocchio model came from.
        plant_model: our model of the same arm (its joints, gravity and task frame).
        disturbance: the task-space force T_dx(t); it reaches the joints as -J^T T_dx, with J
            the task Jacobian of ``plant_model`` at the step's start (held over the step).
        limits: True carries the URDF's joint ranges and damping over and saturates the torque
            at the effort limits; False gives MuJoCo the ideal arm our plant integrates.
        locked: joints the Pinocchio model locked, with their values.

    Attributes:
        mapped: what was carried over from the URDF, for reports.
    """

    def __init__(self, urdf_path: str | Path, plant_model: TaskSpaceModel,
                 disturbance: Disturbance, *, limits: bool = True,
                 locked: dict[str, float] | None = None):
        mujoco = _mujoco()
        self._mj = mujoco
        self.plant_model = plant_model
        self.disturbance = disturbance
        pmodel = plant_model.model
        try:
            self.model = mujoco.MjModel.from_xml_string(mujoco_urdf(urdf_path, pmodel, locked))
        except ValueError as exc:
            raise InvalidParameterError(f"MuJoCo cannot compile {urdf_path}: {exc}") from None
        self.data = mujoco.MjData(self.model)
        self.model.opt.gravity[:] = pmodel.gravity.linear
        self._qpos, self._dof, self._continuous = [], [], []
        for j in range(1, pmodel.njoints):
            name = pmodel.names[j]
            jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise InvalidParameterError(f"MuJoCo's model of {urdf_path} has no joint {name!r}")
            self._qpos.append(int(self.model.jnt_qposadr[jid]))
            self._dof.append(int(self.model.jnt_dofadr[jid]))
            self._continuous.append(pmodel.joints[j].nq == 2)  # Pinocchio's (cos, sin)
        if self.model.nv != pmodel.nv:
            raise InvalidParameterError(
                f"MuJoCo's model of {urdf_path} has {self.model.nv} degrees of freedom, ours "
                f"{pmodel.nv}")
        self.limits = bool(limits)
        names = plant_model.joint_names
        ranges = self.model.jnt_range[[self.model.dof_jntid[d] for d in self._dof]]
        limited = self.model.jnt_limited[[self.model.dof_jntid[d] for d in self._dof]]
        damping = self.model.dof_damping[self._dof].copy()
        effort = np.asarray(pmodel.effortLimit, dtype=float)
        self.effort = np.where(effort > 0, effort, np.inf)
        if not self.limits:
            self.model.jnt_limited[:] = 0
            self.model.dof_damping[:] = 0.0
            self.model.dof_frictionloss[:] = 0.0
            self.model.dof_armature[:] = 0.0
        self.mapped: dict[str, Any] = {
            "limits": self.limits,
            "joint_range": {n: (r.tolist() if lim else None)
                            for n, r, lim in zip(names, ranges, limited, strict=True)},
            "damping_N_m_s_per_rad": dict(zip(names, damping.tolist(), strict=True)),
            "effort_limit_N_m": dict(zip(names, [None if np.isinf(v) else float(v)
                                                  for v in self.effort], strict=True)),
        }

    def _set_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        pmodel = self.plant_model.model
        for j, (adr, dof, cont) in enumerate(zip(self._qpos, self._dof, self._continuous,
                                                  strict=True)):
            iq, iv = pmodel.idx_qs[j + 1], pmodel.idx_vs[j + 1]
            self.data.qpos[adr] = np.arctan2(q[iq + 1], q[iq]) if cont else q[iq]
            self.data.qvel[dof] = qd[iv]

    def _state(self) -> tuple[np.ndarray, np.ndarray]:
        pmodel = self.plant_model.model
        q, qd = np.empty(pmodel.nq), np.empty(pmodel.nv)
        for j, (adr, dof, cont) in enumerate(zip(self._qpos, self._dof, self._continuous,
                                                  strict=True)):
            iq, iv = pmodel.idx_qs[j + 1], pmodel.idx_vs[j + 1]
            if cont:
                q[iq], q[iq + 1] = np.cos(self.data.qpos[adr]), np.sin(self.data.qpos[adr])
            else:
                q[iq] = self.data.qpos[adr]
            qd[iv] = self.data.qvel[dof]
        return q, qd

    def step(self, t: float, q: np.ndarray, qd: np.ndarray, u: np.ndarray, h: float,
             integrator: str) -> tuple[np.ndarray, np.ndarray]:
        """(q, qd) after ``h`` seconds of the held torque ``u`` from (q, qd) at time ``t``."""
        mj = self._mj
        self.model.opt.timestep = h
        self.model.opt.integrator = (mj.mjtIntegrator.mjINT_RK4 if integrator == "rk4"
                                     else mj.mjtIntegrator.mjINT_EULER)
        self._set_state(q, qd)
        tau = np.clip(u, -self.effort, self.effort) if self.limits else np.asarray(u)
        force = self.disturbance(t)
        if np.any(force):
            tau = tau - self.plant_model.jacobian(q).T @ force
        self.data.qfrc_applied[:] = 0.0
        self.data.qfrc_applied[self._dof] = tau
        mj.mj_step(self.model, self.data)
        return self._state()
