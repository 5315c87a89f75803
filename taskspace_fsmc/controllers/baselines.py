"""Baselines an engineer compares against: task-space computed-torque PD.

(The boundary-layer SMC lives beside the SMC it modifies, in smc.py.)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from taskspace_fsmc.controllers.base import TaskSpaceController
from taskspace_fsmc.controllers.defaults import KD, KP
from taskspace_fsmc.controllers.gains import PDGains
from taskspace_fsmc.controllers.registry import register_controller

if TYPE_CHECKING:  # annotations only: importing the controllers needs no Pinocchio
    from taskspace_fsmc.model import TaskSpaceTerms
    from taskspace_fsmc.references import ReferenceSample


@register_controller
class ComputedTorquePD(TaskSpaceController):
    """F = D^_x (xddot_d - kd edot - kp e) + H^_x: feedback linearisation plus PD."""

    name = "ct-pd"
    gains_class = PDGains
    kernel_law = "computed_torque_pd"
    gains: PDGains

    def __init__(self, model, gains: PDGains, **limits):
        super().__init__(model, gains, **limits)

    @classmethod
    def default_gains(cls, model, q0, dt=1e-3, path=None, effort_limits=None) -> PDGains:
        del q0, dt, path, effort_limits  # acceleration-level gains: the same on every arm
        return PDGains(kp=np.full(model.n_axes, KP), kd=np.full(model.n_axes, KD))

    @classmethod
    def kernel_gains(cls, g) -> dict:
        return {"kp": g.kp, "kd": g.kd}

    def task_force(self, terms: TaskSpaceTerms, e, edot, ref: ReferenceSample):
        g = self.gains
        xddot_cmd = ref.xddot - g.kd * edot - g.kp * e
        F = terms.D_x @ xddot_cmd + terms.H_x
        return F, np.zeros_like(e), F
