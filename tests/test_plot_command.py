"""`taskspace-fsmc plot`: a saved run's figures from its folder, as simulate draws them."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from taskspace_fsmc import cli
from taskspace_fsmc.errors import SavedRunError
from taskspace_fsmc.saved_run import load_run


def _simulate(robot: str, out: Path, *extra: str) -> None:
    assert cli.main(["simulate", "--robot", robot, "--duration", "1.5", "--out", str(out),
                     *extra]) == 0


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """{robot: (a folder simulate drew the figures in, one it wrote with --no-figures)}."""
    base = tmp_path_factory.mktemp("runs")
    folders = {}
    for robot in ("two_link", "panda"):  # square and redundant (7 joints, a null space)
        drawn, bare = base / f"{robot}-drawn", base / f"{robot}-bare"
        _simulate(robot, drawn)
        _simulate(robot, bare, "--no-figures")
        folders[robot] = drawn, bare
    return folders


@pytest.mark.parametrize("robot", ["two_link", "panda"])
def test_plot_draws_the_figures_simulate_draws_byte_for_byte(runs, robot, tmp_path, capsys):
    drawn, bare = runs[robot]
    assert not list(bare.glob("*.png"))
    assert cli.main(["plot", str(bare)]) == 0  # into the run's own folder
    assert cli.main(["plot", str(drawn), "--out", str(tmp_path / "again")]) == 0
    assert "wrote 10 figures" in capsys.readouterr().out
    pngs = sorted(p.name for p in drawn.glob("*.png"))
    assert len(pngs) == 10 and "stability.png" in pngs and "torques.png" in pngs
    for folder in (bare, tmp_path / "again"):
        assert sorted(p.name for p in folder.glob("*.png")) == pngs
        for name in [*pngs, "figures.md"]:
            assert (folder / name).read_bytes() == (drawn / name).read_bytes(), (folder, name)


def test_load_run_gives_back_the_recorded_run(runs):
    _, bare = runs["panda"]
    run = load_run(bare)
    series = np.load(bare / "timeseries.npz")
    metrics = json.loads((bare / "metrics.json").read_text())
    assert run.robot == "panda" and run.result.controller == metrics["controller"]
    np.testing.assert_array_equal(run.result.u, series["u"])
    np.testing.assert_array_equal(run.result.q, series["q"])
    assert run.result.settings.dt_s == pytest.approx(1e-3, rel=1e-12)
    assert run.result.settings.n_steps == len(series["t"]) - 1
    limits = run.result.joint_limits
    assert limits.names == tuple(series["joint_names"]) and limits.nv == 7
    assert limits.has_position_limit.all() and np.isfinite(limits.effort).all()
    trace = run.stability_trace
    assert trace is not None and trace.delta_f.shape == (len(trace.t), 3)
    assert trace.dDx_dt.shape == (len(trace.t), 3, 3)
    np.testing.assert_array_equal(trace.t, run.result.t[::10])


def _copy(folder: Path, to: Path) -> Path:
    """A new folder with the run's two files only (no figures a test drew before)."""
    to.mkdir()
    for name in ("metrics.json", "timeseries.npz"):
        shutil.copy(folder / name, to / name)
    return to


def _rewrite_npz(path: Path, drop=(), **replace) -> None:
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files if k not in drop}
    arrays.update(replace)
    np.savez(path, **arrays)


def test_a_file_without_the_stability_trace_draws_the_other_figures(runs, tmp_path, capsys):
    run = _copy(runs["two_link"][1], tmp_path / "old")
    _rewrite_npz(run / "timeseries.npz",
                 drop=("stability_t", "stability_delta_f", "stability_dDx_dt"))
    assert cli.main(["plot", str(run)]) == 0
    out, err = capsys.readouterr()
    assert "holds no stability trace" in err and "wrote 9 figures" in out
    assert not (run / "stability.png").exists() and (run / "errors.png").is_file()


def test_plot_refuses_what_is_not_a_run_and_names_the_fault(runs, tmp_path, capsys):
    source = runs["two_link"][1]
    assert cli.main(["plot", str(tmp_path / "nowhere")]) == cli.EXIT_USER_ERROR
    assert "is not a folder" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert cli.main(["plot", str(tmp_path / "empty")]) == cli.EXIT_USER_ERROR
    assert "holds no metrics.json" in capsys.readouterr().err

    cases = {
        "truncated": lambda f: (f / "timeseries.npz").write_bytes(
            (f / "timeseries.npz").read_bytes()[:1000]),
        "no-u": lambda f: _rewrite_npz(f / "timeseries.npz", drop=("u",)),
        "short-u": lambda f: _rewrite_npz(f / "timeseries.npz",
                                          u=np.load(f / "timeseries.npz")["u"][:-3]),
        "time-back": lambda f: _rewrite_npz(f / "timeseries.npz",
                                            t=np.load(f / "timeseries.npz")["t"][::-1]),
        "no-gains": lambda f: (f / "metrics.json").write_text(json.dumps(
            {k: v for k, v in json.loads((f / "metrics.json").read_text()).items()
             if k != "gains"})),
        "metrics-list": lambda f: (f / "metrics.json").write_text("[1, 2]"),
    }
    expected = {"truncated": "cannot be read as an .npz", "no-u": "lacks u",
                "short-u": "u must have one row per time of t",
                "time-back": "at least two increasing times", "no-gains": "lacks gains",
                "metrics-list": "is not a JSON object"}
    for name, spoil in cases.items():
        folder = _copy(source, tmp_path / name)
        spoil(folder)
        with pytest.raises(SavedRunError, match=expected[name]):
            load_run(folder)
        assert cli.main(["plot", str(folder)]) == cli.EXIT_USER_ERROR
        err = capsys.readouterr().err
        assert "SavedRunError" in err and expected[name] in err, (name, err)
        assert not list(folder.glob("*.png")), name

