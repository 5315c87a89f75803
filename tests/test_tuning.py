"""The FSMC tuning problem: parameterisation, stability bounds, penalties, executors."""

from __future__ import annotations

import json

import numpy as np
import pytest

import taskspace_fsmc as tf
from taskspace_fsmc.paper import arm as paper
from taskspace_fsmc.paper.scenario import PaperScenario, paper_rollout_spec, table_gains
from taskspace_fsmc.tuning import (
    PENALTY,
    CostWeights,
    FSMCParameterization,
    GainBounds,
    RolloutSpec,
    StabilityBounds,
    TuningObjective,
    stability_bounds,
    tune,
)
from taskspace_fsmc.tuning.executors import ProcessExecutor, SerialExecutor

SHORT = 0.3  # s: tuning mechanics need only a short rollout


@pytest.fixture(scope="module")
def objective():
    spec = paper_rollout_spec(PaperScenario(), "challenging", duration_s=SHORT)
    return TuningObjective(spec, FSMCParameterization(2))


@pytest.fixture(scope="module")
def bounds(objective):
    return stability_bounds(objective, table_gains(paper.TABLE_II, fuzzy=True))


@pytest.mark.parametrize("full_A", [False, True])
def test_parameterisation_round_trip_and_positive_definite(full_A, rng):
    p = FSMCParameterization(3, full_A=full_A)
    assert p.size == len(p.names()) == 3 + 3 + (6 if full_A else 3) + 2
    A = np.array([[50.0, 5, 1], [5, 40, 2], [1, 2, 30]]) if full_A else np.diag([50, 40, 30.0])
    g = tf.FSMCGains(lam=[10, 20, 30], K=[1, 2, 3], A=A, gamma1=0.1, gamma2=0.2)
    back = p.decode(p.encode(g))
    assert np.allclose(back.A, g.A) and np.allclose(back.lam, g.lam) and back.gamma2 == 0.2
    for _ in range(200):  # every point of a box with positive Cholesky diagonal is PD
        x = np.concatenate([rng.uniform(1, 10, 6), rng.uniform(0.1, 10, p.n_A),
                            rng.uniform(0.01, 1, 2)])
        if full_A:
            x[6:12] = rng.uniform(-10, 10, 6)
            x[[6, 8, 11]] = rng.uniform(0.1, 10, 3)
        assert np.linalg.eigvalsh(p.decode(x).A).min() > 0


def test_stability_bounds_raise_k_and_a_to_the_conditions(bounds):
    max_df = np.array(bounds.max_abs_delta_f_N)
    n = 2
    assert np.all(bounds.low[n:2 * n] >= 1.2 * max_df - 1e-12)
    assert np.all(bounds.low[2 * n:3 * n] >= 1.2 * np.array(bounds.max_abs_dDx_ii_dt) / 2 - 1e-12)
    assert np.all(bounds.low < bounds.high)
    assert np.all(max_df > 1.0)  # 10 % length errors and 5-30 N pushes: several newtons


def test_stability_bounds_that_cannot_be_met(objective):
    with pytest.raises(tf.InvalidParameterError, match="raise the upper bounds"):
        stability_bounds(objective, table_gains(paper.TABLE_II, fuzzy=True),
                         GainBounds(K=(1.0, 2.0)))


def test_failed_rollout_is_penalised_not_fatal():
    ref = tf.PointToPoint([1.2, 0.3], [1.85, 0.0], duration=0.3)
    q0 = paper.inverse_kinematics(paper.TRUE_PARAMETERS, np.array([1.2, 0.3]))
    # the reference leaves the reach (1.85 > 1.8 m): without the check before the run, the
    # rollout reaches the singularity and stops there
    spec = RolloutSpec(robot="two_link", reference=ref, disturbance=tf.NoDisturbance(2),
                       q0=tuple(q0), settings=tf.SimulationSettings(duration_s=1.0,
                                                                    check_reference=False,
                                                                    ideal_plant=True),
                       settling_window_s=0.5)
    obj = TuningObjective(spec, FSMCParameterization(2))
    ev = obj.evaluate(obj.parameterization.encode(table_gains(paper.TABLE_II, fuzzy=True)))
    assert ev.cost > PENALTY
    assert ev.failure.startswith("stopped at t=0.231 s: SingularConfigurationError: singular")


def test_an_unreachable_reference_is_refused_once_before_any_rollout():
    ref = tf.PointToPoint([1.2, 0.3], [1.85, 0.0], duration=0.3)
    q0 = paper.inverse_kinematics(paper.TRUE_PARAMETERS, np.array([1.2, 0.3]))
    spec = RolloutSpec(robot="two_link", reference=ref, disturbance=tf.NoDisturbance(2),
                       q0=tuple(q0), settings=tf.SimulationSettings(duration_s=1.0),
                       settling_window_s=0.5)
    obj = TuningObjective(spec, FSMCParameterization(2))
    x = obj.parameterization.encode(table_gains(paper.TABLE_II, fuzzy=True))
    with pytest.raises(tf.WorkspaceError, match="reach"):
        obj.evaluate_many(np.array([x]))  # a property of the scenario, not of the gains
    box = StabilityBounds([0.0, 0.0], [0.0, 0.0], 1.0, low=x * 0.9, high=x * 1.1)
    with pytest.raises(tf.WorkspaceError, match="reach"):  # fatal in tune, not penalised
        tune(TuningObjective(spec, FSMCParameterization(2)), box, budget=16, population=4)


def test_cost_weights(objective):
    x = objective.parameterization.encode(table_gains(paper.TABLE_II, fuzzy=True))
    plain = objective.evaluate(x)
    weighted = TuningObjective(objective.spec, objective.parameterization,
                               CostWeights(rms_torque=1e-6)).evaluate(x)
    assert weighted.cost == pytest.approx(plain.mrse_m + 1e-6 * plain.rms_torque_Nm)
    with pytest.raises(tf.InvalidParameterError):
        CostWeights(chattering=-1)


def run(objective, bounds, executor, seed=3):
    return tune(objective, bounds, budget=16, population=4, seed=seed, executor=executor,
                start=table_gains(paper.TABLE_II, fuzzy=True))


def test_tuning_beats_its_start_and_respects_the_box(objective, bounds):
    res = run(objective, bounds, SerialExecutor())
    start = objective.evaluate(np.clip(objective.parameterization.encode(
        table_gains(paper.TABLE_II, fuzzy=True)), bounds.low, bounds.high))
    assert res.cost <= start.cost
    x = objective.parameterization.encode(res.gains)
    assert np.all(x >= bounds.low - 1e-12) and np.all(x <= bounds.high + 1e-12)
    assert res.nfev == 16 and res.cost == pytest.approx(res.evaluation.cost, rel=0, abs=0)
    costs = [r.best_cost for r in res.iterations]
    assert costs == sorted(costs, reverse=True)
    doc = json.loads(json.dumps(res.best_gains_json()))
    assert tf.FSMCGains.from_dict(doc["gains"]).to_dict() == res.gains.to_dict()


def test_same_seed_same_result_serial_and_two_processes(objective, bounds):
    serial = run(objective, bounds, SerialExecutor())
    pool = ProcessExecutor(2)
    try:
        parallel = run(objective, bounds, pool)
    finally:
        pool.close()
    assert parallel.cost == serial.cost
    assert parallel.gains.to_dict() == serial.gains.to_dict()


def test_dask_local_cluster_on_loopback_gives_the_serial_result(objective, bounds):
    pytest.importorskip("dask.distributed")
    from taskspace_fsmc.tuning.executors import DaskExecutor

    serial = run(objective, bounds, SerialExecutor())
    ex = DaskExecutor(None, workers=2)
    try:
        assert ex.cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        assert "127.0.0.1" in ex.client.dashboard_link
        for addr in ex.client.scheduler_info()["workers"]:
            assert addr.startswith("tcp://127.0.0.1:")
        distributed = run(objective, bounds, ex)
    finally:
        ex.close()
    assert distributed.cost == serial.cost
    assert distributed.gains.to_dict() == serial.gains.to_dict()


def test_tune_command_writes_gains_that_simulate_loads(tmp_path, capsys):
    from taskspace_fsmc.cli import main

    code = main(["tune", "--budget", "8", "--population", "4", "--duration", "0.3",
                 "--workers", "1", "--no-progress", "--out", str(tmp_path)])
    assert code == 0
    for name in ("best_gains.json", "iterations.jsonl", "convergence.png", "tuning.json"):
        assert (tmp_path / name).is_file(), name
    code = main(["simulate", "--gains", str(tmp_path / "best_gains.json"), "--duration", "0.5",
                 "--out", str(tmp_path / "sim")])
    assert code == 0
    sim = json.loads((tmp_path / "sim" / "metrics.json").read_text())
    best = json.loads((tmp_path / "best_gains.json").read_text())
    assert np.allclose(sim["gains"]["K"], best["gains"]["K"])
    capsys.readouterr()
    assert main(["tune", "--budget", "0", "--out", str(tmp_path)]) == 2


def test_samba_on_the_reference_scenario_meets_the_papers_claims():
    """The issue's acceptance case, on Step 3's full 10 s scenario with reproduce's settings.

    Paper's cost (MRSE) and the stability-derived box: at least 30 % below Table II's MRSE
    and below Table III's. The default cost: below Table II's MRSE, every joint's chattering
    within 10 times Table II's, inside the URDF's limits. With the effort weight: below
    Table II on MRSE and RMS torque.
    """
    from taskspace_fsmc.paper.scenario import TuningPlan, run_paper_tuning
    from taskspace_fsmc.simulation import compiled as kernel

    if not kernel.available():
        pytest.skip("400-rollout tuning runs in seconds only with the compiled kernel")
    plan = TuningPlan(budget=400, population=20, seed=0, effort=True)
    tunings = run_paper_tuning(PaperScenario(), plan, progress=False, log=lambda _m: None)
    spec = paper_rollout_spec(PaperScenario(), "challenging")
    objective = TuningObjective(spec, FSMCParameterization(2))
    table = {name: objective.evaluate(objective.parameterization.encode(
        table_gains(t, fuzzy=True))) for name, t in (("II", paper.TABLE_II),
                                                      ("III", paper.TABLE_III))}
    tuned = tunings["ofsmc_paper"].result.evaluation
    assert tuned.mrse_m <= 0.7 * table["II"].mrse_m
    assert tuned.mrse_m < table["III"].mrse_m
    deployed, table_ii = objective._per_plant_metrics(
        [tunings["ofsmc"].result.gains, table_gains(paper.TABLE_II, fuzzy=True)])
    assert deployed[0]["mrse_m"] < table_ii[0]["mrse_m"]
    assert np.all(np.array(deployed[0]["chattering_index"])
                  <= 10 * np.array(table_ii[0]["chattering_index"]))
    assert deployed[0]["limits"]["within_limits"], deployed[0]["limits"]["violations"]
    effort = tunings["ofsmc_effort"].result.evaluation
    assert effort.mrse_m < table["II"].mrse_m
    assert effort.rms_torque_Nm < table["II"].rms_torque_Nm
