"""A simulate run read back from its folder: ``metrics.json`` and ``timeseries.npz``.

Everything the run's figures show is in those two files (the time series, the joints'
names and limits, the stability trace of a sliding-mode law, the gains), so
``taskspace-fsmc plot DIR`` draws the figures of a run written with ``--no-figures``
without rebuilding a model or simulating again.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from taskspace_fsmc.errors import InvalidParameterError, SavedRunError
from taskspace_fsmc.experiment import STABILITY_KEYS, TIMESERIES_SERIES
from taskspace_fsmc.inputs import load_json
from taskspace_fsmc.limits import JointLimits
from taskspace_fsmc.simulation.settings import SimulationResult, SimulationSettings
from taskspace_fsmc.stability import StabilityTrace

#: per joint, and the task's axes
JOINT_KEYS = ("position_lower", "position_upper", "position_index", "position_units",
              "effort_limit", "velocity_limit", "joint_names")
#: what metrics.json must give
METRICS_KEYS = ("robot", "controller", "gains", "settling_window_s")


@dataclass(frozen=True)
class SavedRun:
    """One run as simulate wrote it. ``result.lambda_condition`` is NaN (not saved)."""

    result: SimulationResult
    robot: str
    settling_window_s: float
    #: None for a law without sliding variables (or a file written before issue 18's plot)
    stability_trace: StabilityTrace | None
    metrics: dict


def load_run(folder: str | Path) -> SavedRun:
    """The run in ``folder`` (a ``simulate --out`` folder).

    Raises:
        SavedRunError: the folder, or one of its two files, is missing, unreadable, or
            lacks what the figures need (the message names the file and the keys).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise SavedRunError(f"{folder} is not a folder: give the --out folder of a "
                            "simulate run")
    metrics_path, series_path = folder / "metrics.json", folder / "timeseries.npz"
    for path in (metrics_path, series_path):
        if not path.is_file():
            raise SavedRunError(f"{folder} holds no {path.name}: it is not the --out folder "
                                "of a simulate run (simulate writes metrics.json and "
                                "timeseries.npz there)")
    try:
        metrics = load_json(metrics_path, "metrics.json")
    except InvalidParameterError as exc:
        raise SavedRunError(str(exc)) from None
    if not isinstance(metrics, dict):
        raise SavedRunError(f"{metrics_path} is not a JSON object")
    missing = [k for k in METRICS_KEYS if k not in metrics]
    if missing:
        raise SavedRunError(f"{metrics_path} lacks {', '.join(missing)}: not simulate's "
                            "metrics.json")
    arrays = _read_npz(series_path)
    missing = [k for k in (*TIMESERIES_SERIES, *JOINT_KEYS, "axes") if k not in arrays]
    if missing:
        raise SavedRunError(f"{series_path} lacks {', '.join(missing)} (written by an older "
                            "taskspace-fsmc, or not by simulate): run simulate again")
    t = np.asarray(arrays["t"], dtype=float)
    if t.ndim != 1 or len(t) < 2 or not np.all(np.diff(t) > 0):
        raise SavedRunError(f"{series_path}: t must hold at least two increasing times")
    short = [k for k in TIMESERIES_SERIES if len(arrays[k]) != len(t)]
    if short:
        raise SavedRunError(f"{series_path}: {', '.join(short)} must have one row per time "
                            f"of t ({len(t)})")
    dt = float(t[1] - t[0])
    settings = SimulationSettings(duration_s=dt * (len(t) - 1), dt_s=dt)
    limits = JointLimits(
        names=tuple(str(n) for n in arrays["joint_names"]),
        q_index=np.asarray(arrays["position_index"], dtype=int),
        lower=np.asarray(arrays["position_lower"], dtype=float),
        upper=np.asarray(arrays["position_upper"], dtype=float),
        effort=np.asarray(arrays["effort_limit"], dtype=float),
        velocity=np.asarray(arrays["velocity_limit"], dtype=float),
        position_units=tuple(str(u) for u in arrays["position_units"]))
    series: dict[str, Any] = {k: np.asarray(arrays[k], dtype=float) for k in TIMESERIES_SERIES}
    result = SimulationResult(
        **series,
        lambda_condition=np.full(len(t), np.nan),
        controller=str(metrics["controller"]), gains=dict(metrics["gains"]),
        axes=tuple(str(a) for a in arrays["axes"]), settings=settings, joint_limits=limits)
    trace = None
    if all(k in arrays for k in STABILITY_KEYS):
        trace = StabilityTrace(*(np.asarray(arrays[k], dtype=float) for k in STABILITY_KEYS))
    return SavedRun(result=result, robot=str(metrics["robot"]),
                    settling_window_s=float(metrics["settling_window_s"]),
                    stability_trace=trace, metrics=metrics)


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    """Every array of the .npz at ``path`` (no pickles), or SavedRunError saying why not."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return {key: data[key] for key in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise SavedRunError(f"{path} cannot be read as an .npz: {exc}") from None
