"""Mechanics and quality of taskspace_fsmc.optimize (samba and bat)."""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import Bounds

from taskspace_fsmc.errors import InvalidParameterError, ShapeError
from taskspace_fsmc.optimize import (
    OptimizeResult,
    alpha_factor,
    bat,
    loudness_update,
    pulse_rate,
    rank_weights,
    reflect_into_bounds,
    samba,
    update_modification_probabilities,
)
from taskspace_fsmc.optimize._bat import BatParameters, _Swarm, prepare
from taskspace_fsmc.optimize._samba import default_population

OPTIMIZERS = [samba, bat]
ROOT = Path(__file__).resolve().parents[1]


def sphere(x):
    return float(np.sum(np.asarray(x) ** 2))


def sphere_rows(X):
    return np.sum(np.asarray(X) ** 2, axis=1)


def far_sphere(x):
    """Optimum at (3, 3, ...), outside the box [-1, 1]^d: pushes bats against the faces."""
    return float(np.sum((np.asarray(x) - 3.0) ** 2))


def rastrigin(x):
    x = np.asarray(x)
    return float(10 * x.size + np.sum(x**2 - 10 * np.cos(2 * np.pi * x)))


def rosenbrock(x):
    x = np.asarray(x)
    return float(np.sum(100 * (x[1:] - x[:-1] ** 2) ** 2 + (1 - x[:-1]) ** 2))


class Recorder:
    """Wraps an objective and records every point and value."""

    def __init__(self, fun):
        self.fun, self.points, self.values = fun, [], []

    def __call__(self, x):
        v = self.fun(x)
        self.points.append(np.array(x, dtype=float))
        self.values.append(v)
        return v


BOX3 = [(-1.0, 1.0), (-2.0, 0.5), (0.0, 4.0)]


# ----------------------------------------------------------------------------- mechanics


@pytest.mark.parametrize("opt", OPTIMIZERS)
@pytest.mark.parametrize("fun", [sphere, far_sphere])
def test_every_evaluated_point_is_inside_the_bounds(opt, fun):
    rec = Recorder(fun)
    res = opt(rec, BOX3, max_evals=1500, population=12, seed=3)
    pts = np.array(rec.points)
    low, high = np.array(BOX3).T
    assert pts.shape == (res.nfev, 3)
    assert np.all(pts >= low) and np.all(pts <= high)
    assert np.all((res.x >= low) & (res.x <= high))


@pytest.mark.parametrize("opt", OPTIMIZERS)
def test_bats_do_not_pile_on_the_faces(opt):
    rec = Recorder(far_sphere)
    # the swarm's bound handling; samba's polish (L-BFGS-B) may end on a face by design
    kw = {"polish": 0.0} if opt is samba else {}
    opt(rec, [(-1.0, 1.0)] * 4, max_evals=2000, population=16, seed=0, **kw)
    on_face = np.isclose(np.abs(np.array(rec.points)), 1.0, rtol=0, atol=1e-12)
    assert on_face.mean() < 0.01  # clipping would put most coordinates exactly on a face


@pytest.mark.parametrize("opt", OPTIMIZERS)
@pytest.mark.parametrize("max_evals", [1, 7, 137, 1000])
def test_evaluation_count_never_exceeds_budget(opt, max_evals):
    rec = Recorder(sphere)
    res = opt(rec, BOX3, max_evals=max_evals, population=10, seed=1)
    assert res.nfev == len(rec.points) == max_evals
    assert res.message.startswith("maximum number of function evaluations reached")
    assert res.success


@pytest.mark.parametrize("opt", OPTIMIZERS)
def test_fun_is_the_value_at_x_and_the_best_ever_seen(opt):
    rec = Recorder(rastrigin)
    res = opt(rec, [(-5.12, 5.12)] * 3, max_evals=900, population=10, seed=4)
    assert res.fun == rastrigin(res.x)
    assert res.fun == min(rec.values)
    assert isinstance(res, OptimizeResult)


@pytest.mark.parametrize("opt", OPTIMIZERS)
def test_history_is_monotone_and_ends_at_fun(opt):
    res = opt(rastrigin, [(-5.12, 5.12)] * 4, max_evals=1200, population=10, seed=5)
    h = res.best_history
    assert h.shape == (res.nit + 1,) == res.loudness_history.shape == res.pulse_rate_history.shape
    assert np.all(np.diff(h) <= 0)
    assert h[-1] == res.fun
    assert h[0] > h[-1]


@pytest.mark.parametrize("opt", OPTIMIZERS)
def test_same_seed_same_result_other_seed_other_result(opt):
    a = opt(rastrigin, BOX3, max_evals=600, population=8, seed=11)
    b = opt(rastrigin, BOX3, max_evals=600, population=8, seed=11)
    c = opt(rastrigin, BOX3, max_evals=600, population=8, seed=12)
    d = opt(rastrigin, BOX3, max_evals=600, population=8, seed=np.random.default_rng(11))
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.best_history, b.best_history)
    np.testing.assert_array_equal(a.x, d.x)
    assert not np.array_equal(a.x, c.x)


@pytest.mark.parametrize("opt", OPTIMIZERS)
def test_vectorized_equals_serial(opt):
    serial = opt(sphere, BOX3, max_evals=503, population=9, seed=2)
    vec = opt(sphere_rows, BOX3, max_evals=503, population=9, seed=2, vectorized=True)
    np.testing.assert_array_equal(serial.x, vec.x)
    assert serial.fun == vec.fun and serial.nfev == vec.nfev == 503


@pytest.mark.parametrize("opt", OPTIMIZERS)
@pytest.mark.parametrize("pool", [ThreadPoolExecutor, ProcessPoolExecutor])
def test_executor_gives_the_serial_result(opt, pool):
    serial = opt(rosenbrock, BOX3, max_evals=300, population=8, seed=9)
    with pool(max_workers=2) as ex:
        par = opt(rosenbrock, BOX3, max_evals=300, population=8, seed=9, executor=ex)
    np.testing.assert_array_equal(serial.x, par.x)
    np.testing.assert_array_equal(serial.best_history, par.best_history)
    np.testing.assert_array_equal(serial.pr1_history, par.pr1_history)


@pytest.mark.parametrize("opt", OPTIMIZERS)
def test_callback_sees_progress_and_can_stop(opt):
    seen = []

    def cb(r):
        seen.append((r.nit, r.fun))
        return r.nit == 3

    res = opt(sphere, BOX3, max_evals=10_000, population=8, seed=0, callback=cb)
    assert [s[0] for s in seen] == [1, 2, 3]
    assert res.nit == 3 and not res.success
    assert "callback" in res.message


def test_max_iter_stops_the_run():
    res = samba(sphere, BOX3, max_evals=10_000, population=8, seed=0, max_iter=5, polish=0)
    assert res.nit == 5 and res.success and "iterations" in res.message
    assert 8 + 5 * 8 <= res.nfev <= 8 + 5 * (8 + 2 * 8)  # N per bat move, 2 per modification 1
    assert res.polish_nfev == 0


@pytest.mark.parametrize("opt", OPTIMIZERS)
def test_scipy_bounds_and_x0(opt):
    res = opt(sphere, Bounds([-1, -1], [1, 2]), max_evals=50, population=5, seed=0,
              x0=[0.0, 0.0], max_iter=1)
    assert res.fun == 0.0 and np.array_equal(res.x, [0.0, 0.0])


@pytest.mark.parametrize("opt", OPTIMIZERS)
def test_non_finite_values_are_worst_and_never_best(opt):
    def holes(x):
        if x[0] < 0:
            return math.nan
        if x[1] < 0:
            return math.inf
        return sphere(x)

    rec = Recorder(holes)
    res = opt(rec, [(-1.0, 1.0)] * 3, max_evals=800, population=10, seed=6)
    assert math.isfinite(res.fun) and res.x[0] >= 0 and res.x[1] >= 0
    assert any(math.isnan(v) for v in rec.values)
    assert np.all(np.isfinite(res.best_history[np.isfinite(res.best_history)]))


@pytest.mark.parametrize("opt", OPTIMIZERS)
def test_all_nan_objective_does_not_crash(opt):
    res = opt(lambda x: math.nan, BOX3, max_evals=100, population=6, seed=0)
    assert res.nfev == 100 and math.isnan(res.fun)
    assert np.all(np.isinf(res.best_history))


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "bounds",
    [
        [(0.0, 0.0)],
        [(1.0, -1.0)],
        [(-np.inf, 1.0)],
        [(0.0, np.nan)],
        [(0.0, 1.0, 2.0)],
        [],
        "abc",
        Bounds([0, 0], [1, 0]),
        [(-1e308, 1e308)],  # finite ends, but a width of inf
    ],
)
def test_bad_bounds_raise(bounds):
    for opt in OPTIMIZERS:
        with pytest.raises(InvalidParameterError):
            opt(sphere, bounds, max_evals=10)


def test_an_overflowing_width_is_named():
    with pytest.raises(InvalidParameterError, match=r"width high - low below 1\.798e\+308"):
        bat(sphere, [(0.0, 1.0), (-1e308, 1e308)], max_evals=10)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_evals": 0},
        {"max_evals": 2.5},
        {"population": 3},
        {"population": True},
        {"seed": "x"},
        {"seed": -1},
        {"f_min": 2.0, "f_max": 1.0},
        {"loudness": 0.0},
        {"pulse_rate": 1.5},
        {"alpha": 0.0},
        {"alpha": 1.1},
        {"gamma": -1.0},
        {"walk_scale": math.nan},
        {"alpha_schedule": "every-iteration"},
        {"walk": "gaussian"},
        {"walk_scale": 0.0},
        {"velocity": "never"},
        {"mod1_selection": "tournament"},
        {"prob_floor": 0.6},
        {"max_iter": 0},
        {"callback": 3},
        {"executor": object()},
        {"x0": [5.0, 0.0, 1.0]},
        {"vectorized": True, "executor": ThreadPoolExecutor},
    ],
)
def test_bad_parameters_raise(kwargs):
    with pytest.raises(InvalidParameterError):
        samba(sphere, BOX3, **kwargs)


def test_bad_shapes_raise_shape_error():
    with pytest.raises(ShapeError):
        samba(sphere, BOX3, x0=[0.0, 0.0])
    with pytest.raises(ShapeError):
        samba(lambda X: np.zeros((2, 2)), BOX3, vectorized=True, max_evals=20)
    with pytest.raises(ShapeError):
        samba(lambda x: np.ones(3), BOX3, max_evals=20)


def test_bat_rejects_samba_options():
    with pytest.raises(TypeError):
        bat(sphere, BOX3, alpha_schedule="initial")


# ----------------------------------------------------------------------------- small functions


def test_pulse_rate_and_loudness_eq_46():
    assert pulse_rate(0.5, 0.9, 0) == 0.0
    assert pulse_rate(0.5, 0.9, 1) == pytest.approx(0.5 * (1 - math.exp(-0.9)))
    assert pulse_rate(0.5, 0.9, 200) == pytest.approx(0.5)
    np.testing.assert_allclose(loudness_update([1.0, 0.5], 0.9), [0.9, 0.45])
    np.testing.assert_allclose(loudness_update([1.0, 0.5], [0.9, 0.5]), [0.9, 0.25])


def test_alpha_factor_eq_49():
    assert alpha_factor(1) == pytest.approx(0.5)
    assert alpha_factor(2) == pytest.approx(0.5)
    assert alpha_factor(10) == pytest.approx(20.0 ** -0.1)
    assert alpha_factor(1000) == pytest.approx(2000.0 ** -0.001)
    c = [alpha_factor(t) for t in range(2, 500)]
    assert np.all(np.diff(c) > 0) and c[-1] < 1.0  # rises from 0.5 toward 1
    with pytest.raises(InvalidParameterError):
        alpha_factor(0)


def test_rank_weights_eq_50():
    w = rank_weights(4)
    np.testing.assert_allclose(w, np.log([4, 3, 2, 1]) / math.log(24))
    assert w[-1] == 0.0 and w.sum() == pytest.approx(1.0)
    assert np.all(np.diff(rank_weights(30)) < 0)


def test_probability_update_hand_computed_eq_51_52():
    # ranks (best first) by cost: bat 2 (0.1), bat 0 (0.5), bat 3 (0.7), bat 1 (0.9)
    costs = [0.5, 0.9, 0.1, 0.7]
    choices = [2, 2, 1, 1]
    wt = np.log([4, 3, 2, 1]) / math.log(24)  # 0.4362, 0.3457, 0.2181, 0
    p1 = 0.5 + (wt[0] + wt[2]) / 2  # bats 2 and 3 took modification 1: ranks 1 and 3
    p2 = 0.5 + (wt[1] + wt[3]) / 2  # bats 0 and 1 took modification 2: ranks 2 and 4
    got = update_modification_probabilities([0.5, 0.5], choices, costs, floor=0.05)
    np.testing.assert_allclose(got, [p1 / (p1 + p2), p2 / (p1 + p2)])
    np.testing.assert_allclose(got, [0.55140, 0.44860], atol=5e-5)


def test_probability_update_floor_and_unused_modification():
    got = update_modification_probabilities([0.96, 0.04], [1, 1, 1, 1], [1, 2, 3, 4], floor=0.05)
    np.testing.assert_allclose(got, [0.95, 0.05])
    got = update_modification_probabilities([0.5, 0.5], [2, 2, 2], [1, 2, 3], floor=0.0)
    np.testing.assert_allclose(got, np.array([0.5, 0.5 + 1 / 3]) / (1 + 1 / 3))  # mean weight: 1/3
    with pytest.raises(InvalidParameterError):
        update_modification_probabilities([0.5, 0.5], [0, 1], [1.0, 2.0])
    with pytest.raises(ShapeError):
        update_modification_probabilities([0.5, 0.5], [1, 2], [1.0])


def test_samba_probabilities_sum_to_one_and_stay_above_floor():
    res = samba(rastrigin, [(-5.12, 5.12)] * 4, max_evals=3000, population=10, seed=0,
                prob_floor=0.1)
    p1, p2 = res.pr1_history, res.pr2_history
    assert p1.shape == (res.nit + 1,) and p1[0] == p2[0] == 0.5
    np.testing.assert_allclose(p1 + p2, 1.0)
    assert p1.min() >= 0.1 - 1e-12 and p2.min() >= 0.1 - 1e-12
    assert np.ptp(p1) > 0  # the probabilities do adapt


def test_bat_loudness_and_pulse_rate_follow_eq_46():
    res = bat(sphere, BOX3, max_evals=400, population=8, seed=0, alpha=1.0, loudness=0.7,
              pulse_rate=0.4, gamma=0.9)
    np.testing.assert_allclose(res.loudness_history, 0.7)  # alpha = 1: loudness never falls
    assert res.pulse_rate_history[0] == 0.4
    assert np.all(res.pulse_rate_history <= 0.4 + 1e-12)
    res = bat(sphere, BOX3, max_evals=400, population=8, seed=0, alpha=0.5)
    assert np.all(np.diff(res.loudness_history) <= 0) and res.loudness_history[-1] < 0.5


def test_eq_49_readings():
    kw = dict(max_evals=1500, population=10, seed=0)
    a = samba(rastrigin, BOX3, **kw)  # "initial": A_i <- alpha_0 c_t A_i
    b = samba(rastrigin, BOX3, alpha_schedule="acceptance", **kw)  # A_i <- c_t A_i
    assert not np.array_equal(a.loudness_history, b.loudness_history)
    # with alpha_0 = 1 the two readings are the same rule, so the runs coincide
    a1 = samba(rastrigin, BOX3, alpha=1.0, **kw)
    b1 = samba(rastrigin, BOX3, alpha=1.0, alpha_schedule="acceptance", **kw)
    np.testing.assert_array_equal(a1.loudness_history, b1.loudness_history)
    np.testing.assert_array_equal(a1.x, b1.x)


class BatchRecorder:
    """A vectorized objective that records every batch and marks where iterations end."""

    def __init__(self, fun):
        self.fun, self.batches, self.ends = fun, [], []

    def __call__(self, X):
        self.batches.append(np.array(X, dtype=float))
        return np.array([self.fun(x) for x in X])

    def callback(self, _res):
        self.ends.append(len(self.batches))

    def bat_batches(self):
        """(gbest before the batch, the batch) for the bat-move batch of every iteration."""
        starts = [1] + self.ends[:-1]
        out = []
        for k in starts:
            seen = np.concatenate(self.batches[:k])
            vals = np.array([self.fun(x) for x in seen])
            out.append((seen[np.argmin(vals)], self.batches[k]))
        return out


def test_default_population():
    assert default_population(3) == 40 and default_population(20) == 40
    assert default_population(30) == 60
    rec = BatchRecorder(sphere)
    samba(rec, [(-1.0, 1.0)] * 25, max_evals=200, seed=0, vectorized=True)
    assert rec.batches[0].shape == (50, 25)


@pytest.mark.parametrize("walk", ["spread", "width"])
def test_first_walk_step_eq_44(walk):
    # r0 = 0: every bat walks in iteration 1, around the best initial bat, with A_mean = A0 = 1
    rec = BatchRecorder(sphere)
    samba(rec, BOX3, max_evals=60, population=20, seed=4, vectorized=True, pulse_rate=0.0,
          walk=walk, walk_scale=0.3, callback=rec.callback)
    X0, cand = rec.batches[0], rec.batches[1]
    gbest = X0[np.argmin(sphere_rows(X0))]
    extent = np.std(X0, axis=0) if walk == "spread" else np.ptp(np.array(BOX3), axis=1)
    dev = np.abs(cand - gbest)
    assert np.all(dev <= 0.3 * extent + 1e-12)
    assert np.all(dev.max(axis=0) > 0.5 * 0.3 * extent)  # eps spans [-1, 1]


def test_spread_walk_shrinks_as_the_swarm_contracts():
    def run(walk):
        rec = BatchRecorder(sphere)
        samba(rec, [(-5.0, 5.0)] * 4, max_evals=3000, population=20, seed=1, vectorized=True,
              pulse_rate=0.0, walk=walk, callback=rec.callback, polish=0)
        return [float(np.max(np.abs(b - g))) for g, b in rec.bat_batches()]

    spread, width = run("spread"), run("width")
    assert spread[-1] < 1e-3 * spread[0]  # geometric: the step follows the swarm
    assert spread[-1] < 1e-2 * width[-1]  # the width-scaled walk only shrinks with A_mean


def test_walk_extent_follows_the_population():
    ev, rng, _ = prepare(sphere, BOX3, max_evals=100, population=10, max_iter=None, seed=0,
                         callback=None, vectorized=False, executor=None, x0=None, args=())
    sw = _Swarm(ev, rng, 10, BatParameters(), None)
    sw.walk = "spread"
    wide = sw.walk_extent()
    np.testing.assert_allclose(wide, np.std(sw.X, axis=0))
    sw.X = ev.best_x + 0.01 * (sw.X - ev.best_x)
    np.testing.assert_allclose(sw.walk_extent(), 0.01 * wide)
    sw.walk = "distance"
    np.testing.assert_allclose(sw.walk_extent(), np.abs(sw.X - ev.best_x))
    sw.walk = "width"
    np.testing.assert_allclose(sw.walk_extent(), np.ptp(np.array(BOX3), axis=1))


@pytest.mark.parametrize("velocity", ["accepted", "always"])
def test_velocity_readings_of_eq_43(velocity):
    ev, rng, _ = prepare(sphere, BOX3, max_evals=1000, population=10, max_iter=None, seed=0,
                         callback=None, vectorized=False, executor=None, x0=None, args=())
    sw = _Swarm(ev, rng, 10, BatParameters(pulse_rate=1.0), None)
    sw.velocity = velocity
    sw.A[:] = 1e-300  # the draw of eq. 45 never passes: no bat accepts
    x_before = sw.X.copy()
    for t in (1, 2, 3):
        sw.t = t
        sw.bat_move(np.full(10, 0.9))
    np.testing.assert_array_equal(sw.X, x_before)
    if velocity == "accepted":
        np.testing.assert_array_equal(sw.V, 0.0)  # a rejected move leaves v_i as it was
    else:
        assert np.all(np.linalg.norm(sw.V, axis=1) > 0)  # Yang's code: v_i moves regardless
    sw.A[:] = 1.0
    sw.t = 4
    v_before = sw.V.copy()
    sw.bat_move(np.full(10, 0.9))
    moved = np.any(sw.X != x_before, axis=1)
    assert moved.any()
    if velocity == "accepted":
        assert np.all(np.any(sw.V[moved] != 0, axis=1))
        np.testing.assert_array_equal(sw.V[~moved], v_before[~moved])


def test_modification_1_selection_readings():
    # A0 tiny: the loudness draw of eq. 45 never passes, so only greedy selection moves bats
    kw = dict(max_evals=2000, population=10, seed=0, loudness=1e-300, max_iter=20)
    acc = samba(rastrigin, BOX3, mod1_selection="acceptance", **kw)
    greedy = samba(rastrigin, BOX3, mod1_selection="greedy", **kw)
    np.testing.assert_array_equal(acc.loudness_history, 1e-300)
    assert greedy.loudness_history[-1] < 1e-300 * 0.9  # replacements update A_i by eq. 46
    assert np.all(np.diff(greedy.loudness_history) <= 0)


def test_previous_defaults_stay_selectable():
    old = dict(walk="width", velocity="always", pulse_rate=0.5, alpha=0.9, population=40)
    a = samba(rastrigin, BOX3, max_evals=1500, seed=2, **old)
    b = samba(rastrigin, BOX3, max_evals=1500, seed=2, walk_scale=0.1, **old)
    np.testing.assert_array_equal(a.best_history, b.best_history)  # walk_scale None -> 0.1
    c = samba(rastrigin, BOX3, max_evals=1500, seed=2)
    assert not np.array_equal(a.best_history, c.best_history)


def test_reflect_into_bounds():
    rng = np.random.default_rng(0)
    low, high = np.array([0.0, 0.0]), np.array([1.0, 1.0])
    y = reflect_into_bounds(np.array([[-0.25, 1.25], [0.5, 1.0]]), low, high, rng)
    np.testing.assert_allclose(y, [[0.25, 0.75], [0.5, 1.0]])
    far = reflect_into_bounds(np.array([[-5.0, 7.0], [np.inf, np.nan]]), low, high, rng)
    assert np.all((far >= 0) & (far <= 1)) and np.all(np.isfinite(far))
    assert np.all(far != 0) and np.all(far != 1)  # resampled, not clipped onto a face


# ----------------------------------------------------------------------------- quality

QUALITY = [
    # function, bounds, dim, budget, the median over 5 seeds must be below: samba (with its
    # polish), the swarm alone (polish=0), and both below bat's median. Measured medians:
    # samba 2.5e-43, 1.99, 5.4e-17, 1.4e-16; swarm alone 6.0e-7, 1.99, 4.7e-6, 2.9;
    # bat 0.038, 19, 0.0096, -
    (sphere, (-5.12, 5.12), 5, 3000, 1e-30, 1e-6),
    (rastrigin, (-5.12, 5.12), 5, 4000, 2.0, 5.0),
    (rosenbrock, (-5.0, 10.0), 2, 3000, 1e-14, 1e-5),
    (rosenbrock, (-5.0, 10.0), 5, 3000, 1e-12, 5.0),
]


@pytest.mark.parametrize(
    "fun, box, dim, budget, limit, swarm_limit", QUALITY,
    ids=["sphere", "rastrigin", "rosenbrock-2", "rosenbrock-5"]
)
def test_samba_quality_over_five_seeds(fun, box, dim, budget, limit, swarm_limit):
    def rows(X):
        return np.array([fun(x) for x in X])

    def median(opt, **kw):
        return np.median([opt(rows, [box] * dim, max_evals=budget, seed=s, vectorized=True,
                              **kw).fun for s in range(5)])

    ours, swarm, base = median(samba), median(samba, polish=0), median(bat)
    assert ours < limit and swarm < swarm_limit
    assert ours <= swarm and swarm < base


# ----------------------------------------------------------------------------- benchmark smoke


@pytest.mark.skipif(
    importlib.util.find_spec("niapy") is None or importlib.util.find_spec("cma") is None,
    reason="the benchmark needs niapy and cma (the bench extra)",
)
def test_benchmark_quick_runs():
    out = subprocess.run(
        [sys.executable, "-m", "benchmarks.optimizers", "--quick", "--seeds", "1",
         "--functions", "sphere,ackley"],
        cwd=ROOT, capture_output=True, text=True, timeout=300, check=False,
    )
    assert out.returncode == 0, out.stderr
    assert "loses to random search on" in out.stdout
    assert "niapy-HBA" in out.stdout and "cma-IPOP" in out.stdout


def test_benchmark_reuse_reruns_only_the_named_optimizers(tmp_path):
    saved = tmp_path / "saved.json"
    base = [sys.executable, "-m", "benchmarks.optimizers", "--quick", "--seeds", "2",
            "--functions", "sphere", "--workers", "1"]
    first = subprocess.run(base + ["--optimizers", "samba,bat,random", "--json", str(saved)],
                           cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert first.returncode == 0, first.stderr
    again = subprocess.run(base + ["--reuse", str(saved), "--only", "samba",
                                   "--samba-kw", '{"walk": "width", "polish": 0}'],
                           cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert again.returncode == 0, again.stderr
    rows = {}
    for out in (first.stdout, again.stdout):
        for line in out.splitlines():
            if line.startswith("sphere-5 "):
                rows.setdefault("sphere-5", []).append(line.split())
    (a, b) = rows["sphere-5"]
    assert a[3:] == b[3:]  # bat and random: reused, the same values
    assert a[1:3] != b[1:3]  # samba: re-run with other options
    missing = subprocess.run(base + ["--reuse", str(saved), "--only", "samba",
                                     "--optimizers", "samba,scipy-DE"],
                             cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert missing.returncode != 0 and "lacks" in missing.stderr


# -- the L-BFGS-B polish (taskspace_fsmc.optimize._polish) -----------------------------------
def _rotated_ellipsoid(X):
    """An ill-conditioned quadratic (condition 1e4) turned off the axes, minimum 0 at 1.5."""
    X = np.atleast_2d(X) - 1.5
    d = X.shape[1]
    Q = np.linalg.qr(np.random.default_rng(7).standard_normal((d, d)))[0]
    Y = X @ Q
    return np.sum(np.logspace(0, 4, d) * Y**2, axis=1)


def test_stencil_gradients_match_the_analytic_gradient():
    # f = sum w_j (x_j - c_j)^2: the forward difference is off by w_j h_j (h ~ 1.5e-8), so
    # rtol 1e-5 on the components; the central difference is exact for a quadratic up to
    # rounding (f ~ 1e2 times eps over h ~ 6e-6: ~1e-9), so rtol 1e-7.
    from taskspace_fsmc.optimize._polish import _Stencil
    from taskspace_fsmc.optimize._problem import Evaluator

    w, c = np.array([1.0, 10.0, 100.0]), np.array([0.3, -0.2, 0.1])
    fun = lambda X: np.sum(w * (X - c) ** 2, axis=1)  # noqa: E731
    low, high = np.full(3, -1.0), np.full(3, 1.0)
    x = np.array([0.9, 0.5, -0.7])
    for central, rtol in ((False, 1e-5), (True, 1e-7)):
        ev = Evaluator(fun, low, high, 100, vectorized=True, executor=None)
        f0, g = _Stencil(ev, central)(x)
        assert f0 == pytest.approx(float(fun(x[None])[0]), rel=1e-15)
        np.testing.assert_allclose(g, 2 * w * (x - c), rtol=rtol)
        assert ev.nfev == (7 if central else 4)  # one batch: the point and its stencil
    # at the upper bound the forward step goes inwards and the central one is one-sided
    x = np.array([1.0, 0.5, -1.0])
    for central in (False, True):
        ev = Evaluator(fun, low, high, 100, vectorized=True, executor=None)
        _, g = _Stencil(ev, central)(x)
        np.testing.assert_allclose(g, 2 * w * (x - c), rtol=1e-4)


def test_polish_refine_phases_go_on_where_the_central_step_stalls():
    """f = sqrt(sum |x_j - 0.3|^(2 + 4 j / (d - 1))) (bbob's different powers): phase 2's
    central step, ~6e-6 wide, stalls near 1e-9; three phases of 100 times smaller steps
    went on to about 1e-13 (measured: 8.7e-10 and 1.1e-13), so a factor 100 is asserted.
    On a quadratic, where phase 2 already converged, each extra phase costs a few batches."""
    from taskspace_fsmc.optimize._polish import polish_lbfgsb
    from taskspace_fsmc.optimize._problem import Evaluator

    def powers(X):
        d = X.shape[-1]
        return np.sqrt(np.sum(np.abs(X - 0.3) ** (2 + 4 * np.arange(d) / (d - 1)), axis=-1))

    def quadratic(X):
        return np.sum((X - 0.3) ** 2, axis=-1)

    low, high = np.full(4, -5.0), np.full(4, 5.0)
    best, used = {}, {}
    for fun in (powers, quadratic):
        for refine in (0, 3):
            ev = Evaluator(fun, low, high, 5000, vectorized=True, executor=None)
            polish_lbfgsb(ev, np.full(4, 2.0), refine=refine)
            best[fun.__name__, refine], used[fun.__name__, refine] = ev.best_cost, ev.nfev
    assert best["powers", 3] < 1e-2 * best["powers", 0]
    assert best["quadratic", 3] <= best["quadratic", 0] < 1e-20
    assert used["quadratic", 3] - used["quadratic", 0] <= 3 * 5 * 9  # <= 5 batches a phase


def test_polish_refines_what_the_swarm_found():
    box = [(-5.0, 5.0)] * 6
    polished = samba(_rotated_ellipsoid, box, max_evals=4000, seed=3, vectorized=True)
    swarm_only = samba(_rotated_ellipsoid, box, max_evals=4000, seed=3, vectorized=True,
                       polish=0)
    assert polished.polish_nfev > 0 and swarm_only.polish_nfev == 0
    # quasi-Newton precision the swarm lacks (swarm alone: about 1e-6 here)
    assert polished.fun < 1e-9 and polished.fun < 1e-3 * swarm_only.fun
    assert polished.nfev == swarm_only.nfev == 4000
    assert np.all(np.diff(polished.best_history) <= 0) and polished.best_history[-1] == polished.fun
    assert len(polished.best_history) == len(polished.pr1_history) == polished.nit + 1
    assert "L-BFGS-B polish" in polished.message


def test_polish_batches_are_whole_stencils_inside_the_box():
    sizes = []

    def fun(X):
        assert np.all((X >= -2.0) & (X <= 3.0))
        sizes.append(len(X))
        return _rotated_ellipsoid(X)

    res = samba(fun, [(-2.0, 3.0)] * 4, max_evals=2000, population=20, seed=0,
                vectorized=True, variant="paper")  # the paper's layout: one final polish
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    polish = [k for k, at in zip(sizes, starts, strict=True)
              if 1600 <= at < 1600 + res.polish_nfev]  # the swarm's share is 80 % of 2000
    assert sum(polish) == res.polish_nfev > 0
    assert polish[0] == 5 and set(polish) <= {5, 9}  # forward: x + 4; central: x + 8


def test_polish_share_is_respected_after_max_iter_and_its_validation():
    res = samba(sphere, BOX3, max_evals=10_000, population=8, seed=0, max_iter=5,
                variant="paper")  # its share: 20 % of max_evals
    swarm = res.nfev - res.polish_nfev
    assert 8 + 5 * 8 <= swarm <= 8 + 5 * 24 and 0 < res.polish_nfev <= 2000
    assert res.nit > 5 and "iterations reached" in res.message
    for bad in (-0.1, 1.0, math.nan, "0.2"):
        with pytest.raises(InvalidParameterError, match="polish must be a real number in"):
            samba(sphere, BOX3, max_evals=100, polish=bad)
    # too small a share to pay for three gradients: no polish at all
    assert samba(sphere, BOX3, max_evals=50, population=8, seed=0,
                 variant="paper").polish_nfev == 0
    # the default's share is 60 % of the round: 9 of 15 cannot pay for three 4-point gradients
    assert samba(sphere, BOX3, max_evals=15, population=8, seed=0).polish_nfev == 0
    assert samba(sphere, BOX3, max_evals=50, population=8, seed=0).polish_nfev > 0


def test_callback_can_stop_the_polish():
    seen = []

    def stop_in_polish(r):
        seen.append(r.nit)
        return r.nfev > 1700  # the swarm ends at 1600 evaluations of 2000

    res = samba(_rotated_ellipsoid, [(-5.0, 5.0)] * 3, max_evals=2000, population=20, seed=1,
                vectorized=True, callback=stop_in_polish, variant="paper")
    assert not res.success and res.message.startswith("stopped by the callback")
    assert 0 < res.polish_nfev < 400 and seen[-1] == res.nit
