"""Matplotlib figures of simulation results, in one style, with units on every axis."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: figures are files
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from taskspace_fsmc.io import atomic_write_bytes  # noqa: E402
from taskspace_fsmc.simulate import SimulationResult  # noqa: E402

STYLE = {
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


def save(fig, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def trajectory_figure(result: SimulationResult, title: str):
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(5.2, 5.0))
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
    with plt.rc_context(STYLE):
        cols = 2 if zoom_after is not None else 1
        fig, axes = plt.subplots(n, cols, sharex="col", squeeze=False,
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


def torque_zoom_figure(results: dict[str, SimulationResult], t0: float, t1: float):
    """Joint torques of several runs over a short window: chattering is seen here."""
    first = next(iter(results.values()))
    n = first.u.shape[1]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(n, 1, sharex=True, figsize=(7.0, 2.2 * n + 0.6))
        for label, res in results.items():
            mask = (res.t >= t0) & (res.t <= t1)
            for j in range(n):
                axes[j].plot(res.t[mask], res.u[mask, j], label=label, lw=0.9)
        for j in range(n):
            axes[j].set_ylabel(f"u{j + 1} (N m)")
        axes[0].legend(ncol=len(results))
        axes[-1].set_xlabel("time (s)")
        fig.suptitle(f"Joint torques, {t0:g}-{t1:g} s")
        fig.tight_layout()
    return fig


def stability_figure(traces: dict, gains: dict):
    """|Delta f_i| against K_i, per axis, for each step."""
    n = next(iter(traces.values())).delta_f.shape[1]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(n, 1, sharex=True, figsize=(7.0, 2.2 * n + 0.6))
        for c, (label, tr) in enumerate(traces.items()):
            for i in range(n):
                axes[i].plot(tr.t, np.abs(tr.delta_f[:, i]), color=f"C{c}", label=f"|Δf| {label}")
                axes[i].axhline(gains[label]["K"][i], color=f"C{c}", ls="--", lw=0.8,
                                label=f"K {label}")
        for i in range(n):
            axes[i].set_ylabel(f"axis {i + 1} (N)")
            axes[i].set_yscale("log")
        axes[0].legend(ncol=2, fontsize=8)
        axes[-1].set_xlabel("time (s)")
        fig.suptitle("Stability condition (32): |Δf_i| must stay below K_i")
        fig.tight_layout()
    return fig


def paper_figures(outcomes: dict, out_dir: Path) -> dict[str, str]:
    """The figures of the paper's Figs 3-7 and 9-11 plus the engineer's extras.

    Returns {figure key: file name} for the report.
    """
    out_dir = Path(out_dir)
    smc, fsmc, ofsmc = outcomes["smc"], outcomes["fsmc"], outcomes["ofsmc"]
    settle = smc.metrics.settling_window_s
    plan = {
        "fig3_trajectory_smc": trajectory_figure(smc.result, "Fig. 3: desired and actual (SMC)"),
        "fig4_errors_smc": error_figure(smc.result, "Fig. 4: tracking error, SMC", settle),
        "fig5_torques_smc": torque_figure(smc.result, "Fig. 5: joint torques, SMC"),
        "fig6_errors_fsmc": error_figure(fsmc.result, "Fig. 6: tracking error, FSMC", settle),
        "fig7_torques_fsmc": torque_figure(fsmc.result, "Fig. 7: joint torques, FSMC"),
        "fig9_disturbance_ofsmc": disturbance_figure(
            ofsmc.result, "Fig. 9: challenging disturbance, Step 3"),
        "fig10_errors_ofsmc": error_figure(
            ofsmc.result, "Fig. 10: tracking error, Step 3 (OFSMC)", settle),
        "fig11_torques_ofsmc": torque_figure(ofsmc.result, "Fig. 11: joint torques, Step 3"),
        "extra_trajectory_fsmc": trajectory_figure(fsmc.result, "Desired and actual (FSMC)"),
        "extra_sliding_smc": sliding_figure(smc.result, "Sliding variable s, SMC", settle),
        "extra_sliding_fsmc": sliding_figure(fsmc.result, "Sliding variable s, FSMC", settle),
        "extra_torque_zoom": torque_zoom_figure(
            {"SMC": smc.result, "FSMC": fsmc.result, "Step 3": ofsmc.result}, 5.0, 5.1),
        "extra_stability": stability_figure(
            {o.key: o.trace for o in (smc, fsmc, ofsmc)},
            {o.key: o.result.gains for o in (smc, fsmc, ofsmc)}),
    }
    files = {}
    for key, fig in plan.items():
        save(fig, out_dir / f"{key}.png")
        files[key] = f"{key}.png"
    return files
