"""Fuzzy sliding-mode control (eqs 35-42): SMC whose sgn(s) is the TSK system's phi(s)."""

from __future__ import annotations

import numpy as np

from taskspace_fsmc.controllers.gains import FSMCGains
from taskspace_fsmc.controllers.smc import SlidingModeController
from taskspace_fsmc.fuzzy import switching_function


class FuzzySlidingModeController(SlidingModeController):
    """F = (mu1 F_p + mu2 F_n) / (mu1 + mu2) = F^ - A s - K phi(s), per task axis.

    The identity with eq (41) is tested in tests/test_controllers.py; the closed form is used
    here because it costs one spline evaluation per axis.
    """

    name = "fsmc"
    gains: FSMCGains

    def __init__(self, model, gains: FSMCGains, **limits):
        super().__init__(model, gains, **limits)

    def switching(self, s: np.ndarray) -> np.ndarray:
        return switching_function(s, self.gains.gamma1, self.gains.gamma2)
