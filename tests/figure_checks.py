"""Checks on drawn figures shared by the viz tests."""

from __future__ import annotations

from matplotlib.backends.backend_agg import FigureCanvasAgg


def assert_on_page(fig):
    """Draw ``fig`` and check that what it draws (the box savefig's bbox_inches="tight"
    would crop to) is on its page; return the renderer."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    drawn = fig.get_tightbbox(canvas.get_renderer())  # inches
    width, height = fig.get_size_inches()
    slack = 1.0 / fig.dpi
    assert drawn.x0 >= -slack and drawn.y0 >= -slack, drawn
    assert drawn.x1 <= width + slack and drawn.y1 <= height + slack, (drawn, width, height)
    return canvas.get_renderer()
