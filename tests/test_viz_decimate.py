"""The min/max envelope per pixel column keeps what the eye sees of a long series."""

from __future__ import annotations

import numpy as np
import pytest

from taskspace_fsmc.errors import InvalidParameterError, ShapeError
from taskspace_fsmc.viz import figures as F
from taskspace_fsmc.viz.decimate import envelope_indices, pixel_columns


def _column_ranges(u, y, edges):
    """(min, max) of y in each [edges[i], edges[i + 1]) that holds samples (last one closed)."""
    out = {}
    for i in range(len(edges) - 1):
        inside = (u >= edges[i]) & ((u < edges[i + 1]) if i < len(edges) - 2 else True)
        if inside.any():
            out[i] = (y[inside].min(), y[inside].max())
    return out


def _chattering(n, rng):
    """A slow wave, a +-1 switching band on part of it, a few spikes: what must stay seen."""
    x = np.sort(rng.uniform(0.0, 60.0, n))
    y = np.sin(0.5 * x) + np.where(x > 30, np.sign(np.sin(900.0 * x)), 0.0)
    y[rng.integers(0, n, 5)] += rng.normal(0, 20, 5)
    return x, y


@pytest.mark.parametrize("seed, n, columns", [(0, 60_001, 770), (1, 5_000, 300),
                                              (2, 2_001, 990), (3, 10_000, 1)])
def test_every_column_keeps_its_min_and_max(seed, n, columns):
    rng = np.random.default_rng(seed)
    x, y = _chattering(n, rng)
    idx = envelope_indices(x, y, columns)
    assert np.all(np.diff(idx) > 0) and idx[0] == 0 and idx[-1] == n - 1
    assert len(idx) <= 2 * columns + 2
    edges = np.linspace(x[0], x[-1], columns + 1)
    full, kept = _column_ranges(x, y, edges), _column_ranges(x[idx], y[idx], edges)
    assert kept == full


def test_log_axis_columns_are_equal_in_log_x():
    rng = np.random.default_rng(4)
    f = np.linspace(1 / 60, 500.0, 30_000)
    amp = np.exp(-f / 50) * (1 + rng.uniform(0, 1, f.size))
    idx = envelope_indices(f, amp, 400, log=True)
    assert len(idx) < f.size / 10
    edges = np.linspace(np.log10(f[0]), np.log10(f[-1]), 401)
    u = np.log10(f)
    assert _column_ranges(u[idx], amp[idx], edges) == _column_ranges(u, amp, edges)
    with pytest.raises(InvalidParameterError, match="x > 0"):
        envelope_indices(np.linspace(0.0, 1.0, 2000), np.ones(2000), 10, log=True)


def test_short_series_are_drawn_whole_and_bad_input_is_named():
    x = np.linspace(0, 1, 200)
    np.testing.assert_array_equal(envelope_indices(x, np.sin(x), 100), np.arange(200))
    with pytest.raises(ShapeError, match="1-D of one length"):
        envelope_indices(x, np.ones(199), 10)
    with pytest.raises(InvalidParameterError, match="columns must be >= 1"):
        envelope_indices(x, x, 0)


def test_a_long_figure_spans_the_data_of_every_sample():
    """per_axis_figure of 60,001 samples: fewer points drawn, the same data limits."""
    rng = np.random.default_rng(5)
    t = np.arange(60_001) * 1e-3
    values = np.stack([_chattering(60_001, rng)[1], np.cos(t) * 1e-3], axis=1)
    fig = F.per_axis_figure(t, values, ["a", "b"], "(mm)", "long", zoom_after=30.0)
    columns = pixel_columns(fig)
    for r in range(2):
        for c, mask in ((0, t >= 0), (1, t >= 30.0)):
            ax = fig.axes[2 * r + c]
            (line,) = ax.get_lines()
            y = line.get_ydata()
            assert len(y) <= 2 * columns + 2
            assert (y.min(), y.max()) == (values[mask, r].min(), values[mask, r].max())
            assert (line.get_xdata()[0], line.get_xdata()[-1]) == (t[mask][0], t[mask][-1])


def _envelope_by_loop(x, y, columns):
    """The envelope one column at a time: first index of the minimum, last of the maximum."""
    span = x[-1] - x[0]
    column = np.minimum(((x - x[0]) / span * columns).astype(int), columns - 1)
    keep = {0, len(x) - 1}
    for c in np.unique(column):
        inside = np.flatnonzero(column == c)
        values = y[inside]
        numbers = inside[~np.isnan(values)]
        keep.add(int(numbers[np.argmin(y[numbers])]) if numbers.size else int(inside[0]))
        nan = inside[np.isnan(values)]
        keep.add(int(nan[-1]) if nan.size else
                 int(inside[np.flatnonzero(values == values.max())[-1]]))
    return np.array(sorted(keep))


@pytest.mark.parametrize("seed", range(6))
def test_ties_and_nan_pick_the_samples_a_column_by_column_scan_picks(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(500, 4_000))
    x = np.round(np.sort(rng.uniform(0.0, 10.0, n)), 2)  # repeated abscissae too
    y = rng.integers(-2, 3, n).astype(float)  # many ties
    y[rng.integers(0, n, 4)] = np.nan
    y[: n // 10] = np.nan  # whole columns of NaN
    columns = int(rng.integers(20, 200))
    np.testing.assert_array_equal(envelope_indices(x, y, columns), _envelope_by_loop(x, y,
                                                                                     columns))


def test_an_abscissa_that_goes_back_is_refused():
    x = np.arange(100.0)
    x[50] = 10.0
    with pytest.raises(InvalidParameterError, match="non-decreasing"):
        envelope_indices(x, x, 10)
