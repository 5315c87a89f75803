"""Fuzzy sliding-mode control (eqs 35-42): SMC whose sgn(s) is the TSK system's phi(s)."""

from __future__ import annotations

import numpy as np

from taskspace_fsmc.controllers.defaults import sliding_scales
from taskspace_fsmc.controllers.gains import FSMCGains
from taskspace_fsmc.controllers.registry import register_controller
from taskspace_fsmc.controllers.smc import SlidingModeController
from taskspace_fsmc.fuzzy import switching_values


@register_controller
class FuzzySlidingModeController(SlidingModeController):
    """F = (mu1 F_p + mu2 F_n) / (mu1 + mu2) = F^ - A s - K phi(s), per task axis.

    The identity with eq (41) is tested in tests/test_controllers.py; the closed form is used
    here because it costs one spline evaluation per axis.
    """

    name = "fsmc"
    gains_class = FSMCGains
    kernel_law = "sliding_fuzzy"
    gains: FSMCGains

    def __init__(self, model, gains: FSMCGains, **limits):
        super().__init__(model, gains, **limits)

    @classmethod
    def default_gains(cls, model, q0, dt=1e-3, path=None, effort_limits=None) -> FSMCGains:
        s = sliding_scales(model, q0, dt, path, effort_limits)
        return FSMCGains(lam=s.lam, K=s.K, A=s.A, gamma1=s.boundary, gamma2=s.boundary)

    @classmethod
    def kernel_gains(cls, g) -> dict:
        return {"lam": g.lam, "K": g.K, "A": g.A, "gamma1": g.gamma1, "gamma2": g.gamma2}

    def switching(self, s: np.ndarray) -> np.ndarray:
        # s has the task's few axes and the widths are numbers (FSMCGains): floats are faster
        return np.array(switching_values(s.tolist(), self.gains.gamma1, self.gains.gamma2))
