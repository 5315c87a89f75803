"""Matplotlib figures of simulation results, in one style, with units on every axis.

Figures are :class:`matplotlib.figure.Figure` objects drawn on their own canvas: nothing here
touches pyplot's global state or the user's backend, so the package works inside a notebook
or a GUI application as it does headless.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from taskspace_fsmc.io import atomic_write_bytes
from taskspace_fsmc.simulation import SimulationResult

STYLE: dict[str, Any] = {
    "figure.figsize": (7.0, 4.2),
    "figure.dpi": 110,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "font.size": 10,
    "lines.linewidth": 1.2,
}
#: the paper calls world z "Y"; the labels say both
AXIS_LABEL = {"x": "X (world x)", "y": "world y", "z": "Y (world z)", "rx": "rot x",
              "ry": "rot y", "rz": "rot z"}


def unit(axis: str, linear: str, angular: str) -> str:
    """The unit of a task axis: ``linear`` for x, y, z, ``angular`` for rx, ry, rz."""
    return angular if axis.startswith("r") else linear


def styled():
    """A context in which artists take :data:`STYLE`."""
    return matplotlib.rc_context(STYLE)  # type: ignore[arg-type]  # a plain dict of rcParams


def new_figure(nrows: int = 1, ncols: int = 1, **subplots: Any) -> tuple[Figure, Any]:
    """A Figure in :data:`STYLE` and its axes (as ``plt.subplots`` returns them)."""
    figsize = subplots.pop("figsize", STYLE["figure.figsize"])
    fig = Figure(figsize=figsize, dpi=STYLE["figure.dpi"])
    return fig, fig.subplots(nrows, ncols, **subplots)


def save(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as a PNG at ``path``, atomically."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    return atomic_write_bytes(path, buf.getvalue())


def trajectory_figure(result: SimulationResult, title: str):
    with styled():
        fig, ax = new_figure(figsize=(5.2, 5.0))
        # the two position axes along which the reference moves most
        lin = [k for k, a in enumerate(result.axes) if not a.startswith("r")] or [0]
        spread = np.ptp(result.x_d[:, lin], axis=0)
        i, j = sorted(np.array(lin)[np.argsort(-spread, kind="stable")[:2]].tolist()
                      if len(lin) >= 2 else [lin[0], lin[0]])
        ax.plot(result.x_d[:, i], result.x_d[:, j], "k--", label="desired")
        ax.plot(result.x[:, i], result.x[:, j], "C0", label="actual", alpha=0.85)
        ax.plot(result.x[0, i], result.x[0, j], "o", color="C3", label="start")
        ax.set_xlabel(f"{AXIS_LABEL[result.axes[i]]} {unit(result.axes[i], '(m)', '(rad)')}")
        ax.set_ylabel(f"{AXIS_LABEL[result.axes[j]]} {unit(result.axes[j], '(m)', '(rad)')}")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(title)
        ax.legend()
    return fig


def per_axis_figure(t, values, labels, ylabel, title, zoom_after: float | None = None):
    """``ylabel`` is one unit for all panels or a list with one per panel."""
    """One panel per column; with ``zoom_after`` a second column zooms on t >= zoom_after."""
    n = values.shape[1]
    with styled():
        cols = 2 if zoom_after is not None else 1
        fig, axes = new_figure(n, cols, sharex="col", squeeze=False,
                                 figsize=(9.0 if cols == 2 else 7.0, 2.2 * n + 0.6))
        for r in range(n):
            axes[r, 0].plot(t, values[:, r], color=f"C{r}")
            unit_r = ylabel[r] if isinstance(ylabel, list) else ylabel
            axes[r, 0].set_ylabel(f"{labels[r]}\n{unit_r}")
            if zoom_after is not None:
                mask = t >= zoom_after
                axes[r, 1].plot(t[mask], values[mask, r], color=f"C{r}")
                axes[r, 1].set_title(f"t >= {zoom_after:g} s", fontsize=9)
        for c in range(cols):
            axes[-1, c].set_xlabel("time (s)")
        fig.suptitle(title)
        fig.tight_layout()
    return fig


def error_figure(result: SimulationResult, title: str, settle: float):
    labels = [f"e {AXIS_LABEL[a]}" for a in result.axes]
    units = [unit(a, "(m)", "(rad)") for a in result.axes]
    return per_axis_figure(result.t, result.e, labels, units, title, zoom_after=settle)


def torque_figure(result: SimulationResult, title: str):
    labels = [f"u{j + 1} joint {j + 1}" for j in range(result.u.shape[1])]
    return per_axis_figure(result.t, result.u, labels, "(N m)", title)


def sliding_figure(result: SimulationResult, title: str, settle: float):
    labels = [f"s {AXIS_LABEL[a]}" for a in result.axes]
    units = [unit(a, "(m/s)", "(rad/s)") for a in result.axes]
    return per_axis_figure(result.t, result.s, labels, units, title, zoom_after=settle)


def disturbance_figure(result: SimulationResult, title: str):
    labels = [f"T_d {AXIS_LABEL[a]}" for a in result.axes]
    units = [unit(a, "(N)", "(N m)") for a in result.axes]
    return per_axis_figure(result.t, result.disturbance, labels, units, title)




def write_run_figures(result: SimulationResult, name: str, out_dir: str | Path,
                      settle: float) -> dict[str, Path]:
    """The figures of one run (trajectory, errors, torques, disturbance, sliding variable)."""
    out = Path(out_dir)
    figures = {
        "trajectory": trajectory_figure(result, f"{name}: desired and actual"),
        "errors": error_figure(result, f"{name}: tracking error", settle),
        "torques": torque_figure(result, f"{name}: joint torques"),
        "disturbance": disturbance_figure(result, f"{name}: disturbance"),
    }
    if np.any(result.s):  # controllers without a sliding variable record zeros
        figures["sliding"] = sliding_figure(result, f"{name}: sliding variable", settle)
    return {key: save(fig, out / f"{key}.png") for key, fig in figures.items()}
