"""report.md: the paper's claims beside our figures, step by step, and where we differ."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from taskspace_fsmc.io import atomic_write_text
from taskspace_fsmc.paper.figures import PAPER_CAPTIONS


def _fmt(values, scale=1.0, digits=3) -> str:
    if values is None:
        return "never"
    if isinstance(values, (list, tuple)):
        return ", ".join(_fmt(v, scale, digits) for v in values)
    return f"{values * scale:.{digits}g}"


def torque_comparison(outcomes: dict) -> dict:
    """Figures the paper quotes: SMC torque ranges, and the Step 2 -> Step 3 torque change."""
    smc, fsmc, ofsmc = (outcomes[k].result for k in ("smc", "fsmc", "ofsmc"))
    settle = outcomes["smc"].metrics.settling_window_s
    after = smc.t >= settle
    swing = np.abs(np.diff(smc.u[after], axis=0))
    change = np.abs(ofsmc.u - fsmc.u)[after]
    return {
        "smc_torque_range_Nm": [[float(smc.u[after, j].min()), float(smc.u[after, j].max())]
                                for j in range(smc.u.shape[1])],
        "smc_median_step_swing_Nm": np.median(swing, axis=0).tolist(),
        "smc_max_step_swing_Nm": swing.max(axis=0).tolist(),
        "fsmc_max_step_swing_Nm": np.abs(np.diff(fsmc.u[after], axis=0)).max(axis=0).tolist(),
        "step2_to_step3_abs_change_Nm": [[float(np.percentile(change[:, j], 5)),
                                          float(np.percentile(change[:, j], 95))]
                                         for j in range(change.shape[1])],
        "step2_to_step3_rms_change_Nm": (np.sqrt(np.mean(ofsmc.u**2, axis=0))
                                         - np.sqrt(np.mean(fsmc.u**2, axis=0))).tolist(),
    }


def claims(summary: dict, tc: dict | None = None) -> list[tuple[str, str, str]]:
    """(paper claim, ours, verdict) per claim of the paper, from the reproduction's numbers.

    Verdicts: "reproduced", "partly" (the effect is there, the number differs because the
    paper leaves the scenario open), "not reproduced" (with the reason in the report).
    """
    steps = summary["steps"]
    sc = summary["scenario"]
    smc, fsmc, ofsmc = steps["smc"], steps["fsmc"], steps["ofsmc"]
    settle = sc["settling_window_s"]
    ratio = min(a / b if b > 0 else float("inf")
                for a, b in zip(smc["chattering_index"], fsmc["chattering_index"], strict=True))
    rows = []
    smc_range = ""
    if tc is not None:
        smc_range = (f"; torque after {settle:g} s spans {_fmt(tc['smc_torque_range_Nm'][0])} "
                     f"/ {_fmt(tc['smc_torque_range_Nm'][1])} N m (joints 1 / 2)")
    rows.append(("Step 1: SMC chatters (torques over 46-786 N m, joint 1; 24-358 N m, "
                 "joint 2)",
                 f"chattering index {_fmt(smc['chattering_index'])} N m{smc_range}",
                 "reproduced" if ratio > 10 else "not reproduced"))
    after = smc["max_abs_error_after_settling_m"]
    factors = [a / p for a, p in zip(after, (14e-6, 32e-5), strict=False)]
    rows.append(("Step 1: max error 0.014 mm on X, 0.32 mm on Y",
                 f"max abs error after {settle:g} s: {_fmt(after, 1e3)} mm (world x / z), "
                 f"{_fmt(factors, 1, 2)} times the paper's",
                 "partly: within a factor of 10 (the paper gives no trajectory or start)"
                 if all(0.1 <= f <= 10 for f in factors) else
                 "partly: another order of magnitude (the paper gives no trajectory or "
                 "start)"))
    rows.append(("Step 2: FSMC removes the chattering",
                 f"SMC's chattering index is {ratio:.3g} times FSMC's or more",
                 "reproduced" if ratio > 10 else "not reproduced"))
    conv = fsmc["convergence_time_s"]
    rows.append(("Step 2: X error reaches zero after 0.189 s; Y error below 8e-4 mm",
                 f"within {sc['convergence_tol_m'] * 1e3:g} mm after {_fmt(conv)} s; "
                 f"max abs error after {settle:g} s "
                 f"{_fmt(fsmc['max_abs_error_after_settling_m'], 1e3)} mm",
                 "not reproduced: a small residual error remains (a smooth switching law "
                 "cannot reach exactly zero)"))
    if "step3_table_ii" in steps:
        base = steps["step3_table_ii"]
        gains = ("our SAMBA gains (default cost)" if summary.get("tuning")
                 else "Table III gains")
        better = ofsmc["mrse_m"] < base["mrse_m"]
        rows.append(("Step 3: SAMBA-tuned gains give smaller errors than Table II's",
                     f"MRSE {_fmt(ofsmc['mrse_m'], 1e3, 4)} mm with {gains} against "
                     f"{_fmt(base['mrse_m'], 1e3, 4)} mm with Table II, both under Step 3's "
                     "disturbance", "reproduced" if better else "not reproduced"))
    else:
        rows.append(("Step 3: SAMBA-tuned gains give smaller errors than Step 2",
                     f"MRSE {_fmt(ofsmc['mrse_m'], 1e3, 4)} mm with Table III gains under the "
                     f"challenging disturbance; Step 2: {_fmt(fsmc['mrse_m'], 1e3, 4)} mm under "
                     "a constant one",
                     "not tested in this run: Table II was not run on Step 3's scenario "
                     "(reproduce --budget N > 0 tunes and compares)"))
    held = {k: steps[k]["stability"]["satisfied"] for k in ("smc", "fsmc", "ofsmc")
            if steps[k].get("stability")}
    rows.append(("The gains satisfy the stability conditions (32)-(33)",
                 "; ".join(f"{k.upper()}: {'hold' if v else 'fail'}" for k, v in held.items()),
                 "reproduced" if held and all(held.values()) else "not reproduced"))
    return rows


def claims_table(summary: dict, tc: dict | None = None) -> str:
    lines = ["| paper claim | ours | verdict |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in claims(summary, tc)]
    return "\n".join(lines)


def write_report(path: Path, summary: dict, figures: dict[str, str], outcomes: dict) -> Path:
    steps = summary["steps"]
    sc = summary["scenario"]
    tc = torque_comparison(outcomes)
    smc, fsmc, ofsmc = steps["smc"], steps["fsmc"], steps["ofsmc"]
    ratio = [a / b if b > 0 else float("inf")
             for a, b in zip(smc["chattering_index"], fsmc["chattering_index"], strict=True)]
    def img(key: str, alt: str) -> str:
        """The image, then its caption as an italic line (report.html shows it under it)."""
        if key not in figures:  # a figure set without it: no broken link
            return ""
        caption = PAPER_CAPTIONS.get(key, alt)
        return f"![{alt}]({figures[key]})\n*{caption}*\n"

    def step_table(step: dict) -> str:
        rows = [
            ("max abs error, world x / world z (the paper's X / Y) (mm)",
             _fmt(step["max_abs_error_m"], 1e3)),
            (f"max abs error after {sc['settling_window_s']:g} s, world x / world z (mm)",
             _fmt(step["max_abs_error_after_settling_m"], 1e3)),
            ("MRSE, eq 53 (mm)", _fmt(step["mrse_m"], 1e3, 4)),
            (f"convergence time to {sc['convergence_tol_m'] * 1e3:g} mm (s)",
             _fmt(step["convergence_time_s"])),
            ("RMS torque, joints 1 / 2 (N m)", _fmt(step["rms_torque_Nm"])),
            ("peak torque (N m)", _fmt(step["peak_torque_Nm"])),
            ("chattering index (N m)", _fmt(step["chattering_index"])),
            ("K_i - max abs Δf_i (N)", _fmt(step["stability"]["K_margin_N"])),
            ("A_ii - max abs dD_ii/dt / 2 (N s/m)", _fmt(step["stability"]["A_margin"])),
            ("min eig A; min over t of eig(A - dD/dt / 2)",
             f"{step['stability']['min_eig_A']:.3g}; "
             f"{step['stability']['min_eig_A_minus_half_dDx']:.3g}"),
            ("stability conditions hold along the run", str(step["stability"]["satisfied"])),
        ]
        return "| quantity | ours |\n|---|---|\n" + "\n".join(f"| {a} | {b} |" for a, b in rows)

    traj = sc["trajectory"]
    tuned = bool(summary.get("tuning"))
    step3_gains = ("our gains, tuned by SAMBA on the default cost (MRSE + chattering growth "
                   "over Table II's + effort and joint-limit penalties); the paper's MRSE-only "
                   "cost and Table III are beside them in the tuning section below" if tuned
                   else "the paper's Table III gains on our scenario (--budget N tunes ours)")
    step3_heading = ("Step 3: FSMC with our default-cost SAMBA gains under the challenging "
                     "disturbance" if tuned else
                     "Step 3: FSMC with the paper's Table III gains under the challenging "
                     "disturbance")
    text = f"""# Reproduction of the paper's three simulation steps

Paper: *{summary['paper']}*. All numbers below were produced by `taskspace-fsmc reproduce`;
`metrics.json` beside this file holds them with every setting.

## Summary: the paper's claims and ours

{claims_table(summary, tc)}

## Scenario (settings the paper leaves open)

- Arm: the paper's two-link arm (Table I), point masses at the link ends, moving in the
  vertical x-z plane; the controller uses the estimated parameters L1^ = 1.1 m, L2^ = 0.9 m,
  m1^ = 9.5 kg, m2^ = 7.5 kg. The paper's "X, Y" are world x and z.
- Trajectory: circle of radius {traj['radius_m']} m about ({_fmt(traj['center_m'])}) m,
  one lap in {traj['period_s']} s. Start at rest {_fmt(sc['initial_offset_m'], 1e3)} mm off
  the circle's start, q0 = ({_fmt(sc['initial_q_rad'], 1, 4)}) rad.
- {sc['duration_s']} s simulated; controller at {sc['controller_rate_Hz']:g} Hz with
  zero-order hold; plant integrated by {sc['integrator'].upper()} with {sc['substeps']}
  step(s) per control period, on the true model (Pinocchio's ABA). The plant enforces
  the URDF's limits (joint stops at +-6.2832 rad, 2000 N m effort saturation): they never
  act in these runs, which are the same to the bit on an ideal plant
  (`tests/test_limits.py`), so they do not change the figures.
- The tracking error uses the true end-effector position and velocity (task-space
  sensing); the model terms D_x^, H_x^ and the Jacobian come from the estimated model.
- Disturbance: constant {_fmt(sc['constant_disturbance_N'])} N per axis in Steps 1-2; in
  Step 3 the time-varying profile plotted in Fig. 9 (steps at 2 s and 4.5 s, a 0.5 Hz
  sinusoid, an 8 Hz burst at 7-7.6 s; formula in `ChallengingDisturbance`).

## Step 1: SMC (Table II gains)

Paper: the torques chatter, over 46-786 N m on joint 1 and 24-358 N m on joint 2; max
tracking error 14e-6 m on X and 32e-5 m on Y.

Ours: the torque after {sc['settling_window_s']:g} s spans
{_fmt(tc['smc_torque_range_Nm'][0])} N m on joint 1 and {_fmt(tc['smc_torque_range_Nm'][1])}
N m on joint 2; from one 1 ms sample to the next it jumps by {_fmt(tc['smc_median_step_swing_Nm'])}
N m (median) and up to {_fmt(tc['smc_max_step_swing_Nm'])} N m (joints 1 / 2): chattering, as
the paper says. After the settling window the error stays below
{_fmt(smc['max_abs_error_after_settling_m'], 1e3)} mm (X / Y).

{step_table(smc)}

{img('fig3_trajectory_smc', 'Fig 3')}
{img('fig4_errors_smc', 'Fig 4')}
{img('fig5_torques_smc', 'Fig 5')}
{img('extra_sliding_smc', 's, SMC')}

## Step 2: FSMC (Table II gains)

Paper: no chattering; the X error reaches zero after 0.189 s, the Y error stays below
8e-7 m.

Ours: no chattering: the largest sample-to-sample torque change after the settling window is
{_fmt(tc['fsmc_max_step_swing_Nm'])} N m, and the chattering index of SMC is
{_fmt(ratio)} times FSMC's (joints 1 / 2). The error converges to within
{sc['convergence_tol_m'] * 1e3:g} mm after {_fmt(fsmc['convergence_time_s'])} s and stays below
{_fmt(fsmc['max_abs_error_after_settling_m'], 1e3)} mm after {sc['settling_window_s']:g} s. It
does not reach zero: inside the fuzzy boundary layer (|s| < gamma) the switching term is a
finite-gain feedback, so the residual uncertainty Δf (up to
{_fmt(fsmc['stability']['max_abs_delta_f_N'])} N here) leaves a small error, the price of
removing the chattering.

{step_table(fsmc)}

{img('fig6_errors_fsmc', 'Fig 6')}
{img('fig7_torques_fsmc', 'Fig 7')}
{img('extra_sliding_fsmc', 's, FSMC')}
{img('extra_trajectory_fsmc', 'trajectory FSMC')}

## {step3_heading}

Paper: with the SAMBA-tuned gains of Table III, errors are smaller than in Step 2 and the
torques drop by 42-57 N m (joint 1) and 4.3-7.2 N m (joint 2).

Ours ({step3_gains}): MRSE {_fmt(ofsmc['mrse_m'], 1e3, 4)} mm against
{_fmt(fsmc['mrse_m'], 1e3, 4)} mm in Step 2, max error after settling
{_fmt(ofsmc['max_abs_error_after_settling_m'], 1e3)} mm. The torque differs from Step 2 by
{_fmt(tc['step2_to_step3_abs_change_Nm'][0])} N m on joint 1 and
{_fmt(tc['step2_to_step3_abs_change_Nm'][1])} N m on joint 2 (5th-95th percentile of
abs(u3 - u2) over time); RMS torque changes by {_fmt(tc['step2_to_step3_rms_change_Nm'])} N m.

{step_table(ofsmc)}

{img('fig9_disturbance_ofsmc', 'Fig 9')}
{img('fig10_errors_ofsmc', 'Fig 10')}
{img('fig11_torques_ofsmc', 'Fig 11')}
{img('step3_torque_overlay', 'Step 3 torque overlay')}

{tuning_section(summary, figures)}

## Chattering and stability, all steps

{img('extra_error_norm', 'error norm, all steps')}
{img('extra_torque_zoom', 'torque zoom')}
{img('extra_spectrum_smc', 'torque spectrum, SMC')}
{img('extra_spectrum_fsmc', 'torque spectrum, FSMC')}
{img('extra_phase_smc', 'phase portrait, SMC')}
{img('extra_phase_fsmc', 'phase portrait, FSMC')}
{img('extra_stability', 'stability conditions')}

## Where we differ from the paper, and why

- **Trajectory, initial state, duration, step, integrator** are not given in the paper; ours
  are listed above. Absolute error figures therefore cannot match the paper's digit for digit.
- **Misprints corrected** (equation by equation in [paper-notes.md](paper-notes.md)): eqs
  (55), (57), (61), (63) and the FSMC memberships (37)-(38), read as the standard Z/S splines,
  continuous for any gamma. The corrected closed form agrees with Pinocchio to round-off
  (tests/test_paper_closed_form.py).
- **Frame**: the paper's closed forms live in the rotating tip frame; we track position in the
  world frame, with D_x,world = R D_x,tip R^T, so the gains act on world X and Y.
- **Disturbance of Step 3**: Fig. 9 has no formula; ours is documented above.
- **Step 3 gains**: with tuning, ours come from our own SAMBA run on our scenario; the paper's
  Table III gains are simulated beside them. Budget, population and seed are ours (the paper
  gives none).
- **Errors that never reach exactly zero** in Steps 2-3: a continuous switching law with a
  finite boundary layer leaves a residual error proportional to the uncertainty; the paper's
  claim of exact zero error is not reproduced and cannot be with a smooth law.
"""
    return atomic_write_text(path, text)


def _limit_cells(step: dict) -> tuple[str, str]:
    """(peak applied torque / effort limit per joint, within all limits) of one step."""
    lim = step.get("limits") or {}
    peak = lim.get("peak_applied_torque_Nm", step["peak_torque_Nm"])
    effort = lim.get("effort_limit_Nm")
    cells = (", ".join(f"{p:.4g} / {e:.4g}" for p, e in zip(peak, effort, strict=True))
             if effort else _fmt(peak))
    return cells, str(lim.get("within_limits", "n/a"))


#: Step 3's rows in the tuning table: whose gains, tuned with which cost
STEP3_ROWS = [("ofsmc", "ours, SAMBA on the default cost (Step 3's headline)"),
              ("ofsmc_paper", "ours, SAMBA on the paper's cost (MRSE alone)"),
              ("ofsmc_effort", "ours, SAMBA on MRSE + effort"),
              ("step3_table_ii", "the paper's Table II (Step 2's gains)"),
              ("step3_table_iii", "the paper's Table III (the paper's SAMBA)")]


def tuning_section(summary: dict, figures: dict[str, str]) -> str:
    """Step 3's tuning: our SAMBA gains under both costs beside Table II and Table III."""
    tunings = summary.get("tuning") or {}
    steps = summary["steps"]
    if not tunings or "step3_table_ii" not in steps:
        return ""
    lines = ["| gains | MRSE (mm) | max abs e after settling (mm) | RMS torque (N m) | "
             "chattering index per joint (N m) | peak applied torque / effort limit (N m) | "
             "within limits | lam | K | A diag | gamma1, gamma2 |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, label in STEP3_ROWS:
        if key not in steps:
            continue
        st = steps[key]
        g = st["gains"]
        a_diag = [g["A"][i][i] for i in range(len(g["A"]))]
        peak, within = _limit_cells(st)
        lines.append(
            f"| {label} | {st['mrse_m'] * 1e3:.4f} | "
            f"{_fmt(st['max_abs_error_after_settling_m'], 1e3)} | {_fmt(st['rms_torque_Nm'])} | "
            f"{_fmt(st['chattering_index'])} | {peak} | {within} | {_fmt(g['lam'])} | "
            f"{_fmt(g['K'])} | {_fmt(a_diag)} | {g['gamma1']:.3g}, {g['gamma2']:.3g} |")
    t2, t3 = steps["step3_table_ii"], steps["step3_table_iii"]
    verdict = []
    for key, name in (("ofsmc", "Default cost (the headline)"),
                      ("ofsmc_paper", "The paper's cost")):
        if key not in steps:
            continue
        st = steps[key]
        gain = 1 - st["mrse_m"] / t2["mrse_m"]
        chatter = max(c / r if r > 0 else float("inf")
                      for c, r in zip(st["chattering_index"], t2["chattering_index"],
                                      strict=True))
        _, within = _limit_cells(st)
        verdict.append(
            f"- {name}: MRSE {st['mrse_m'] * 1e3:.4f} mm against {t2['mrse_m'] * 1e3:.4f} mm "
            f"with Table II ({gain * 100:.1f} % lower) and {t3['mrse_m'] * 1e3:.4f} mm with "
            f"Table III ({'better' if st['mrse_m'] < t3['mrse_m'] else 'not better'}); the "
            f"worst joint's chattering index is {chatter:.3g} times Table II's; within the "
            f"URDF's limits: {within}.")
    if "ofsmc_paper" in steps:
        verdict.append("- The paper's cost knows nothing of chattering or effort limits: its "
                       "optimum makes the switching steep (gamma near its lower bound). The "
                       "default cost charges the growth of chattering over Table II's and "
                       "time at the effort limit, so its gains are the ones to deploy.")
    if "ofsmc_effort" in steps:
        eff = steps["ofsmc_effort"]
        both = (eff["mrse_m"] < t2["mrse_m"]
                and np.mean(eff["rms_torque_Nm"]) < np.mean(t2["rms_torque_Nm"]))
        verdict.append(
            f"- MRSE + effort (weight {tunings['ofsmc_effort']['weights']['rms_torque']:.3g} m "
            f"per N m, 10 times the MRSE term at Table II's gains): MRSE "
            f"{eff['mrse_m'] * 1e3:.4f} mm, mean RMS torque "
            f"{np.mean(eff['rms_torque_Nm']):.2f} N m against Table II's "
            f"{np.mean(t2['rms_torque_Nm']):.2f} N m: "
            + ("better on both at once." if both else
               "no gains in the box beat Table II on both at once here; the table shows the "
               "trade-off found (lower torque costs error, or the reverse)."))
    info = []
    for t in tunings.values():
        box = dict(zip(t["search_box"]["names"], zip(t["search_box"]["low"],
                                                      t["search_box"]["high"], strict=True),
                       strict=True))
        binding = t.get("binding_bounds") or []
        bind = ("; bounds that bind: " + ", ".join(
            f"{b['name']} {b['side']} {b['value']:.4g} ({b['source']})" for b in binding)
            if binding else "; no bound binds")
        info.append(f"- {t['title']}: {t['nfev']} rollouts in {t['wall_time_s']:.1f} s on "
                    f"{t['executor']}, {t['failed_rollouts']} failed; best cost "
                    f"{t['cost']:.4g} ({t.get('message', '')}). Search box (stability-derived "
                    "lower bounds for K and A): "
                    + ", ".join(f"{k} [{lo:.3g}, {hi:.3g}]" for k, (lo, hi) in box.items())
                    + bind)
    img = (f"![tuning convergence]({figures['step3_tuning_convergence']})\n"
           f"*{PAPER_CAPTIONS['step3_tuning_convergence']}*\n"
           if "step3_tuning_convergence" in figures else "")
    return ("## Step 3 tuning: our SAMBA under both costs beside the paper's gains\n\n"
            "All rows on the Step 3 scenario (challenging disturbance); each row says whose "
            "gains it runs. The box for K and A comes from eqs 32-33 evaluated along the "
            "motion with Table II's gains (x 1.2).\n\n"
            + "\n".join(lines) + "\n\n" + "\n".join(verdict) + "\n\n" + "\n".join(info)
            + "\n\n" + img + "\n")
