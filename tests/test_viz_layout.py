"""fit_margins lays a figure out without drawing it: every text must still land on the page
and off its neighbours; PowerOfTen writes the decades as matplotlib's default does."""

from __future__ import annotations

import numpy as np
import pytest
from figure_checks import assert_on_page
from matplotlib.backends.backend_agg import FigureCanvasAgg

from taskspace_fsmc.viz import figures as F
from taskspace_fsmc.viz.layout import PowerOfTen, fit_margins, log_ticks, text_width_pt


def test_power_of_ten_labels():
    major = PowerOfTen()
    assert [major(v) for v in (1e-3, 1.0, 100.0, 1e12)] == ["10⁻³", "10⁰", "10²", "10¹²"]
    assert major(2e-5) == "2×10⁻⁵" and major(5e3) == "5×10³"
    assert major(0.0) == "" and major(-1.0) == "" and major(float("nan")) == ""


@pytest.mark.parametrize("rows, cols", [(1, 1), (3, 2), (7, 1), (6, 2)])
def test_every_label_fits_on_the_page_and_panels_do_not_overlap(rows, cols):
    rng = np.random.default_rng(rows * 10 + cols)
    t = np.linspace(0.0, 60.0, 500)
    with F.styled():
        fig, axes = F.new_figure(rows, cols, sharex="col", squeeze=False,
                                 figsize=(9.0 if cols == 2 else 7.0, 1.9 * rows + 0.9))
        for k, ax in enumerate(axes.flat):
            ax.plot(t, (-1) ** k * 10.0 ** (k - 4) * (1 + rng.standard_normal(500)))
            ax.set_ylabel(f"e world {k}\n(mm)")
            F.plain_ticks(ax, 4)
        axes[0, -1].set_title("after the settling window, t >= 1 s", fontsize=9, y=1.0)
        for c in range(cols):
            axes[-1, c].set_xlabel("time (s)")
        fig.suptitle("a title")
        fit_margins(fig)
    renderer = assert_on_page(fig)
    # each panel with its tick labels and y label stays clear of every other panel's frame
    for a in axes.flat:
        outer = a.get_tightbbox(renderer)
        for b in axes.flat:
            if b is not a:
                assert not outer.overlaps(b.bbox.shrunk(0.98, 0.98)), (a.get_ylabel(),
                                                                        b.get_ylabel())


def test_log_axes_get_decades_and_few_minor_ticks():
    with F.styled():
        fig, ax = F.new_figure()
        ax.semilogy([0.0, 1.0], [1e-6, 1e2])
        log_ticks(ax.yaxis)
        fit_margins(fig)
    FigureCanvasAgg(fig).draw()
    labels = [t.get_text() for t in ax.get_yticklabels() if t.get_text()]
    assert "10⁻⁴" in labels and "10⁰" in labels
    # eight decades: no minor ticks at all, else at most 2 per decade
    assert len(ax.yaxis.get_minorticklocs()) == 0
    ax.set_ylim(1e-2, 0.5)
    log_ticks(ax.yaxis)
    minor = [v for v in ax.yaxis.get_minorticklocs() if 1e-2 <= v <= 0.5]
    assert minor == pytest.approx([2e-2, 5e-2, 2e-1, 5e-1])
    # under two decades the minor ticks are labelled too: the decades alone would be 2 labels
    formatter = ax.yaxis.get_minor_formatter()
    assert [formatter(v) for v in minor] == ["2×10⁻²", "5×10⁻²", "2×10⁻¹", "5×10⁻¹"]
    ax.set_ylim(1e-3, 1.0)  # three decades: their labels suffice
    assert formatter(2e-2) == ""


def test_text_width_estimate_is_not_smaller_than_the_drawn_text():
    """The estimate may only err wide: a narrow one would let labels overlap."""
    with F.styled():
        fig, ax = F.new_figure()
        texts = ["−0.00825", "10⁻¹²", "2×10⁻³", "0.000", "1.28", "e world x", "(N m s/rad)",
                 "|τ panda_joint7|", "after the settling window, t >= 1 s", "MW"]
        artists = [ax.text(0.1, 0.1 * k, s, fontsize=10) for k, s in enumerate(texts)]
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    for s, artist in zip(texts, artists, strict=True):
        drawn_pt = artist.get_window_extent(canvas.get_renderer()).width * 72.0 / fig.dpi
        assert drawn_pt <= text_width_pt(s, 10.0) <= 1.4 * drawn_pt + 2, s
