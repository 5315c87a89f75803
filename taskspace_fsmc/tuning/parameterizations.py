"""Decision vectors of the other tunable controllers: SMC, boundary-layer SMC, CT-PD.

- ``smc`` (:class:`SMCParameterization`): x = [lam, K, A]; ``bl-smc``
  (:class:`BoundaryLayerParameterization`): x = [lam, K, A, phi]. Both are sliding-mode laws
  with the Lyapunov function of the FSMC (stability.py: dV/dt <= 0 when K_i > |Delta f_i| and
  A_ii > |dD_x,ii/dt| / 2, eqs 32-33, whatever the switching function), so their box comes
  from :func:`~taskspace_fsmc.tuning.problem.stability_bounds` like the FSMC's. The
  boundary layer's phi (m/s, a width of s as gamma is) takes the user's gamma bounds.
- ``ct-pd`` (:class:`PDParameterization`): x = [kp, kd]. With the model exact the error
  obeys e'' + kd e' + kp e = 0, stable for every kp, kd > 0, so no condition narrows its box
  beyond positivity: it is searched around the start, kp (1/s^2) within a factor 16 and kd
  (1/s) within a factor 4 (a factor 4 on the natural frequency either way).

:func:`parameterization_for` picks a controller's parameterisation by its registry name;
:func:`search_bounds` gives its box; :meth:`start_gains` turns the FSMC start the tuning set-up
builds into the controller's own (the registry's default gains come from the same
``sliding_scales``: SMC takes lam, K, A, the boundary layer gamma1 as phi).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from taskspace_fsmc.controllers import (
    BoundaryLayerGains,
    BoundaryLayerSMC,
    ComputedTorquePD,
    FSMCGains,
    FuzzySlidingModeController,
    PDGains,
    SlidingGains,
    SlidingModeController,
)
from taskspace_fsmc.controllers.defaults import KD, KP
from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.tuning.problem import (
    FSMCParameterization,
    GainBounds,
    Parameterization,
    StabilityBounds,
    TuningObjective,
    stability_bounds,
)

__all__ = ["BoundaryLayerParameterization", "PDParameterization", "SMCParameterization",
           "TUNABLE_CONTROLLERS", "parameterization_for", "search_bounds", "start_gains"]


@dataclass(frozen=True)
class SMCParameterization(FSMCParameterization):
    """x = [lam, K, A (diagonal or Cholesky)] of the sign-switching SMC."""

    controller = SlidingModeController  # type: ignore[assignment]

    def tail_names(self) -> list[str]:
        return []

    def tail_bounds(self, user: GainBounds) -> list[tuple[float, float]]:
        return []

    def decode(self, x: np.ndarray) -> SlidingGains:  # type: ignore[override]
        lam, K, A = self.sliding_part(x)
        return SlidingGains(lam=lam, K=K, A=A)

    def encode(self, gains: SlidingGains) -> np.ndarray:  # type: ignore[override]
        return self.encode_sliding(gains)

    def start_gains(self, fsmc: FSMCGains) -> SlidingGains:
        return SlidingGains(lam=fsmc.lam, K=fsmc.K, A=fsmc.A)


@dataclass(frozen=True)
class BoundaryLayerParameterization(FSMCParameterization):
    """x = [lam, K, A (diagonal or Cholesky), phi] of the boundary-layer SMC."""

    controller = BoundaryLayerSMC  # type: ignore[assignment]

    def tail_names(self) -> list[str]:
        return ["phi"]

    def tail_bounds(self, user: GainBounds) -> list[tuple[float, float]]:
        return [user.gamma]

    def decode(self, x: np.ndarray) -> BoundaryLayerGains:  # type: ignore[override]
        lam, K, A = self.sliding_part(x)
        return BoundaryLayerGains(lam=lam, K=K, A=A, phi=float(x[-1]))

    def encode(self, gains: BoundaryLayerGains) -> np.ndarray:  # type: ignore[override]
        return np.concatenate([self.encode_sliding(gains), [gains.phi]])

    def start_gains(self, fsmc: FSMCGains) -> BoundaryLayerGains:
        return BoundaryLayerGains(lam=fsmc.lam, K=fsmc.K, A=fsmc.A, phi=fsmc.gamma1)


@dataclass(frozen=True)
class PDParameterization(Parameterization):
    """x = [kp, kd] of the task-space computed-torque PD."""

    n_axes: int
    controller = ComputedTorquePD
    #: the box around the start: kp within this factor either way, kd within its square root
    kp_factor: float = 16.0

    @property
    def size(self) -> int:
        return 2 * self.n_axes

    def names(self) -> list[str]:
        return ([f"kp{i + 1}" for i in range(self.n_axes)]
                + [f"kd{i + 1}" for i in range(self.n_axes)])

    def decode(self, x: np.ndarray) -> PDGains:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.size,):
            raise InvalidParameterError(f"decision vector must have shape ({self.size},), "
                                        f"got {x.shape}")
        return PDGains(kp=x[:self.n_axes], kd=x[self.n_axes:])

    def encode(self, gains: PDGains) -> np.ndarray:
        return np.concatenate([gains.kp, gains.kd])

    def start_gains(self, fsmc: FSMCGains) -> PDGains:
        del fsmc  # acceleration-level gains: the registry's defaults on every arm
        return PDGains(kp=np.full(self.n_axes, KP), kd=np.full(self.n_axes, KD))

    def bounds(self, start: PDGains) -> StabilityBounds:
        """The box around ``start`` (no stability condition narrows it; module docstring)."""
        kp, kd = np.asarray(start.kp, dtype=float), np.asarray(start.kd, dtype=float)
        f = self.kp_factor
        return StabilityBounds([], [], 1.0, np.concatenate([kp / f, kd / np.sqrt(f)]),
                               np.concatenate([kp * f, kd * np.sqrt(f)]))


#: the controllers ``tune --controller`` takes, with their parameterisation classes
TUNABLE_CONTROLLERS: dict[str, type[Any]] = {
    FuzzySlidingModeController.name: FSMCParameterization,
    SlidingModeController.name: SMCParameterization,
    BoundaryLayerSMC.name: BoundaryLayerParameterization,
    ComputedTorquePD.name: PDParameterization,
}


def parameterization_for(controller: str, n_axes: int, full_A: bool = False) -> Parameterization:
    """The parameterisation of controller ``controller`` (a registry name) on ``n_axes``."""
    if controller not in TUNABLE_CONTROLLERS:
        raise InvalidParameterError(
            f"controller {controller!r} cannot be tuned; choose one of "
            f"{', '.join(TUNABLE_CONTROLLERS)}")
    cls = TUNABLE_CONTROLLERS[controller]
    if cls is PDParameterization:
        return PDParameterization(n_axes)
    return cls(n_axes, full_A=full_A)


def start_gains(p: Parameterization, fsmc: FSMCGains) -> Any:
    """The controller's start from the FSMC start the tuning set-ups build (module docstring)."""
    return fsmc if type(p) is FSMCParameterization else p.start_gains(fsmc)  # type: ignore[attr-defined]


def search_bounds(objective: TuningObjective, start: Any, user: GainBounds | None = None,
                  margin: float = 1.2) -> StabilityBounds:
    """The box of ``objective``'s parameterisation: the stability conditions for the
    sliding-mode laws, the box around ``start`` for the PD (module docstring)."""
    p = objective.parameterization
    if isinstance(p, PDParameterization):
        return p.bounds(start)
    return stability_bounds(objective, start, user=user, margin=margin)
