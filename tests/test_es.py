"""The evolution-strategy end-game of the round polish (taskspace_fsmc.optimize._es)."""

from __future__ import annotations

import numpy as np
import pytest
from box_evaluator import box_evaluator

from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.optimize import samba
from taskspace_fsmc.optimize._es import KINK_GAIN, KINK_WINDOW, KinkWatch, polish_es
from taskspace_fsmc.optimize._polish import polish_lbfgsb
from taskspace_fsmc.optimize._problem import Evaluator
from taskspace_fsmc.optimize._whitened import whitened_cycles

DIM = 10
_R = np.random.default_rng(7)
ROTATION = np.linalg.qr(_R.standard_normal((DIM, DIM)))[0]
ROTATION_2 = np.linalg.qr(_R.standard_normal((DIM, DIM)))[0]
X_OPT = np.linspace(-3.0, 2.0, DIM)


def step_ellipsoid(X: np.ndarray) -> np.ndarray:
    """bbob's step ellipsoid f7 (Hansen et al. 2009), without its offset and penalty: an
    ellipsoid of condition 100 on a rotated grid of plateaus (steps of 1, and of 0.1 near
    the optimum), with a slope of 1e-5 along one axis so the optimum is unique."""
    zh = (np.atleast_2d(X) - X_OPT) @ ROTATION.T * 10.0 ** (0.5 * np.arange(DIM) / (DIM - 1))
    zt = np.where(np.abs(zh) > 0.5, np.floor(0.5 + zh), np.floor(0.5 + 10.0 * zh) / 10.0)
    z = zt @ ROTATION_2.T
    weights = 10.0 ** (2.0 * np.arange(DIM) / (DIM - 1))
    return 0.1 * np.maximum(np.abs(zh[:, 0]) / 1e4, np.sum(weights * z * z, axis=1))


SECTOR_SCALE = 10.0 ** (0.5 * np.arange(DIM) / (DIM - 1))


def attractive_sector(X: np.ndarray) -> np.ndarray:
    """bbob's attractive sector f6 (Hansen et al. 2009) without its oscillation T_osz and
    offset: a rotated quadratic whose slope is 100 times steeper on the side of each
    (rotated) axis where the optimum lies, so the curvature jumps 1e4-fold across
    hyperplanes through the optimum."""
    z = ((np.atleast_2d(X) - X_OPT) @ ROTATION.T * SECTOR_SCALE) @ ROTATION_2.T
    s = np.where(z * X_OPT > 0.0, 100.0, 1.0)
    return np.sum((s * z) ** 2, axis=1) ** 0.9


def evaluator(fun, budget: int, calls: list | None = None) -> Evaluator:
    return box_evaluator(fun, budget, DIM, calls)


def test_the_strategy_in_whitened_coordinates_solves_an_ill_conditioned_quadratic():
    weights = 10.0 ** (6.0 * np.arange(DIM) / (DIM - 1))  # condition 1e6

    def ellipsoid(X):
        z = (np.atleast_2d(X) - X_OPT) @ ROTATION.T
        return 1.0 + np.sum(weights * z * z, axis=1)

    L = ROTATION.T / np.sqrt(weights)  # L L^T = H^-1 / 2: the whitening of the end-game
    x0 = X_OPT + L @ np.full(DIM, 0.3)
    calls: list = []
    ev = evaluator(ellipsoid, 4_000, calls)
    generations = polish_es(ev, x0, L, 0.3, np.random.default_rng(0), popsize=10)
    assert ev.best_cost - 1.0 < 1e-10
    assert generations == len(calls) and {c.shape[0] for c in calls} == {10}
    assert sum(c.shape[0] for c in calls) == ev.nfev <= 4_000
    assert all(np.all((c >= -5.0) & (c <= 5.0)) for c in calls)
    # in box coordinates the same budget does not get there: the shape is what it starts with
    box = evaluator(ellipsoid, 4_000)
    polish_es(box, x0, np.eye(DIM), 0.3, np.random.default_rng(0), popsize=10)
    assert box.best_cost - 1.0 > 1e-6


def test_a_plateau_widens_the_step_and_the_callback_stops_the_strategy():
    # from the middle of a wide plateau with a step far below its size
    ev = evaluator(step_ellipsoid, 5_000)
    x0 = X_OPT + 2.0
    f0 = float(step_ellipsoid(x0)[0])
    polish_es(ev, x0, np.eye(DIM), 1e-6, np.random.default_rng(1), popsize=20)
    assert ev.best_cost < 0.5 * f0
    seen: list = []
    ev = evaluator(step_ellipsoid, 5_000)
    generations = polish_es(ev, x0, np.eye(DIM), 0.1, np.random.default_rng(1),
                            lambda: seen.append(1) or len(seen) >= 3)
    assert generations == 3 and ev.nfev == 3 * (4 + int(3 * np.log(DIM)))


def test_the_whitened_end_game_tells_a_plateau_from_a_failed_point():
    assert whitened_cycles(evaluator(lambda X: np.full(len(X), 2.0), 1_000),
                           np.zeros(DIM)).reason == "plateau"
    assert whitened_cycles(evaluator(lambda X: np.where(X[:, 0] > 0.0, np.inf, 1.0), 1_000),
                           np.zeros(DIM)).reason == "failed"


@pytest.mark.parametrize("seed", [2, 3, 6])
def test_samba_default_solves_a_rotated_step_ellipsoid_with_the_strategy(seed):
    box = [(-5.0, 5.0)] * DIM
    with_es = samba(step_ellipsoid, box, max_evals=10_000, seed=seed, vectorized=True)
    without = samba(step_ellipsoid, box, max_evals=10_000, seed=seed, vectorized=True, es=False)
    assert with_es.fun < 1e-8
    assert without.fun > 0.05  # the polish stops on a plateau; the swarm's restarts stay on one
    assert with_es.nfev == without.nfev == 10_000


def test_es_is_validated_and_off_in_the_paper_variant():
    with pytest.raises(InvalidParameterError, match="es must be"):
        samba(step_ellipsoid, [(-5.0, 5.0)] * DIM, max_evals=500, vectorized=True,
              es="yes")  # type: ignore[arg-type]
    box = [(-5.0, 5.0)] * DIM
    paper = samba(step_ellipsoid, box, max_evals=3_000, seed=1, vectorized=True, variant="paper")
    paper_es_off = samba(step_ellipsoid, box, max_evals=3_000, seed=1, vectorized=True,
                         variant="paper", es=False)
    assert paper.fun == paper_es_off.fun
    np.testing.assert_array_equal(paper.x, paper_es_off.x)


def _unit_squared(box):
    """sum of the squared coordinates mapped into [0, 1] (tests/test_properties.py's
    objectives with target 0), one point at a time, recording the points."""
    low, high = np.array(box).T
    calls: list = []

    def fun(x):
        calls.append(np.array(x))
        with np.errstate(over="ignore", invalid="ignore"):
            u = np.where(np.isfinite(high - low), (x - low) / (high - low),
                         (x / 2 - low / 2) / (high / 2 - low / 2))
        return float(np.sum(u * u))

    return fun, calls, low, high


def test_degenerate_boxes_keep_every_point_finite_and_inside():
    # found by tests/test_properties.py: a box of 3e306 on a plateau function (the
    # strategy's widened steps overflowed) and coordinates of zero width (singular whitened
    # coordinates: numpy.linalg.LinAlgError)
    box = [(0.0, 3.161723779530886e306)]
    smooth, calls, low, high = _unit_squared(box)
    r = samba(lambda x: float(np.floor(4.0 * smooth(x))), box, max_evals=141, seed=0,
              walk="spread")
    P = np.vstack(calls)
    assert r.nfev == len(P) == 141
    assert np.all(np.isfinite(P)) and np.all((P >= low) & (P <= high))
    box = [(-5e-324, 0.0), (-5e-324, 0.0), (-2.7788505220008766, 3.665027192131274),
           (-5e-324, 0.0), (8.863583827528087, 5.008109226962033e16), (0.0, 1.0)]
    smooth, calls, low, high = _unit_squared(box)
    r = samba(smooth, box, max_evals=265, seed=0, population=4, walk="spread")
    assert r.nfev == len(calls) == 265


@pytest.mark.parametrize("start", range(4))
def test_the_kink_watch_tells_an_attractive_sector_from_an_ill_conditioned_ellipsoid(start):
    weights = 10.0 ** (4.0 * np.arange(DIM) / (DIM - 1))

    def ellipsoid(X):
        z = (np.atleast_2d(X) - X_OPT) @ ROTATION.T
        return np.sum(weights * z * z, axis=1)

    x0 = X_OPT + 0.05 * np.random.default_rng(start).standard_normal(DIM)
    ev = evaluator(attractive_sector, 6_000)
    watch = KinkWatch(ev)
    iterations = polish_lbfgsb(ev, x0, watch.wrap(lambda: False), maxcor=40, central=False)
    # the forward phase ends after the window (each line search took 3-4 batches), far from 0
    assert watch.fired() and iterations == KINK_WINDOW and ev.best_cost > 1e-3
    assert ev.nfev == watch.batches() * (DIM + 1) >= 3 * KINK_WINDOW * (DIM + 1)
    ev = evaluator(ellipsoid, 6_000)
    watch = KinkWatch(ev)
    iterations = polish_lbfgsb(ev, x0, watch.wrap(lambda: False), maxcor=40, central=False)
    # the smooth one converges (its last line searches backtrack too, after the window)
    assert not watch.fired() and iterations > KINK_WINDOW and ev.best_cost < 1e-8


def test_the_kink_watch_counts_a_phase_that_failed_before_its_window():
    ev = evaluator(attractive_sector, 1_000)
    watch = KinkWatch(ev)
    ev.evaluate(np.zeros((2 * (DIM + 1), DIM)))  # two gradients and no iteration: smooth
    assert not watch.fired()
    ev.evaluate(np.zeros((DIM + 1, DIM)))  # three: its line search failed
    assert watch.fired()
    stop_now = KinkWatch(ev).wrap(lambda: True)
    assert stop_now() is True  # the callback's own stop goes through


def _scripted_watch(windows, dim=20):
    """A KinkWatch over a fake evaluator: ``windows`` lists, per window of KINK_WINDOW
    iterations, (batches per iteration, best value at the window's end); returns the
    iteration at which the watch ended the phase (None: it did not)."""
    from types import SimpleNamespace

    ev = SimpleNamespace(nfev=0, low=np.zeros(dim), best_cost=100.0)
    watch = KinkWatch(ev)  # type: ignore[arg-type]
    step = watch.wrap(lambda: False)
    for w, (batches, end) in enumerate(windows):
        start = ev.best_cost
        for i in range(1, KINK_WINDOW + 1):
            ev.nfev += batches * (dim + 1)
            ev.best_cost = start + (end - start) * i / KINK_WINDOW
            if step():
                assert watch.fired()
                return w * KINK_WINDOW + i
    assert not watch.fired()
    return None


def test_the_kink_watch_judges_later_windows_that_still_gain():
    # the first window alone, as before: a crawl fires whatever it gained
    assert _scripted_watch([(3, 100.0)]) == KINK_WINDOW
    assert _scripted_watch([(2, 50.0), (2, 10.0), (2, 5.0)]) is None  # no crawl
    # 20-D f6: the crawl starts in the second window, which gains 60 % of the phase's gain
    assert _scripted_watch([(2, 50.0), (4, 20.0)]) == 2 * KINK_WINDOW
    assert _scripted_watch([(2, 50.0), (2, 30.0), (5, 25.0)]) == 3 * KINK_WINDOW  # 25 %
    # near a smooth minimum: line searches backtrack on noise, gains under 1 % of the
    # phase's: no kink
    assert _scripted_watch([(2, 1.0), (6, 0.995), (6, 0.99)]) is None
    # just under and over KINK_GAIN of the gain before the window (99 before it)
    assert _scripted_watch([(2, 1.0), (3, 1.0 - 0.9 * KINK_GAIN * 99)]) is None
    assert _scripted_watch([(2, 1.0), (3, 1.0 - 1.1 * KINK_GAIN * 99)]) == 2 * KINK_WINDOW


@pytest.mark.parametrize("seed", [0, 2, 3])
def test_samba_default_solves_a_rotated_attractive_sector_with_the_strategy(seed):
    box = [(-5.0, 5.0)] * DIM
    kw = {"max_evals": 10_000, "seed": seed, "vectorized": True}
    # the kink watch alone (es_rounds off: its rugged test may fire at the kinks too)
    with_es = samba(attractive_sector, box, es_rounds=False, **kw)
    without = samba(attractive_sector, box, es=False, es_rounds=False, **kw)
    assert with_es.fun < 1e-10
    assert without.fun > 1e-6  # L-BFGS-B and the whitened cycles crawl at the kinks
    assert with_es.nfev == without.nfev == 10_000
    assert samba(attractive_sector, box, **kw).fun < 1e-10  # the default variant as it is


def test_the_kink_strategy_restarts_once_with_twice_the_population_unless_stopped():
    from types import SimpleNamespace

    from taskspace_fsmc.optimize._samba import _kink_es

    lam = 4 + int(3 * np.log(DIM))
    for stop, sizes in ((False, [lam, 2 * lam]), (True, [lam])):
        calls: list = []
        ev = evaluator(attractive_sector, 20_000, calls)
        ev.evaluate((X_OPT + 0.1)[None, :])  # the best point it starts from
        sw = SimpleNamespace(ev=ev, dim=DIM, rng=np.random.default_rng(0))
        _kink_es(sw, ev, lambda: False, lambda stop=stop: stop)  # type: ignore[arg-type]
        seen = [c.shape[0] for c in calls[1:]]
        assert [n for i, n in enumerate(seen) if i == 0 or n != seen[i - 1]] == sizes
        assert ev.best_cost < 1e-10  # the first run alone solves it from 0.1 off
        assert ev.nfev < 20_000  # each run stopped on its own
