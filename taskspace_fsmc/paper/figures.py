"""The paper's figures: Figs 3-7 and 9-11, the torque zoom and the stability margins."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from taskspace_fsmc.simulation import SimulationResult
from taskspace_fsmc.viz.figures import (
    disturbance_figure,
    error_figure,
    new_figure,
    save,
    sliding_figure,
    styled,
    torque_figure,
    trajectory_figure,
)


def torque_zoom_figure(results: dict[str, SimulationResult], t0: float, t1: float):
    """Joint torques of several runs over a short window: chattering is seen here."""
    first = next(iter(results.values()))
    n = first.u.shape[1]
    with styled():
        fig, axes = new_figure(n, 1, sharex=True, figsize=(7.0, 2.2 * n + 0.6))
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
    with styled():
        fig, axes = new_figure(n, 1, sharex=True, figsize=(7.0, 2.2 * n + 0.6))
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
