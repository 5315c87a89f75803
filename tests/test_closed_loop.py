"""Closed-loop properties on the reference scenario (the paper's three steps).

The full 10 s scenario runs once per session (about 15 s); the checks are the issue's:
SMC chatters at least 100x more than FSMC with the same gains, FSMC keeps |e| < 1 mm after
the settling window under the constant disturbance, and every stability margin is reported.
"""

from __future__ import annotations

import numpy as np
import pytest

from taskspace_fsmc.paper.scenario import PaperScenario, run_paper_steps


@pytest.fixture(scope="module")
def outcomes():
    return run_paper_steps(PaperScenario(), log=lambda _msg: None)[0]


def test_smc_chatters_at_least_100_times_more_than_fsmc(outcomes):
    smc = np.array(outcomes["smc"].metrics.chattering_index)
    fsmc = np.array(outcomes["fsmc"].metrics.chattering_index)
    assert np.all(smc >= 100 * fsmc), (smc, fsmc)


def test_fsmc_error_below_1mm_after_settling(outcomes):
    m = outcomes["fsmc"].metrics
    assert max(m.max_abs_error_after_settling_m) < 1e-3
    assert all(t is not None and t < m.settling_window_s for t in m.convergence_time_s)


def test_sliding_variable_settles(outcomes):
    """s decays from its initial value and stays small: |s| after 1 s < 5 % of |s(0)|."""
    for key in ("smc", "fsmc"):
        r = outcomes[key].result
        s0 = np.abs(r.s[0])
        late = np.abs(r.s[r.t >= 1.0]).max(axis=0)
        assert np.all(late < 0.05 * s0), (key, late, s0)


def test_all_stability_margins_reported(outcomes):
    keys = {"max_abs_delta_f_N", "K_margin_N", "max_abs_dDx_ii_dt", "A_margin", "min_eig_A",
            "min_eig_A_minus_half_dDx", "satisfied"}
    for key, o in outcomes.items():
        st = o.metrics.stability
        assert keys <= set(st), key
        assert len(st["K_margin_N"]) == 2 and len(st["A_margin"]) == 2
        assert np.all(np.isfinite(st["K_margin_N"])) and np.all(np.isfinite(st["A_margin"]))
    # Table II's gains satisfy eqs 32-33 along our motion under the constant disturbance
    assert outcomes["smc"].metrics.stability["satisfied"]
    assert outcomes["fsmc"].metrics.stability["satisfied"]


def test_delta_f_is_the_residual_of_the_closed_loop(outcomes):
    """D_x sdot = Delta f - K sw(s) - A s (eq 23) holds along the run, with sdot by differences."""
    o = outcomes["fsmc"]
    r, tr = o.result, o.trace
    from taskspace_fsmc.fuzzy import switching_function
    from taskspace_fsmc.robots import load_robot

    plant = load_robot("two_link").task_model()
    g = o.result.gains
    K, A, lam = np.array(g["K"]), np.array(g["A"]), np.array(g["lam"])
    dt = r.settings.dt_s
    stride = o.trace.t[1] / dt
    for row in range(10, len(tr.t) - 10, 97):
        k = int(round(row * stride))
        # xddot from the true dynamics at tick k (disturbance included) gives sdot exactly
        terms = plant.evaluate(r.q[k], r.qd[k])
        qdd = plant.forward_dynamics(r.q[k], r.qd[k], r.u[k] - terms.J.T @ r.disturbance[k])
        xddot = terms.J @ qdd + terms.Jdot_qd
        sdot = (xddot - r.xddot_d[k]) + lam * (r.xdot[k] - r.xdot_d[k])
        sw = switching_function(r.s[k], g["gamma1"], g["gamma2"])
        lhs = terms.D_x @ sdot
        rhs = tr.delta_f[row] - K * sw - A @ r.s[k]
        assert np.allclose(lhs, rhs, rtol=1e-8, atol=1e-8)
