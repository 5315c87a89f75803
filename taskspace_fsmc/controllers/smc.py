"""Sliding-mode control in the task space (eqs 14-20) and its boundary-layer variant."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from taskspace_fsmc.controllers.base import TaskSpaceController
from taskspace_fsmc.controllers.defaults import sliding_scales
from taskspace_fsmc.controllers.gains import BoundaryLayerGains, SlidingGains
from taskspace_fsmc.controllers.registry import register_controller

if TYPE_CHECKING:  # annotations only: importing the controllers needs no Pinocchio
    from taskspace_fsmc.model import TaskSpaceTerms
    from taskspace_fsmc.references import ReferenceSample


@register_controller
class SlidingModeController(TaskSpaceController):
    """F = F^ - K sw(s) - A s with F^ = D^_x xddot_r + H^_x, s = edot + lam e.

    xddot_r = xddot_d - lam edot (eqs 16-17). Subclasses choose the switching function sw;
    this class uses sgn, the paper's eq (19).
    """

    name = "smc"
    gains_class = SlidingGains
    kernel_law = "sliding_sign"
    gains: SlidingGains

    def __init__(self, model, gains: SlidingGains, **limits):
        super().__init__(model, gains, **limits)

    @classmethod
    def default_gains(cls, model, q0, dt=1e-3, path=None, effort_limits=None) -> SlidingGains:
        s = sliding_scales(model, q0, dt, path, effort_limits)
        return SlidingGains(lam=s.lam, K=s.K, A=s.A)

    @classmethod
    def kernel_gains(cls, g) -> dict:
        return {"lam": g.lam, "K": g.K, "A": g.A}

    def switching(self, s: np.ndarray) -> np.ndarray:
        return np.sign(s)

    def task_force(self, terms: TaskSpaceTerms, e, edot, ref: ReferenceSample):
        g = self.gains
        s = edot + g.lam * e
        xddot_r = ref.xddot - g.lam * edot
        F_hat = terms.D_x.dot(xddot_r) + terms.H_x  # ndarray.dot per tick (see model.py)
        F = F_hat - g.K * self.switching(s) - g.A.dot(s)
        return F, s, F_hat


@register_controller
class BoundaryLayerSMC(SlidingModeController):
    """The classic chattering fix: sgn(s) replaced by sat(s / phi)."""

    name = "bl-smc"
    gains_class = BoundaryLayerGains
    kernel_law = "sliding_saturation"
    gains: BoundaryLayerGains

    def __init__(self, model, gains: BoundaryLayerGains, **limits):
        super().__init__(model, gains, **limits)

    @classmethod
    def default_gains(cls, model, q0, dt=1e-3, path=None,
                      effort_limits=None) -> BoundaryLayerGains:
        s = sliding_scales(model, q0, dt, path, effort_limits)
        return BoundaryLayerGains(lam=s.lam, K=s.K, A=s.A, phi=s.boundary)

    @classmethod
    def kernel_gains(cls, g) -> dict:
        return {**super().kernel_gains(g), "phi": g.phi}

    def switching(self, s: np.ndarray) -> np.ndarray:
        return np.clip(s / self.gains.phi, -1.0, 1.0)
