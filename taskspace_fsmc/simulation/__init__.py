"""Closed-loop simulation: settings and results, the Python loop, the compiled path, simulate().

- :mod:`.settings`: :class:`SimulationSettings`, :class:`SimulationResult` and the stop checks
  both engines share;
- :mod:`.python_loop`: the readable reference engine, one tick at a time in Python;
- :mod:`.compiled`: the same loop in C++ (whole rollouts and batches of gain sets);
- :mod:`.run`: :func:`simulate`, which picks the engine.
"""

from taskspace_fsmc.simulation.run import simulate
from taskspace_fsmc.simulation.settings import (
    ENGINES,
    INTEGRATORS,
    SimulationResult,
    SimulationSettings,
)

__all__ = ["ENGINES", "INTEGRATORS", "SimulationResult", "SimulationSettings", "simulate"]
