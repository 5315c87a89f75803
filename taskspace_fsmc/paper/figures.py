"""The paper's figures: Figs 3-7 and 9-11, the torque zoom and the stability margins, plus
the plots an engineer looks for (error norm, phase portrait, torque spectrum).

:data:`PAPER_CAPTIONS` says what each figure shows and what to look at; the report uses it.
The paper's "X" and "Y" are world x and world z: the labels say world x, world z.
"""

from __future__ import annotations

from pathlib import Path

from taskspace_fsmc.robots import load_robot
from taskspace_fsmc.simulation import SimulationResult
from taskspace_fsmc.viz.figures import (
    CAPTIONS,
    axis_label,
    disturbance_figure,
    error_figure,
    new_figure,
    phase_figure,
    plain_ticks,
    save,
    sliding_figure,
    stability_figure,
    styled,
    torque_figure,
    torque_spectrum_figure,
    trajectory_figure,
)

#: {figure key: caption}; what each shows and what to look at
PAPER_CAPTIONS = {
    "fig3_trajectory_smc": "Fig. 3 (Step 1, SMC): desired and actual path in the x-z plane. "
                           + CAPTIONS["trajectory"],
    "fig4_errors_smc": "Fig. 4 (Step 1, SMC): tracking error on world x and world z (the "
                       "paper's X, Y) in mm; right, after the settling window on its own "
                       "scale. The paper reports 14e-6 m on X and 32e-5 m on Y.",
    "fig5_torques_smc": "Fig. 5 (Step 1, SMC): joint torques. The sign switching fills a band "
                        "tens of N m wide: the chattering the paper reports.",
    "fig6_errors_fsmc": "Fig. 6 (Step 2, FSMC): tracking error in mm; it settles to a small "
                        "residual instead of the paper's exact zero (see 'Where we differ').",
    "fig7_torques_fsmc": "Fig. 7 (Step 2, FSMC): joint torques are smooth curves: the fuzzy "
                         "switching removes the chattering of Fig. 5.",
    "fig9_disturbance_ofsmc": "Fig. 9 (Step 3): the challenging disturbance on world x and "
                              "z (N): steps at 2 s and 4.5 s, a 0.5 Hz sinusoid, an 8 Hz burst "
                              "at 7-7.6 s.",
    "fig10_errors_ofsmc": "Fig. 10 (Step 3): tracking error under the challenging "
                          "disturbance with the Step 3 gains; the bumps line up with the "
                          "disturbance's steps and burst in Fig. 9.",
    "fig11_torques_ofsmc": "Fig. 11 (Step 3): joint torques; they follow the disturbance "
                           "without chattering.",
    "extra_trajectory_fsmc": "Step 2 (FSMC): desired and actual path. "
                             + CAPTIONS["trajectory"],
    "extra_sliding_smc": "Step 1 (SMC): sliding variable s per axis (mm/s). "
                         + CAPTIONS["sliding"],
    "extra_sliding_fsmc": "Step 2 (FSMC): sliding variable s per axis (mm/s). "
                          + CAPTIONS["sliding"],
    "extra_torque_zoom": "Joint torques of the three steps over 0.1 s: SMC's switches "
                         "sample to sample; FSMC and Step 3 are smooth at this scale.",
    "extra_stability": CAPTIONS["stability"] + " One colour per step; each step's gains "
                       "are its dashed lines, with their values in the legend.",
    "extra_error_norm": "Tracking error norm |e| (mm, log scale) of the three steps. "
                        "A straight fall is exponential convergence; the floor each reaches "
                        "is its residual error.",
    "extra_phase_smc": "Step 1 (SMC): " + CAPTIONS["phase"],
    "extra_phase_fsmc": "Step 2 (FSMC): " + CAPTIONS["phase"],
    "extra_spectrum_smc": "Step 1 (SMC): " + CAPTIONS["torque_spectrum"],
    "extra_spectrum_fsmc": "Step 2 (FSMC): " + CAPTIONS["torque_spectrum"] + " Compare with "
                           "Step 1: the high-frequency content is orders of magnitude lower.",
    "step3_torque_overlay": "Joint torques of Step 2 (Table II gains, constant disturbance), "
                            "Step 3 (the Step 3 gains, challenging disturbance) and the "
                            "paper's Table III gains on Step 3's scenario, on one axis per "
                            "joint; the legend gives each run's peak against the URDF's "
                            "effort limit. The paper claims Step 3's torques are 42-57 N m "
                            "(joint 1) and 4.3-7.2 N m (joint 2) below Step 2's: compare the "
                            "curves' distance by eye.",
    "step3_tuning_convergence": "SAMBA's best cost (relative to its first iteration, log "
                                "scale) against rollouts, and its two modification "
                                "probabilities.",
}


def torque_zoom_figure(results: dict[str, SimulationResult], t0: float, t1: float,
                       joint_names: list[str] | None = None):
    """Joint torques of several runs over a short window: chattering is seen here."""
    first = next(iter(results.values()))
    n = first.u.shape[1]
    names = joint_names if joint_names and len(joint_names) == n else [
        f"joint {j + 1}" for j in range(n)]
    styles = ["-", "--", ":"]
    with styled():
        fig, axes = new_figure(n, 1, sharex=True, figsize=(7.0, 2.2 * n + 1.0))
        for c, (label, res) in enumerate(results.items()):
            mask = (res.t >= t0) & (res.t <= t1)
            for j in range(n):
                axes[j].plot(res.t[mask], res.u[mask, j], label=label, lw=1.0,
                             ls=styles[c % 3], color=f"C{c}")
        for j in range(n):
            axes[j].set_ylabel(f"τ {names[j]}\n(N m)")
            plain_ticks(axes[j])
        axes[-1].legend(ncol=len(results), loc="upper center", bbox_to_anchor=(0.5, -0.35),
                        frameon=False, fontsize=8)
        axes[-1].set_xlabel("time (s)")
        fig.suptitle(f"Joint torques, {t0:g}-{t1:g} s")
        fig.tight_layout()
    return fig


def torque_overlay_figure(results: dict[str, SimulationResult], effort_limits, settle: float,
                          joint_names: list[str] | None = None):
    """Joint torques of several runs over the whole run, one axis per joint; each label
    gives the run's peak |torque| against the joint's effort limit. The vertical scale is
    that of the torques after ``settle`` (s), so that the start's transient, whose peaks the
    labels give, does not hide the differences the paper quotes."""
    import numpy as np

    first = next(iter(results.values()))
    n = first.u.shape[1]
    names = joint_names if joint_names and len(joint_names) == n else [
        f"joint {j + 1}" for j in range(n)]
    limits = np.asarray(effort_limits, dtype=float)
    with styled():
        fig, axes = new_figure(n, 1, sharex=True, figsize=(7.0, 2.4 * n + 1.2))
        low, high = np.full(n, np.inf), np.full(n, -np.inf)
        for c, (label, res) in enumerate(results.items()):
            after = res.u[res.t >= settle]
            low, high = np.minimum(low, after.min(axis=0)), np.maximum(high, after.max(axis=0))
            for j in range(n):
                peak = float(np.max(np.abs(res.u[:, j])))
                axes[j].plot(res.t, res.u[:, j], color=f"C{c}", lw=1.0, ls=("-", "--", ":")[c % 3],
                             label=f"{label} (peak {peak:.4g} / {limits[j]:.4g} N m)")
        for j in range(n):
            pad = 0.1 * max(high[j] - low[j], 1e-9)
            axes[j].set_ylim(low[j] - pad, high[j] + pad)
            axes[j].set_ylabel(f"τ {names[j]}\n(N m)")
            axes[j].legend(fontsize=7, loc="upper right", framealpha=0.9)
            plain_ticks(axes[j])
        axes[-1].set_xlabel("time (s)")
        fig.suptitle(f"Joint torques: Step 2, Step 3 and Table III (scale: after {settle:g} s)")
        fig.tight_layout()
    return fig


def error_norms_figure(results: dict[str, SimulationResult], settle: float):
    """|e| (mm, log) of several runs on one axis."""
    import numpy as np

    with styled():
        fig, ax = new_figure(figsize=(7.0, 3.6))
        for c, (label, res) in enumerate(results.items()):
            ax.semilogy(res.t, np.maximum(np.linalg.norm(res.e, axis=1) * 1e3, 1e-6),
                        color=f"C{c}", lw=1.0, label=label)
        ax.axvline(settle, color="0.5", ls=":", lw=1.0, label=f"settling window {settle:g} s")
        names = ", ".join(axis_label(a) for a in next(iter(results.values())).axes)
        ax.set_ylabel(f"|e| ({names}) (mm)")
        ax.set_xlabel("time (s)")
        ax.legend(fontsize=8, loc="upper right", framealpha=0.9)
        ax.set_title("Tracking error norm, all steps")
        fig.tight_layout()
    return fig


def paper_figures(outcomes: dict, out_dir: Path) -> dict[str, str]:
    """The figures of the paper's Figs 3-7 and 9-11 plus the engineer's extras.

    Returns {figure key: file name} for the report (captions: :data:`PAPER_CAPTIONS`).
    """
    out_dir = Path(out_dir)
    smc, fsmc, ofsmc = outcomes["smc"], outcomes["fsmc"], outcomes["ofsmc"]
    settle = smc.metrics.settling_window_s
    model = load_robot("two_link").task_model()  # joint names and the URDF's limits
    names = [axis_label(a) for a in smc.result.axes]
    plan = {
        "fig3_trajectory_smc": trajectory_figure(smc.result, "Fig. 3: desired and actual (SMC)"),
        "fig4_errors_smc": error_figure(smc.result, "Fig. 4: tracking error, SMC", settle),
        "fig5_torques_smc": torque_figure(smc.result, "Fig. 5: joint torques, SMC", model),
        "fig6_errors_fsmc": error_figure(fsmc.result, "Fig. 6: tracking error, FSMC", settle),
        "fig7_torques_fsmc": torque_figure(fsmc.result, "Fig. 7: joint torques, FSMC", model),
        "fig9_disturbance_ofsmc": disturbance_figure(
            ofsmc.result, "Fig. 9: challenging disturbance, Step 3"),
        "fig10_errors_ofsmc": error_figure(
            ofsmc.result, "Fig. 10: tracking error, Step 3 (OFSMC)", settle),
        "fig11_torques_ofsmc": torque_figure(ofsmc.result, "Fig. 11: joint torques, Step 3",
                                             model),
        "extra_trajectory_fsmc": trajectory_figure(fsmc.result, "Desired and actual (FSMC)"),
        "extra_sliding_smc": sliding_figure(smc.result, "Sliding variable s, SMC", settle),
        "extra_sliding_fsmc": sliding_figure(fsmc.result, "Sliding variable s, FSMC", settle),
        "extra_torque_zoom": torque_zoom_figure(
            {"SMC": smc.result, "FSMC": fsmc.result, "Step 3": ofsmc.result},
            min(5.0, 0.5 * smc.result.t[-1]), min(5.1, 0.5 * smc.result.t[-1] + 0.1),
            model.joint_names),
        "extra_stability": stability_figure(
            {o.key: o.trace for o in (smc, fsmc, ofsmc)},
            {o.key: o.result.gains for o in (smc, fsmc, ofsmc)}, names),
        "extra_error_norm": error_norms_figure(
            {"SMC": smc.result, "FSMC": fsmc.result, "Step 3": ofsmc.result}, settle),
        "extra_phase_smc": phase_figure(smc.result, "Sliding phase portrait, SMC"),
        "extra_phase_fsmc": phase_figure(fsmc.result, "Sliding phase portrait, FSMC"),
        "extra_spectrum_smc": torque_spectrum_figure(
            smc.result, f"Torque spectrum after {settle:g} s, SMC", settle, model),
        "extra_spectrum_fsmc": torque_spectrum_figure(
            fsmc.result, f"Torque spectrum after {settle:g} s, FSMC", settle, model),
    }
    overlay = {"Step 2 (Table II)": fsmc.result,
               ("Step 3 (ours, default cost)" if "step3_table_iii" in outcomes
                else "Step 3 (Table III)"): ofsmc.result}
    if "step3_table_iii" in outcomes:
        overlay["Table III on Step 3"] = outcomes["step3_table_iii"].result
    plan["step3_torque_overlay"] = torque_overlay_figure(
        overlay, load_robot("two_link").effort_limits, settle, model.joint_names)
    files = {}
    for key, fig in plan.items():
        save(fig, out_dir / f"{key}.png")
        files[key] = f"{key}.png"
    return files
