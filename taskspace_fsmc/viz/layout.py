"""Margins of a grid of axes from the figure's own structure, without drawing it first.

``Figure.tight_layout`` finds the margins by drawing every tick label and measuring it, and
the PNG is then drawn a second time: half of a run figure's cost. Here the margins come from
what each axes will show (its labels, titles, and the tick labels its locator and formatter
give in its view limits) with the text widths estimated from DejaVu Sans' advance widths
(matplotlib's default font), rounded up, so the figure is drawn once. Tick labels use the
text as it will be drawn; nothing is measured on a renderer.

:class:`PowerOfTen` labels log axes "10⁻³" with Unicode superscripts: the same text as
matplotlib's default, without its mathtext parser (a tenth of a second per figure).

Ticks cost most of what is left: :class:`InView` keeps a locator's ticks to those drawn, and
:func:`unlabelled_ticks` draws the ticks that show no label (marks and grid lines only) with
one :class:`TickMarks` artist instead of a Tick per location.
"""

from __future__ import annotations

import math

import matplotlib
import numpy as np
from matplotlib.artist import Artist
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.lines import Line2D
from matplotlib.ticker import Formatter, Locator, LogLocator, NullLocator

#: DejaVu Sans advance widths in em, rounded up; other characters by their class below
_ADVANCE = {**dict.fromkeys("0123456789", 0.66), ".": 0.33, ",": 0.33, " ": 0.33,
            "-": 0.38, "−": 0.85, "×": 0.85, "±": 0.85, "|": 0.35, "(": 0.40, ")": 0.40,
            **dict.fromkeys("⁰¹²³⁴⁵⁶⁷⁸⁹⁻", 0.42), **dict.fromkeys("mwMW", 1.0)}
_LOWER, _UPPER, _OTHER = 0.64, 0.78, 0.72
_SLACK_PT = 2.0  # per text: the drawn box rounds out to whole pixels
_LINE = 1.2  # matplotlib's line spacing
_PAD_PT = 4.0  # around the figure and between panels, as tight_layout's default (1.08 em)
_SUPERSCRIPT = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


def text_width_pt(text: str, size: float) -> float:
    """Width (points) of ``text`` at ``size`` points: its widest line."""
    def advance(ch: str) -> float:
        if ch in _ADVANCE:
            return _ADVANCE[ch]
        return _LOWER if ch.islower() else _UPPER if ch.isupper() else _OTHER

    widest = max(sum(advance(ch) for ch in line) for line in text.split("\n"))
    return widest * size + _SLACK_PT


def text_height_pt(text: str, size: float) -> float:
    """Height (points) of ``text`` at ``size`` points: its lines at matplotlib's spacing."""
    return (text.count("\n") + 1) * size * _LINE if text else 0.0


class PowerOfTen(Formatter):
    """Log-axis tick labels: "10⁻³" at decades, "2×10⁻³" elsewhere; with ``minor``, labels
    only when the axis spans under two decades (else the decades say enough)."""

    def __init__(self, minor: bool = False):
        self.minor = minor

    def __call__(self, x: float, pos: int | None = None) -> str:
        if not x > 0 or not math.isfinite(x):
            return ""
        if self.minor and self.axis is not None:
            low, high = sorted(self.axis.get_view_interval())
            if low > 0 and high / low >= 100.0:
                return ""
        exponent = math.floor(math.log10(x) + 1e-9)
        mantissa = x / 10.0 ** exponent
        power = f"10{str(exponent).translate(_SUPERSCRIPT)}"
        return power if abs(mantissa - 1.0) < 1e-6 else f"{mantissa:.2g}×{power}"


class InView(Locator):
    """``base``'s ticks inside the view limits only. Matplotlib makes a Tick (three lines,
    two texts) for every location a locator returns, and MaxNLocator and LogLocator return
    one or more past each end that are never drawn (on panda, 150 of a run's 700 Ticks)."""

    def __init__(self, base: Locator):
        self.base = base

    def set_axis(self, axis) -> None:
        super().set_axis(axis)
        self.base.set_axis(axis)

    def __call__(self):
        locs = np.asarray(self.base(), dtype=float)
        if self.axis is None or locs.size == 0:
            return locs
        return locs[_in_view(self.axis, locs)]

    def tick_values(self, vmin, vmax):
        return self.base.tick_values(vmin, vmax)

    def nonsingular(self, v0, v1):
        return self.base.nonsingular(v0, v1)

    def view_limits(self, vmin, vmax):
        return self.base.view_limits(vmin, vmax)


class TickMarks(Artist):
    """The tick marks and grid lines of an axis that shows no tick labels (``which``: its
    major or minor ticks), drawn as one line each through all its ticks, where the axis'
    locator puts them at draw time.

    Matplotlib makes, updates and draws a Tick (three lines, two texts) per location: in a
    column of panels sharing x, the unlabelled x ticks of the upper panels were 5 to 7 % of
    the figure's instructions. These two lines copy the style, transforms and clipping of
    the axis' own tick lines, and draw the same pixels.
    """

    def __init__(self, axis, which: str = "major"):
        super().__init__()
        self._axis, self._which = axis, which
        tick = (axis.majorTicks if which == "major" else axis.minorTicks)[0]  # its style
        self._grid, self._mark = Line2D([], []), Line2D([], [])
        self._grid.update_from(tick.gridline)
        self._mark.update_from(tick.tick1line)
        self._mark.set_visible(tick.tick1line.get_visible())
        self._grid.set_visible(tick.gridline.get_visible())
        self.set_zorder(axis.get_zorder())
        axis.axes.add_artist(self)
        self._grid.set_figure(axis.axes.figure)
        self._mark.set_figure(axis.axes.figure)
        # from here matplotlib makes no Tick for these ticks
        axis.set_tick_params(which=which, tick1On=False, tick2On=False, label1On=False,
                             label2On=False, gridOn=False)

    def draw(self, renderer) -> None:
        if not self.get_visible():
            return
        axis = self._axis
        locs = _ticklocs_in_view(axis, self._which)
        across = np.tile([0.0, 1.0, np.nan], len(locs))  # one segment per tick
        along = np.repeat(locs, 3)
        if axis.axis_name == "x":
            self._grid.set_data(along, across)
            self._mark.set_data(locs, np.zeros(len(locs)))
        else:
            self._grid.set_data(across, along)
            self._mark.set_data(np.zeros(len(locs)), locs)
        self._grid.draw(renderer)
        self._mark.draw(renderer)
        self.stale = False


def _ticklocs_in_view(axis, which: str) -> np.ndarray:
    """The ``which`` ("major" or "minor") tick locations of ``axis`` that are drawn."""
    locs = np.asarray(axis.get_majorticklocs() if which == "major"
                      else axis.get_minorticklocs(), dtype=float)
    return locs[_in_view(axis, locs)]


def _in_view(axis, locs: np.ndarray) -> np.ndarray:
    """Which of ``locs`` matplotlib draws: inside the view limits, compared in the scale's
    coordinates (log10 on a log axis), a little wider than its 1e-10 of the span."""
    transform = axis.get_transform()
    low, high = sorted(transform.transform(np.asarray(axis.get_view_interval(), dtype=float)))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = transform.transform(locs)
    slack = 1e-9 * (high - low)
    return (t >= low - slack) & (t <= high + slack)


def unlabelled_ticks(fig: Figure) -> None:
    """Draw with :class:`TickMarks` the major ticks of every axis of ``fig`` whose tick
    labels are hidden (the upper panels of a shared x column), and the minor ticks whose
    labels are all empty in the current view (a log axis over two decades or more; the view
    of these figures is final when they are built)."""
    for ax in fig.axes:
        for axis, (label1, label2, tick1, tick2) in (
                (ax.xaxis, ("labelbottom", "labeltop", "bottom", "top")),
                (ax.yaxis, ("labelleft", "labelright", "left", "right"))):
            for which in ("major", "minor"):
                params = axis.get_tick_params(which=which)  # missing: assume shown
                if params.get(tick2, True) or not (params.get(tick1, True)
                                                   or params.get("gridOn", False)):
                    continue
                hidden = not params.get(label1, True) and not params.get(label2, True)
                if which == "minor" and not hidden:
                    locs = _ticklocs_in_view(axis, "minor")
                    formatter = axis.get_minor_formatter()
                    formatter.set_locs(locs)  # type: ignore[arg-type]  # stub says list; arrays work
                    hidden = len(locs) > 0 and not any(formatter(v, k)
                                                       for k, v in enumerate(locs))
                if hidden:
                    TickMarks(axis, which)


def log_ticks(axis, minor: bool = True) -> None:
    """Decades as major ticks, 2 and 5 as minor ones (labelled on a short axis), in
    :class:`PowerOfTen`; the default eight minor ticks a decade cost more than they say.
    ``minor`` False: none (an axis shared by many panels, whose values are annotated)."""
    axis.set_major_locator(InView(LogLocator(base=10.0, numticks=7)))
    axis.set_major_formatter(PowerOfTen())
    low, high = sorted(axis.get_view_interval())
    if not minor or (low > 0 and high / low > 1e6):  # many decades: a solid comb
        axis.set_minor_locator(NullLocator())
    else:
        axis.set_minor_locator(InView(LogLocator(base=10.0, subs=(2.0, 5.0), numticks=12)))
    axis.set_minor_formatter(PowerOfTen(minor=True))


def _tick_labels(axis) -> list[str]:
    """The tick labels ``axis`` will draw in its view limits (major and minor)."""
    low, high = sorted(axis.get_view_interval())
    labels: list[str] = []
    for ticker in (axis.major, axis.minor):
        locs = [v for v in ticker.locator() if low - 1e-12 * abs(low) <= v <= high +
                1e-12 * abs(high)]
        if locs:
            ticker.formatter.set_locs(locs)
            labels += [ticker.formatter(v, k) for k, v in enumerate(locs)]
    return [text for text in labels if text]


def _ticks_extent_pt(axis, label_side: str, across: bool) -> tuple[float, float]:
    """Room (points) the tick labels of ``axis`` take off its axes: their width beside a y
    axis (``across`` False) or their height under an x axis, with the tick and its pad; and
    how far past the axes' end the end labels (centred on their tick) can reach."""
    if not axis.get_tick_params().get(label_side, True):
        return 0.0, 0.0
    labels = _tick_labels(axis)
    if not labels:
        return 0.0, 0.0
    rc = matplotlib.rcParams
    if axis.axis_name == "x":
        size_rc, tick = rc["xtick.labelsize"], rc["xtick.major.size"] + rc["xtick.major.pad"]
    else:
        size_rc, tick = rc["ytick.labelsize"], rc["ytick.major.size"] + rc["ytick.major.pad"]
    size = FontProperties(size=size_rc).get_size_in_points()
    tick = float(tick)
    widest = max(text_width_pt(text, size) for text in labels)
    if across:
        return tick + size * _LINE, widest / 2
    return tick + widest, size * _LINE / 2


def _titles_pt(ax) -> float:
    """Room (points) above ``ax`` for its titles (centre, left, right)."""
    room = 0.0
    for title in (ax.title, getattr(ax, "_left_title", None), getattr(ax, "_right_title",
                                                                        None)):
        if title is not None and title.get_text():
            room = max(room, text_height_pt(title.get_text(), title.get_fontsize())
                       + float(matplotlib.rcParams["axes.titlepad"]))
    return room


def _extents_pt(ax) -> tuple[float, float, float, float]:
    """(left, right, bottom, top) room in points that ``ax``'s labels and titles take."""
    ylabel, xlabel = ax.yaxis.label, ax.xaxis.label
    left, over_top = _ticks_extent_pt(ax.yaxis, "labelleft", across=False)
    if ylabel.get_text():
        left += text_height_pt(ylabel.get_text(), ylabel.get_fontsize()) + ax.yaxis.labelpad
    bottom, over_right = _ticks_extent_pt(ax.xaxis, "labelbottom", across=True)
    if xlabel.get_text():
        bottom += text_height_pt(xlabel.get_text(), xlabel.get_fontsize()) + ax.xaxis.labelpad
    return left, over_right, bottom, max(_titles_pt(ax), over_top)


def room_below_pt(ax) -> float:
    """Room (points) under ``ax`` that its x tick labels and x label take."""
    return _extents_pt(ax)[2]


def legend_height_pt(rows: int, size: float) -> float:
    """Height (points) of a frameless legend of ``rows`` rows of ``size``-point text, with
    matplotlib's default spacing (0.5 em between rows, 0.4 em border)."""
    return rows * size * (_LINE + 0.5) + 0.8 * size if rows else 0.0


def fit_margins(fig: Figure, below_pt: float = 0.0, right_in: float = 0.0,
                right_fraction: float = 0.0) -> None:
    """Set ``fig``'s subplot margins and gaps so that every grid axes' labels, tick labels
    and titles, and the suptitle, fit: tight_layout's result without drawing.

    ``below_pt``: extra room under the bottom row (a legend there); ``right_in`` and
    ``right_fraction``: room right of the last column, in inches plus a fraction of its width
    (a legend or inset outside the axes).
    """
    specs = [(ax, spec) for ax in fig.axes if ax.get_visible()
             and (spec := ax.get_subplotspec()) is not None]
    if not specs:
        return
    nrows, ncols = specs[0][1].get_gridspec().get_geometry()
    left_col, right_col = np.zeros(ncols), np.zeros(ncols)
    bottom_row, top_row = np.zeros(nrows), np.zeros(nrows)
    for ax, spec in specs:
        left, right, bottom, top = _extents_pt(ax)
        c, r = spec.colspan.start, spec.rowspan.start
        left_col[c] = max(left_col[c], left)
        right_col[spec.colspan.stop - 1] = max(right_col[spec.colspan.stop - 1], right)
        bottom_row[spec.rowspan.stop - 1] = max(bottom_row[spec.rowspan.stop - 1], bottom)
        top_row[r] = max(top_row[r], top)
    width_pt, height_pt = fig.get_size_inches() * 72.0
    head = 0.0
    title = getattr(fig, "_suptitle", None)  # the suptitle's Text (get_suptitle: its text)
    if title is not None and title.get_text():
        title.set_y(1.0 - _PAD_PT / height_pt)  # at the page's top (not 2 % under it)
        title.set_verticalalignment("top")
        head = text_height_pt(title.get_text(), title.get_fontsize()) + _PAD_PT
    left = left_col[0] + _PAD_PT
    top = head + top_row[0] + _PAD_PT
    bottom = bottom_row[-1] + below_pt + _PAD_PT
    gap_w = float(max(right_col[:-1] + left_col[1:], default=0.0)) + 2 * _PAD_PT
    gap_h = float(max(bottom_row[:-1] + top_row[1:], default=0.0)) + 2 * _PAD_PT
    # the columns' width w: left + ncols w + (ncols - 1) gap + right_fraction w + right = W
    right = right_in * 72.0 + _PAD_PT + (right_col[-1] if right_fraction == 0 else 0.0)
    column = (width_pt - left - right - (ncols - 1) * gap_w) / (ncols + right_fraction)
    row = (height_pt - top - bottom - (nrows - 1) * gap_h) / nrows
    if column <= 0 or row <= 0:  # labels larger than the page: leave matplotlib's margins
        return
    fig.subplots_adjust(left=left / width_pt,
                        right=(left + ncols * column + (ncols - 1) * gap_w) / width_pt,
                        bottom=bottom / height_pt, top=1.0 - top / height_pt,
                        wspace=gap_w / column, hspace=gap_h / row)
