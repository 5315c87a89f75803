"""Baselines an engineer compares against: task-space computed-torque PD.

(The boundary-layer SMC lives beside the SMC it modifies, in smc.py.)
"""

from __future__ import annotations

import numpy as np

from taskspace_fsmc.controllers.base import TaskSpaceController
from taskspace_fsmc.controllers.gains import PDGains
from taskspace_fsmc.model import TaskSpaceTerms
from taskspace_fsmc.references import ReferenceSample


class ComputedTorquePD(TaskSpaceController):
    """F = D^_x (xddot_d - kd edot - kp e) + H^_x: feedback linearisation plus PD."""

    name = "ct-pd"
    gains: PDGains

    def __init__(self, model, gains: PDGains, **limits):
        super().__init__(model, gains, **limits)

    def task_force(self, terms: TaskSpaceTerms, e, edot, ref: ReferenceSample):
        g = self.gains
        xddot_cmd = ref.xddot - g.kd * edot - g.kp * e
        F = terms.D_x @ xddot_cmd + terms.H_x
        return F, np.zeros_like(e), F
