"""The figures read as a control engineer expects: units, axis and joint names, limits.

Checked through matplotlib's objects (labels, lines, texts, scales, tick formatters) before
saving, not through pixels; then each PNG is read back for its size.
"""

from __future__ import annotations

import re
from dataclasses import replace

import matplotlib.image
import numpy as np
import pytest
from figure_checks import assert_on_page
from matplotlib.backends.backend_agg import FigureCanvasAgg

import taskspace_fsmc as tf
from taskspace_fsmc.experiment import ExperimentSpec, run_experiment
from taskspace_fsmc.viz import figures as F

UNIT = re.compile(r"\((mm|mrad|m|rad|N m|N|mm/s|mrad/s|mm/s²|mrad/s²|N s/m|N m s/rad|"
                  r"mm; mrad|s)\)")


@pytest.fixture(scope="module")
def ur5():
    """simulate's default experiment on UR5, short."""
    return run_experiment(ExperimentSpec(robot="ur5", duration_s=1.5))


@pytest.fixture(scope="module")
def two_link_smc():
    """The paper's arm under SMC: the chattering case."""
    return run_experiment(ExperimentSpec(robot="two_link", controller="smc", duration_s=1.5))


def _drawn(fig):
    FigureCanvasAgg(fig)  # this figure's own canvas: no backend is chosen or changed
    fig.canvas.draw()
    return [ax for ax in fig.axes if ax.get_visible() and ax.get_lines()]


def _check_labels_and_ticks(fig, key):
    axes = _drawn(fig)
    assert axes, key
    for ax in axes:
        if ax.get_xticks().size == 0 and ax.get_yticks().size == 0:
            continue  # an inset without ticks
        ylabel, xlabel = ax.get_ylabel(), ax.get_xlabel()
        assert UNIT.search(ylabel), f"{key}: y label {ylabel!r} has no unit"
        if xlabel:
            assert UNIT.search(xlabel) or "(Hz)" in xlabel, f"{key}: x label {xlabel!r}"
        for axis in (ax.xaxis, ax.yaxis):
            if axis.get_scale() == "linear":
                # no "1e-5" multiplier and no offset above the axis
                assert axis.get_offset_text().get_text() == "", (key, ylabel)
        # every panel's bottom row (shared x) or the axes itself names time or its quantity
    return axes


def test_every_run_figure_names_axes_and_units(ur5, tmp_path):
    figures = F.run_figures(ur5.result, "ur5", ur5.spec.settling_window_s, ur5.plant)
    assert set(figures) == {"trajectory", "errors", "error_norm", "torques", "joints",
                            "torque_spectrum", "disturbance", "phase", "sliding", "stability"}
    assert set(figures) <= set(F.CAPTIONS)
    for key, fig in figures.items():
        _check_labels_and_ticks(fig, key)
        assert_on_page(fig)  # laid out without drawing (fit_margins), nothing falls off
    # errors: mm, world axis names, and the zoom column has its own y label
    err = figures["errors"].axes
    assert [ax.get_ylabel() for ax in err[::2]] == [f"e world {a}\n(mm)" for a in "xyz"]
    assert all(ax.get_ylabel() == "(mm)" for ax in err[1::2])
    np.testing.assert_allclose(err[0].get_lines()[0].get_ydata(), ur5.result.e[:, 0] * 1e3)
    # torques and joints: the URDF's joint names
    names = ur5.plant.joint_names
    assert [ax.get_ylabel() for ax in figures["torques"].axes] == [
        f"τ {n}\n(N m)" for n in names]
    assert [ax.get_ylabel() for ax in figures["joints"].axes] == [
        f"q {n}\n(rad)" for n in names]
    # UR5's limits (150 / 28 N m, ±2π rad) are far from this run's values: written, not drawn
    limit_titles = [ax.get_title(loc="right") for ax in figures["torques"].axes]
    assert limit_titles[0] == "effort limit ±150 N m (off scale)"
    assert limit_titles[-1] == "effort limit ±28 N m (off scale)"
    assert all("position limit" in ax.get_title(loc="right") for ax in figures["joints"].axes)
    # the error norm on a log scale, in mm, against time
    norm_ax = figures["error_norm"].axes[0]
    assert norm_ax.get_yscale() == "log" and norm_ax.get_ylabel() == "|e| (mm)"
    np.testing.assert_allclose(norm_ax.get_lines()[0].get_ydata(),
                               np.maximum(np.linalg.norm(ur5.result.e, axis=1) * 1e3, 1e-6))
    # phase portrait: s (mm/s) against ds/dt (mm/s²) per axis
    phase = [ax for ax in figures["phase"].axes if ax.get_visible()]
    assert [ax.get_xlabel() for ax in phase] == [f"s world {a} (mm/s)" for a in "xyz"]
    assert all(ax.get_ylabel() == "ds/dt (mm/s²)" for ax in phase)
    # spectrum: frequency in Hz, log amplitude
    spec = figures["torque_spectrum"].axes
    assert spec[-1].get_xlabel().startswith("frequency (Hz)")
    assert all(ax.get_yscale() == "log" for ax in spec)
    # stability: both conditions, K and A as lines with their values in the legend
    stab = figures["stability"].axes
    assert "(32)" in stab[0].get_title() and "(33)" in stab[1].get_title()
    legend_texts = [t.get_text() for ax in stab if ax.get_legend() for t in
                    ax.get_legend().get_texts()]
    assert any(t.startswith("K ur5 = ") for t in legend_texts)
    assert any(t.startswith("A ur5 = ") for t in legend_texts)
    # the trajectory names its world axes in metres and has the magnifying inset
    traj = figures["trajectory"].axes
    assert traj[0].get_xlabel() == "world y (m)" and traj[0].get_ylabel() == "world z (m)"
    (inset,) = traj[0].child_axes
    assert "error" in inset.get_title() and len(inset.get_lines()) == 4
    # written: every PNG at a readable size, and figures.md with every caption
    paths = F.write_run_figures(ur5.result, "ur5", tmp_path, ur5.spec.settling_window_s,
                                model=ur5.plant)
    for key, path in paths.items():
        h, w = matplotlib.image.imread(path).shape[:2]
        assert 450 <= w <= 1600 and 300 <= h <= 1800, (key, w, h)
    text = (tmp_path / "figures.md").read_text()
    assert all(F.CAPTIONS[key] in text for key in paths)


def test_limits_are_drawn_when_the_run_comes_near_them(two_link_smc):
    result, model = two_link_smc.result, two_link_smc.plant
    limit = float(model.model.effortLimit[0])  # 2000 N m in the paper arm's URDF
    # the plot draws the torque that reached the joints (tau), not the command u
    near = replace(result, tau=result.tau / np.abs(result.tau).max() * 0.8 * limit)
    fig = F.torque_figure(near, "near the limit", model)
    _drawn(fig)
    peak = max(np.abs(line.get_ydata()).max() for ax in fig.axes for line in ax.get_lines()
               if line.get_linestyle() != "--")
    assert peak == pytest.approx(0.8 * limit)
    for ax in fig.axes:
        dashed = [line for line in ax.get_lines() if line.get_linestyle() == "--"]
        assert sorted(line.get_ydata()[0] for line in dashed) == [-limit, limit]
        assert ax.get_title(loc="right") == ""
    assert fig.legends and fig.legends[0].get_texts()[0].get_text() == "effort limit"
    joints = F.joint_figure(result, "joints", model)
    assert all("position limit ±6.2832 rad (off scale)" == ax.get_title(loc="right")
               for ax in joints.axes)


def test_spectrum_marks_the_chattering_peak(two_link_smc):
    fig = F.torque_spectrum_figure(two_link_smc.result, "SMC", 0.5, two_link_smc.plant)
    assert_on_page(fig)  # the note of a peak near the Nyquist frequency too
    for ax in fig.axes:
        (marker,) = [line for line in ax.get_lines() if line.get_marker() == "v"]
        assert marker.get_xdata()[0] > 10.0  # Hz: the switching, not the 0.25 Hz circle
        assert any("Hz" in t.get_text() for t in ax.texts)


def test_the_paper_figures_have_captions_and_readable_sizes(tmp_path):
    from taskspace_fsmc.paper.figures import PAPER_CAPTIONS, paper_figures
    from taskspace_fsmc.paper.scenario import PaperScenario, run_paper_steps

    outcomes, _ = run_paper_steps(PaperScenario(duration_s=1.3), log=lambda *_: None)
    files = paper_figures(outcomes, tmp_path)
    assert set(files) <= set(PAPER_CAPTIONS)
    for key, name in files.items():
        h, w = matplotlib.image.imread(tmp_path / name).shape[:2]
        assert 450 <= w <= 1600 and 300 <= h <= 1800, (key, w, h)
        assert len(PAPER_CAPTIONS[key]) > 60  # a sentence that says what to see
    for caption in PAPER_CAPTIONS.values():
        assert "X (world x)" not in caption and "Y (world z)" not in caption


def test_axis_names_are_the_same_everywhere():
    assert [F.axis_label(a) for a in ("x", "y", "z", "rx", "ry", "rz")] == [
        "world x", "world y", "world z", "rot x", "rot y", "rot z"]
    assert tf.__name__ == "taskspace_fsmc"


def test_every_gain_line_of_the_stability_figure_is_inside_its_panel():
    """Two runs on one panel: the second run's larger K and A must not be cut off by the
    first run's limits (the top of a log panel used to stay at the first run's)."""
    from types import SimpleNamespace

    t = np.linspace(0.0, 1.0, 50)
    trace = SimpleNamespace(t=t, delta_f=np.full((50, 2), 5.0),
                            dDx_dt=np.tile(np.diag([0.4, 0.6]), (50, 1, 1)))
    gains = {"low": {"K": [10.0, 20.0], "A": np.diag([5.0, 5.0])},
             "high": {"K": [400.0, 360.0], "A": np.diag([170.0, 230.0])}}
    fig = F.stability_figure({"low": trace, "high": trace}, gains, ["world x", "world z"])
    _drawn(fig)
    panels = fig.axes[:4]
    for ax in panels:
        low, high = ax.get_ylim()
        lines = [ln for ln in ax.get_lines() if str(ln.get_label()).startswith(("K ", "A "))]
        assert len(lines) == 2
        for ln in lines:
            assert low < ln.get_ydata()[0] < high, (ax.get_ylabel(), ln.get_label(), low, high)


def test_figures_drawn_in_two_processes_are_those_drawn_in_one(two_link_smc, tmp_path):
    """write_run_figures' forked half writes the very PNGs this process would."""
    result, model = two_link_smc.result, two_link_smc.plant
    one = F.write_run_figures(result, "two_link", tmp_path / "one", 0.5, model=model,
                              parallel=False)
    two = F.write_run_figures(result, "two_link", tmp_path / "two", 0.5, model=model)
    assert set(one) == set(two) and len(one) == 10
    for key in one:
        assert one[key].read_bytes() == two[key].read_bytes(), key
    assert (tmp_path / "one" / "figures.md").read_text() == \
        (tmp_path / "two" / "figures.md").read_text()


def test_spectrum_finds_a_sinusoid_at_its_frequency_and_amplitude():
    """The zero-padded FFT keeps the amplitude: 3 N m at 40 Hz reads 3 N m within the Hann
    window's scalloping loss (at most 15 %, between two bins), 40 Hz within two bins."""
    from types import SimpleNamespace

    dt = 1e-3
    t = np.arange(59_001) * dt  # 59,001 = 3 x 71 x 277 samples: padded to 59,049
    u = np.stack([3.0 * np.sin(2 * np.pi * 40.0 * t), 0.5 * np.cos(2 * np.pi * 0.25 * t)],
                 axis=1)
    run = SimpleNamespace(t=t, u=u, settings=SimpleNamespace(dt_s=dt))
    fig = F.torque_spectrum_figure(run, "sinusoids", settle=0.0)
    curve = fig.axes[0].get_lines()[0]
    f, amp = curve.get_xdata(), curve.get_ydata()
    k = int(np.argmax(amp))
    assert abs(f[k] - 40.0) <= 2 / (len(t) * dt)
    assert 0.85 * 3.0 <= amp[k] <= 3.0 * 1.001
    (marker,) = [line for line in fig.axes[0].get_lines() if line.get_marker() == "v"]
    assert marker.get_xdata()[0] == pytest.approx(40.0, abs=0.05)


def test_a_figure_the_forked_process_claimed_and_did_not_draw_is_drawn_here(two_link_smc,
                                                                              tmp_path,
                                                                              monkeypatch):
    """The child claims the heaviest figure and dies: this process draws it after all."""
    import os

    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("one core: write_run_figures draws everything in this process")
    result, model = two_link_smc.result, two_link_smc.plant
    real = F._draw_claimed

    def child_dies_after_claiming(builders, order, claims, me, out):
        if me == F._CHILD:
            with claims.get_lock():
                claims[0] = F._CHILD
            os._exit(3)
        real(builders, order, claims, me, out)

    monkeypatch.setattr(F, "_draw_claimed", child_dies_after_claiming)
    paths = F.write_run_figures(result, "two_link", tmp_path, 0.5, model=model)
    assert len(paths) == 10
    for key, path in paths.items():
        assert matplotlib.image.imread(path).shape[0] > 300, key


def test_every_figure_of_a_chattering_run_stays_on_its_page(two_link_smc):
    """SMC's switching puts the spectrum's peak at the Nyquist frequency and fills bands:
    the notes, legends and labels must still be on the page (it is not cropped)."""
    figures = F.run_figures(two_link_smc.result, "two_link", 0.5, two_link_smc.plant)
    for fig in figures.values():
        assert_on_page(fig)
