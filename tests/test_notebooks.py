"""Every notebook runs top to bottom headless (short runs), and its numbers are the library's."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import taskspace_fsmc as tf
from taskspace_fsmc.paper.scenario import PaperScenario, run_paper_steps

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
nbformat = pytest.importorskip("nbformat", reason="pip install nbformat nbclient ipykernel")
nbclient = pytest.importorskip("nbclient", reason="pip install nbformat nbclient ipykernel")
pytest.importorskip("ipykernel", reason="pip install ipykernel (the notebooks' kernel)")


def run_notebook(name: str, out_dir: Path, duration: float, report: str,
                 monkeypatch) -> dict:
    """Execute notebooks/<name>; then a cell that prints ``report`` (a dict expression)."""
    monkeypatch.setenv("TASKSPACE_FSMC_NB_DURATION", str(duration))
    monkeypatch.setenv("TASKSPACE_FSMC_NB_OUT", str(out_dir))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    assert all(c.get("outputs", []) == [] for c in nb.cells if c.cell_type == "code"), (
        f"{name} is committed with outputs; clear them")
    nb.cells.append(nbformat.v4.new_code_cell(f"import json\nprint(json.dumps({report}))"))
    nbclient.NotebookClient(nb, timeout=120, kernel_name="python3",
                            resources={"metadata": {"path": str(out_dir)}}).execute()
    text = "".join(o.get("text", "") for o in nb.cells[-1].outputs if o.output_type == "stream")
    return json.loads(text.strip().splitlines()[-1])


def test_notebook_list():
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == [
        "reproduce_paper.ipynb", "tuning_samba.ipynb", "ur5_position_task.ipynb"]


def test_reproduce_paper_notebook_matches_reproduce(tmp_path, monkeypatch):
    duration = 1.5  # the settling window is 1 s
    got = run_notebook("reproduce_paper.ipynb", tmp_path, duration,
                       '{"mrse_m": mrse_m, "q0": q0.tolist(), "animation": str(animation)}',
                       monkeypatch)
    scenario = PaperScenario(duration_s=duration)
    outcomes, _ = run_paper_steps(scenario, log=lambda *_: None)
    np.testing.assert_allclose(got["q0"], scenario.initial_state()[0], rtol=0, atol=1e-12)
    for key in ("smc", "fsmc", "ofsmc"):
        assert got["mrse_m"][key] == pytest.approx(outcomes[key].metrics.mrse_m, rel=1e-9)
    assert Path(got["animation"]).stat().st_size > 5e5


def test_ur5_notebook_matches_a_direct_run(tmp_path, monkeypatch):
    duration = 0.4
    got = run_notebook("ur5_position_task.ipynb", tmp_path, duration,
                       '{"mrse_m": mrse_m, "q0": q0.tolist(), "gains": gains.to_dict(), '
                       '"reference": reference.describe(), "animation": str(animation)}',
                       monkeypatch)
    robot = tf.load_robot("ur5")
    plant = robot.task_model()
    model = robot.model.copy()
    for i in range(1, model.njoints):
        inertia = model.inertias[i]
        model.inertias[i] = pin.Inertia(1.1 * inertia.mass, inertia.lever,
                                        1.1 * inertia.inertia)
    ref = got["reference"]
    reference = tf.Circle(center=ref["center_m"], radius=ref["radius_m"],
                          period=ref["period_s"])
    controller = tf.FuzzySlidingModeController(
        tf.TaskSpaceModel(model, robot.frame, plant.axes), tf.FSMCGains(**got["gains"]))
    result = tf.simulate(plant, controller, reference, q0=np.array(got["q0"]),
                         settings=tf.SimulationSettings(duration_s=duration))
    expected = tf.compute_metrics(result, settling_window=min(1.0, duration / 2)).mrse_m
    assert got["mrse_m"] == pytest.approx(expected, rel=1e-9)
    assert got["mrse_m"] < 0.01  # tracks within a centimetre from the first instant
    size = Path(got["animation"]).stat().st_size
    assert 1e6 < size < 6e6


def test_tuning_notebook_matches_a_direct_run(tmp_path, monkeypatch):
    from taskspace_fsmc.paper import arm as paper
    from taskspace_fsmc.paper.scenario import paper_rollout_spec
    from taskspace_fsmc.tuning import FSMCParameterization, TuningObjective, stability_bounds, tune

    monkeypatch.setenv("TASKSPACE_FSMC_NB_BUDGET", "10")
    got = run_notebook("tuning_samba.ipynb", tmp_path, 0.3,
                       '{"tuned_mrse": tuned_mrse, "mrse": mrse}', monkeypatch)
    objective = TuningObjective(paper_rollout_spec(PaperScenario(), "challenging", 0.3),
                                FSMCParameterization(2))
    start = tf.FSMCGains(**paper.TABLE_II)
    result = tune(objective, stability_bounds(objective, start), budget=10, population=10,
                  seed=0, start=start)
    assert got["tuned_mrse"] == pytest.approx(result.evaluation.mrse_m, rel=1e-12)
    assert got["tuned_mrse"] <= got["mrse"]["Table II"]
