"""Decimation of long series for plotting: a min/max envelope per pixel column.

A 60 s run at 1 kHz has 60,001 samples per curve, far more than the figure's few hundred
pixel columns; drawing them all costs time and shows nothing more. Keeping, in each column,
the sample with the smallest and the one with the largest value draws the same picture:
every column spans the same vertical range as the full series, so chattering (a band of fast
switching) still shows as a band, and spikes are never dropped.
"""

from __future__ import annotations

import numpy as np

from taskspace_fsmc.errors import InvalidParameterError, ShapeError


def envelope_indices(x: np.ndarray, y: np.ndarray, columns: int, log: bool = False
                     ) -> np.ndarray:
    """Indices of the samples to draw: per column of x, those holding y's min and max.

    Args:
        x: non-decreasing abscissa (time, or frequency with ``log``), shape (N,).
        y: the values, shape (N,).
        columns: pixel columns the x range spans (or more: finer columns keep more).
        log: the x axis is logarithmic (x > 0): columns are equal in log x.

    Returns:
        Sorted indices into x and y: the first and last sample and, in every column, the
        first sample of its minimum and the last one of its maximum (NaN counts as a
        maximum). A series of at most 2 * columns samples is returned whole. O(N): each
        column is a run of consecutive samples.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.ndim != 1 or y.shape != x.shape:
        raise ShapeError(f"x and y must be 1-D of one length, got {x.shape} and {y.shape}")
    if columns < 1:
        raise InvalidParameterError(f"columns must be >= 1, got {columns}")
    n = len(x)
    if n <= 2 * columns:
        return np.arange(n)
    if log and not np.all(x > 0):
        raise InvalidParameterError("a logarithmic x axis needs x > 0")
    u = np.log10(x) if log else x
    if np.any(np.diff(u) < 0):
        raise InvalidParameterError("x must be non-decreasing (time, or frequency)")
    span = u[-1] - u[0]
    column = (np.zeros(n, dtype=np.int64) if not span > 0
              else np.minimum(((u - u[0]) / span * columns).astype(np.int64), columns - 1))
    # x is sorted, so each column is one run of samples: reduce each run in O(n)
    starts = np.concatenate(([0], np.flatnonzero(np.diff(column)) + 1))
    run = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, n)))
    index = np.arange(n)
    low = np.fmin.reduceat(y, starts)[run]  # NaN skipped: it is never the minimum
    high = np.maximum.reduceat(y, starts)[run]  # NaN propagates: it counts as the maximum
    is_high = (y == high) | (np.isnan(high) & np.isnan(y))
    first_low = np.minimum.reduceat(np.where(y == low, index, n), starts)
    first_low = np.where(first_low < n, first_low, starts)  # a column of NaN only
    last_high = np.maximum.reduceat(np.where(is_high, index, -1), starts)
    keep = np.concatenate((first_low, last_high, [0, n - 1]))
    return np.unique(keep)


def pixel_columns(fig) -> int:
    """The figure's width in pixels: an upper bound on the pixel columns of any of its axes."""
    return int(np.ceil(fig.get_figwidth() * fig.dpi))


def decimated(x: np.ndarray, y: np.ndarray, columns: int, log: bool = False
              ) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) at :func:`envelope_indices`."""
    idx = envelope_indices(x, y, columns, log)
    return np.asarray(x)[idx], np.asarray(y)[idx]
