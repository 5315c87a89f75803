"""Any controller can be tuned (issue 15.5): SMC, boundary-layer SMC and CT-PD through the
Parameterization interface, the sliding laws in the stability conditions' box."""

from __future__ import annotations

import json

import numpy as np
import pytest

import taskspace_fsmc as tf
from taskspace_fsmc.controllers.defaults import KD, KP
from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.paper import arm as paper
from taskspace_fsmc.paper.scenario import PaperScenario, paper_rollout_spec, table_gains
from taskspace_fsmc.tuning import FSMCParameterization, TuningObjective, stability_bounds
from taskspace_fsmc.tuning.parameterizations import (
    BoundaryLayerParameterization,
    PDParameterization,
    SMCParameterization,
    parameterization_for,
    search_bounds,
    start_gains,
)

DURATION = 0.3
FSMC_START = table_gains(paper.TABLE_II, fuzzy=True)


@pytest.fixture(scope="module")
def spec():
    return paper_rollout_spec(PaperScenario(), "challenging", duration_s=DURATION)


@pytest.mark.parametrize("full_A", [False, True])
def test_sliding_parameterisations_round_trip(full_A):
    A = np.array([[50.0, 5], [5, 40]]) if full_A else np.diag([50.0, 40])
    smc = tf.SlidingGains(lam=[10, 20], K=[1, 2], A=A)
    p = SMCParameterization(2, full_A=full_A)
    assert p.size == len(p.names()) == 4 + (3 if full_A else 2)
    back = p.decode(p.encode(smc))
    assert type(back) is tf.SlidingGains and np.allclose(back.A, A)
    bl = tf.BoundaryLayerGains(lam=[10, 20], K=[1, 2], A=A, phi=0.07)
    q = BoundaryLayerParameterization(2, full_A=full_A)
    assert q.names()[-1] == "phi" and q.size == p.size + 1
    back = q.decode(q.encode(bl))
    assert type(back) is tf.BoundaryLayerGains and back.phi == 0.07
    with pytest.raises(InvalidParameterError, match="shape"):
        p.decode(np.ones(p.size + 1))


def test_pd_parameterisation_round_trips_and_searches_around_the_default():
    p = PDParameterization(3)
    g = start_gains(p, FSMC_START)
    assert np.all(g.kp == KP) and np.all(g.kd == KD)
    back = p.decode(p.encode(g))
    assert type(back) is tf.PDGains and np.array_equal(back.kp, g.kp)
    box = p.bounds(g)
    assert np.allclose(box.low, [KP / 16] * 3 + [KD / 4] * 3)
    assert np.allclose(box.high, [KP * 16] * 3 + [KD * 4] * 3)


def test_registry_names_pick_their_parameterisation():
    assert type(parameterization_for("fsmc", 2)) is FSMCParameterization
    assert type(parameterization_for("smc", 2, full_A=True)) is SMCParameterization
    assert type(parameterization_for("bl-smc", 2)) is BoundaryLayerParameterization
    assert type(parameterization_for("ct-pd", 2)) is PDParameterization
    assert parameterization_for("smc", 2).controller.name == "smc"
    with pytest.raises(InvalidParameterError, match="choose one of fsmc, smc, bl-smc, ct-pd"):
        parameterization_for("lqr", 2)


def test_sliding_laws_get_the_fsmc_stability_box(spec):
    # the same conditions (eqs 32-33), evaluated on each law's own rollout from the same lam,
    # K, A: K_i >= 1.2 max |Delta f_i| and A_ii >= 1.2 max |dD_x,ii/dt| / 2 along it; the K
    # bounds come out as the FSMC's to 5 % (the A bounds differed by 6.5 % on one axis: the
    # switching function changes the motion dD_x/dt is taken on)
    fsmc = stability_bounds(TuningObjective(spec, FSMCParameterization(2)), FSMC_START)
    for p in (SMCParameterization(2), BoundaryLayerParameterization(2)):
        objective = TuningObjective(spec, p)
        box = search_bounds(objective, start_gains(p, FSMC_START))
        assert len(box.low) == p.size
        np.testing.assert_allclose(box.low[2:4], fsmc.low[2:4], rtol=0.05)
        assert np.all(box.low[2:4] >= 1.2 * np.array(box.max_abs_delta_f_N) - 1e-12)
        assert np.all(box.low[4:6] >= 1.2 * np.array(box.max_abs_dDx_ii_dt) / 2 - 1e-12)
    assert box.low[-1] == fsmc.low[-1] and box.high[-1] == fsmc.high[-1]  # phi: gamma's


@pytest.mark.parametrize("controller", ["smc", "bl-smc", "ct-pd"])
def test_tune_controller_writes_gains_that_simulate_reruns(controller, tmp_path, capsys):
    from taskspace_fsmc.cli import main

    out = tmp_path / "tune"
    assert main(["tune", "--controller", controller, "--budget", "12", "--population", "6",
                 "--duration", str(DURATION), "--no-progress", "--out", str(out)]) == 0
    best = json.loads((out / "best_gains.json").read_text())
    assert best["controller"] == controller and best["nfev"] == 12
    assert best["search_box"]["names"] == parameterization_for(controller, 2).names()
    assert main(["simulate", "--gains", str(out / "best_gains.json"),
                 "--out", str(tmp_path / "sim")]) == 0
    sim = json.loads((tmp_path / "sim" / "metrics.json").read_text())
    assert sim["controller"] == controller
    for key, value in best["gains"].items():
        np.testing.assert_array_equal(sim["gains"][key], value)
    # simulate reruns the tuned scenario: the tuned MRSE (compiled batch vs one rollout)
    assert sim["mrse_m"] == pytest.approx(best["mrse_m"], rel=1e-9)
