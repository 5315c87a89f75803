"""A separability test and, where it passes, a coordinate-wise global search (``separable``).

Why: a separable function, ``f(x) = sum_i g_i(x_i)``, is minimised by minimising each
``g_i`` on its own, and a 1-D global search is cheap where a d-dimensional one is not.
bbob's separable Rastrigin f3 and Bueche-Rastrigin f4 have ``10^d`` local minima in d
dimensions but only about ten per coordinate; SAMBA's covariance walk, its polish and the
strategies are all rotation-invariant, so they cannot use that (10-D f4 median 13.9, CMA-ES
12.9: docs/optimizers.md), while the paper variant's axis-aligned walk did a little better.
Exploiting separability where it exists is what coordinate methods (MTS's first local
search, the CEC large-scale winners) do.

The test (:func:`is_separable`) costs 4 evaluations on a function that fails it (every
rotated bbob function does): the mixed difference
``f(x + a e_i + b e_j) - f(x + a e_i) - f(x + b e_j) + f(x)`` of one pair of coordinates,
with steps :data:`SEPARABLE_STEP` of the box. It is zero, up to rounding, for every pair
exactly when f is separable there; a function that passes the first pair has all pairs
checked (``d (d - 1) / 2 + d + 1`` evaluations).

The search (:func:`coordinate_search`): every coordinate's line through the base point is
sampled on a grid of :data:`GRID_POINTS` across the box (all coordinates in one batch); the
:data:`CANDIDATES` lowest local minima of each line's samples are refined by bracket
halving (:data:`HALVINGS` steps, two evaluations per candidate each, all in one batch per
step); each coordinate takes its best candidate. By separability the point of all the
coordinates' minimisers is the minimiser of their sum; the round's polish then takes it to
the precision of the objective.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["CANDIDATES", "GRID_POINTS", "HALVINGS", "SEPARABLE_RTOL", "SEPARABLE_STEP",
           "coordinate_search", "coordinate_search_cost", "is_separable",
           "separability_test_cost"]

#: the test's step in each coordinate, in box widths (taken inwards at the upper bound)
SEPARABLE_STEP = 0.1
#: a mixed difference below this times the largest of the four values (and an absolute
#: 1e-300) is rounding: bbob's sums over d terms err by a few eps of their size
SEPARABLE_RTOL = 1e-9
#: samples per coordinate line (spacing 0.05 on bbob's [-5, 5]: three or more per basin of
#: Rastrigin f3, whose period is 0.32 or more near the optimum)
GRID_POINTS = 200
#: local minima of each line's samples refined (the basin of the optimum is not always the
#: lowest sample: on Bueche-Rastrigin f4 a coarse sample in it can lie above the bottom of
#: its neighbours)
CANDIDATES = 5
#: bracket halvings per candidate (the bracket ends at 2^-12 of the grid's spacing; the
#: polish does the rest)
HALVINGS = 12


def separability_test_cost(dim: int) -> int:
    """Evaluations of :func:`is_separable` on a function that passes it."""
    return 4 + dim + 1 + dim * (dim - 1) // 2


def coordinate_search_cost(dim: int) -> int:
    """Evaluations of :func:`coordinate_search` (the grid and the halvings)."""
    return dim * (GRID_POINTS + 2 * CANDIDATES * HALVINGS)


def _steps(x: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    h = SEPARABLE_STEP * (high - low)
    return np.where(x + h <= high, h, -h)


def _zero(mixed: np.ndarray, scale: np.ndarray) -> bool:
    return bool(np.all(np.abs(mixed) <= SEPARABLE_RTOL * scale + 1e-300))


def is_separable(ev: Any, x: np.ndarray) -> bool:
    """Whether the objective of ``ev`` is separable at ``x``, by mixed differences (module
    docstring). False when a value is not finite, when every value of the test is the same
    (a flat region says nothing), or when ``ev`` cannot pay for the whole test."""
    dim = x.size
    if dim < 2 or ev.remaining < separability_test_cost(dim):
        return False
    h = _steps(x, ev.low, ev.high)
    i, j = 0, dim - 1
    P = np.repeat(x[None, :], 4, axis=0)
    P[1, i] += h[i]
    P[2, j] += h[j]
    P[3, i] += h[i]
    P[3, j] += h[j]
    f, n = ev.evaluate(P)
    if n < 4 or not np.all(np.isfinite(f)):
        return False
    if not _zero(np.array([f[3] - f[1] - f[2] + f[0]]), np.array([np.abs(f).max()])):
        return False
    # all pairs: x, x + h_i e_i, then x + h_i e_i + h_j e_j for i < j
    a, b = np.triu_indices(dim, 1)
    Q = np.repeat(x[None, :], 1 + dim + a.size, axis=0)
    Q[1 + np.arange(dim), np.arange(dim)] += h
    rows = 1 + dim + np.arange(a.size)
    Q[rows, a] += h[a]
    Q[rows, b] += h[b]
    g, n = ev.evaluate(Q)
    if n < Q.shape[0] or not np.all(np.isfinite(g)):
        return False
    single = g[1:1 + dim]
    if np.all(g == g[0]):
        return False
    pair = g[1 + dim:]
    mixed = pair - single[a] - single[b] + g[0]
    scale = np.max(np.abs(np.stack([pair, single[a], single[b]])), axis=0)
    return _zero(mixed, np.maximum(scale, abs(g[0])))


def coordinate_search(ev: Any, x: np.ndarray,
                      on_iteration: Callable[[], bool] | None = None) -> np.ndarray | None:
    """Each coordinate's global minimiser on its line through ``x`` (module docstring), the
    others held at ``x``; returns the point of them all (evaluated), or None when ``ev``
    cannot pay for the search or ``on_iteration()`` (after every batch) asks to stop."""
    dim = x.size
    if ev.remaining < coordinate_search_cost(dim) + 1:
        return None
    low, high = ev.low, ev.high
    t = low[:, None] + (high - low)[:, None] * np.linspace(0.0, 1.0, GRID_POINTS)[None, :]
    values = _line_values(ev, x, t)
    if values is None or (on_iteration is not None and on_iteration()):
        return None
    # the brackets around each line's lowest local minima of the samples: (a, c, b)
    padded = np.pad(values, ((0, 0), (1, 1)), constant_values=np.inf)
    local = (values <= padded[:, :-2]) & (values <= padded[:, 2:])
    ranked = np.where(local, values, np.inf)
    k = np.argsort(ranked, axis=1, kind="stable")[:, :CANDIDATES]  # (dim, C)
    rows = np.arange(dim)[:, None]
    c = t[rows, k]
    fc = values[rows, k]
    a = t[rows, np.maximum(k - 1, 0)]
    b = t[rows, np.minimum(k + 1, GRID_POINTS - 1)]
    for _ in range(HALVINGS):
        m1, m2 = (a + c) / 2.0, (c + b) / 2.0
        trial = _line_values(ev, x, np.concatenate([m1, m2], axis=1))
        if trial is None or (on_iteration is not None and on_iteration()):
            return None
        f1, f2 = trial[:, :CANDIDATES], trial[:, CANDIDATES:]
        left = f1 < np.minimum(fc, f2)
        right = ~left & (f2 < fc)
        a, c, b, fc = (np.where(left, a, np.where(right, c, m1)),
                       np.where(left, m1, np.where(right, m2, c)),
                       np.where(left, c, np.where(right, b, m2)),
                       np.where(left, f1, np.where(right, f2, fc)))
    best = c[np.arange(dim), np.argmin(fc, axis=1)]
    point = np.minimum(np.maximum(best, low), high)
    _, n = ev.evaluate(point[None, :])
    return point if n else None


def _line_values(ev: Any, x: np.ndarray, t: np.ndarray) -> np.ndarray | None:
    """``f`` at ``x`` with coordinate i set to each ``t[i, k]``, shape of ``t``; None when
    the budget cut the batch short."""
    dim, m = t.shape
    P = np.repeat(x[None, :], dim * m, axis=0)
    P[np.arange(dim * m), np.repeat(np.arange(dim), m)] = t.reshape(-1)
    f, n = ev.evaluate(np.minimum(np.maximum(P, ev.low), ev.high))
    if n < P.shape[0]:
        return None
    return f.reshape(dim, m)
