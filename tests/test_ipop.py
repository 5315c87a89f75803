"""The large-population strategy of a restart round (taskspace_fsmc.optimize._ipop)."""

from __future__ import annotations

import numpy as np
import pytest
from box_evaluator import box_evaluator

from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.optimize import samba
from taskspace_fsmc.optimize._ipop import ES_ROUND_POP_FACTOR, es_round, gradient_cosine, is_rugged

DIM = 5
_R = np.random.default_rng(11)
ROTATION = np.linalg.qr(_R.standard_normal((DIM, DIM)))[0]
X_OPT = np.linspace(-2.0, 3.0, DIM)


def schaffer(X: np.ndarray) -> np.ndarray:
    """Schaffer's F7 as in bbob's f17 (Hansen et al. 2009), without T_asy, T_osz, the
    conditioning and the penalty: ripples of every scale around one global funnel."""
    z = (np.atleast_2d(X) - X_OPT) @ ROTATION.T
    s = np.sqrt(z[:, :-1] ** 2 + z[:, 1:] ** 2)
    return (np.mean(np.sqrt(s) + np.sqrt(s) * np.sin(50.0 * s ** 0.2) ** 2, axis=1)) ** 2


#: bbob f16's conditioning: Lambda^(1/100), scales 1 to 0.1
CONDITIONING = 0.01 ** (0.5 * np.arange(DIM) / (DIM - 1))


def weierstrass(X: np.ndarray) -> np.ndarray:
    """bbob's Weierstrass f16 (Hansen et al. 2009) without T_osz, the second rotation and
    the penalty: ``10 (mean_i sum_k 2^-k cos(2 pi 3^k (z_i + 1/2)) - f0)^3``, k < 12, rugged
    at every scale down to 3^-11 of a period; 0 at X_OPT."""
    z = ((np.atleast_2d(X) - X_OPT) @ ROTATION.T) * CONDITIONING
    k = np.arange(12)
    a, b = 0.5 ** k, 3.0 ** k
    terms = np.cos(2.0 * np.pi * b * (z[..., None] + 0.5)) @ a
    return 10.0 * (np.mean(terms, axis=1) - float(a @ np.cos(np.pi * b))) ** 3


def ellipsoid(X: np.ndarray) -> np.ndarray:
    z = (np.atleast_2d(X) - X_OPT) @ ROTATION.T
    return np.sum(10.0 ** (3.0 * np.arange(DIM) / (DIM - 1)) * z * z, axis=1)


def test_the_rugged_test_tells_weierstrass_from_a_smooth_ellipsoid():
    rng = np.random.default_rng(1)
    points = X_OPT + rng.uniform(-1.0, 1.0, (8, DIM))
    rugged = [gradient_cosine(box_evaluator(weierstrass, 100, DIM), x)[0] for x in points]
    smooth = [gradient_cosine(box_evaluator(ellipsoid, 100, DIM), x)[0] for x in points]
    assert min(smooth) > 0.999
    assert np.median(rugged) < 0.9
    # the swarm's-scale guard: a smooth point near the minimum is not called rugged
    X = X_OPT + 1e-3 * rng.standard_normal((40, DIM))
    ev = box_evaluator(ellipsoid, 100, DIM)
    ev.evaluate(X)
    assert not is_rugged(ev, X, ellipsoid(X), 0.99)
    flat = box_evaluator(lambda Y: np.ones(len(Y)), 100, DIM)
    flat.evaluate(X)
    assert gradient_cosine(flat, X_OPT)[0] == 0.0  # a plateau: both gradients zero
    assert not is_rugged(flat, X, np.ones(len(X)))  # left to the plateau strategy
    assert gradient_cosine(box_evaluator(ellipsoid, 2 * (2 * DIM + 1) - 1, DIM), X_OPT) is None


def test_a_round_strategy_takes_round_ks_population_and_improves_the_swarm():
    rng = np.random.default_rng(2)
    X = rng.uniform(-5.0, 5.0, (40, DIM))
    calls: list = []
    ev = box_evaluator(schaffer, 3_000, DIM, calls)
    cost, _ = ev.evaluate(X)
    generations = es_round(ev, X, cost, 0, rng, lambda: False)
    lam = ES_ROUND_POP_FACTOR * (4 + int(3 * np.log(DIM)))
    assert generations == len(calls) - 1 and {c.shape[0] for c in calls[1:]} == {lam}
    assert ev.best_cost < 0.1 * cost.min()
    # round k: 2^k times round 0's population; none when the budget cannot pay for one
    calls.clear()
    ev = box_evaluator(schaffer, 3_000, DIM, calls)
    es_round(ev, X, cost, 2, rng, lambda: len(calls) >= 2)
    assert {c.shape[0] for c in calls} == {4 * lam}
    assert es_round(box_evaluator(schaffer, lam - 1, DIM), X, cost, 0, rng, lambda: False) == 0


def test_es_rounds_beat_the_round_polish_on_weierstrass_and_still_solve_an_ellipsoid():
    bounds = [(-5.0, 5.0)] * DIM
    base, ipop = [], []
    for seed in range(4):
        kw = {"max_evals": 1_000 * DIM, "seed": seed, "vectorized": True}
        base.append(samba(weierstrass, bounds, es_rounds=False, **kw).fun)
        ipop.append(samba(weierstrass, bounds, es_rounds=True, **kw).fun)
    assert np.median(ipop) < 0.1 * np.median(base)
    res = samba(ellipsoid, bounds, max_evals=1_000 * DIM, seed=0, vectorized=True,
                es_rounds=True)
    assert res.fun < 1e-10


def test_es_rounds_is_the_default_variants_and_never_the_papers_and_bad_options_raise():
    bounds = [(-5.0, 5.0)] * DIM
    kw = {"max_evals": 2_000, "seed": 3, "vectorized": True}
    on = samba(weierstrass, bounds, es_rounds=True, **kw)
    off = samba(weierstrass, bounds, es_rounds=False, **kw)
    default = samba(weierstrass, bounds, **kw)
    assert default.fun == on.fun and np.array_equal(default.x, on.x)
    assert off.fun != on.fun  # the strategy ran: the rugged test fires on Weierstrass
    # the paper variant never runs it: es_rounds=False changes nothing there
    paper = samba(weierstrass, bounds, variant="paper", **kw)
    paper_off = samba(weierstrass, bounds, variant="paper", es_rounds=False, **kw)
    assert paper.fun == paper_off.fun and np.array_equal(paper.x, paper_off.x)
    with pytest.raises(InvalidParameterError, match="es_rounds must be True or False"):
        samba(weierstrass, bounds, es_rounds="yes", **kw)


def test_a_round_too_short_for_the_strategy_pays_for_no_test():
    """reproduce's Step 3 budget (400 rollouts, 20 bats, 8 coordinates): the round has less
    left than the test and ten generations of the strategy, so es_rounds changes nothing."""
    from taskspace_fsmc.optimize._ipop import (
        ES_ROUND_MIN_GENERATIONS,
        es_round_population,
        worth_testing,
    )

    dim = 8
    need = 2 * (2 * dim + 1) + ES_ROUND_MIN_GENERATIONS * es_round_population(0, dim)
    assert worth_testing(need, 0, dim) and not worth_testing(need - 1, 0, dim)
    assert not worth_testing(need, 1, dim)  # round 1's population is twice round 0's
    bounds = [(-5.0, 5.0)] * dim
    rot = np.linalg.qr(np.random.default_rng(5).standard_normal((dim, dim)))[0]

    def rugged(X):
        z = np.atleast_2d(X) @ rot.T
        return np.sum(z * z + 0.3 * (1.0 - np.cos(40.0 * z)), axis=1)

    kw = {"max_evals": 400, "population": 20, "seed": 0, "vectorized": True}
    on, off = samba(rugged, bounds, **kw), samba(rugged, bounds, es_rounds=False, **kw)
    assert on.fun == off.fun and np.array_equal(on.x, off.x)
    # with the budget for it, the same function gets the test (and the strategy)
    kw["max_evals"] = 4_000
    assert samba(rugged, bounds, **kw).fun != samba(rugged, bounds, es_rounds=False, **kw).fun
