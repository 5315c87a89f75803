"""samba(variant="paper") keeps the algorithm as it was before issue 19, bit for bit.

PINNED was recorded from the code of commit 3ac56e1 (before any change of issue 19) with
``samba(f, [(-5, 5)] * dim, max_evals=..., seed=..., vectorized=True, **kw)``: its final
point and value as float.hex strings, its evaluation, iteration and polish counts, and the
sums of its best-cost and Pr_1 histories (so the whole trajectory is pinned, not just the
end). The same calls with ``variant="paper"`` must reproduce them exactly.

Exactly, on a given kind of machine: NumPy's SIMD kernels (its log, for one), OpenBLAS's
(the ellipsoid's QR and products) and SciPy's L-BFGS-B differ in the last bits between CPU
families. The same commit 3ac56e1 gives other bits for two cases on an AMD EPYC without
AVX-512 than on the machine PINNED was recorded on; ON_OTHER_MACHINES holds its record
(taken at 3ac56e1 on that machine, and identical to the paper variant's there), and a run must
match one of the records exactly.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.optimize import samba


def sphere(X):
    return np.sum((X - 0.3) ** 2, axis=-1)


def rastrigin(X):
    return 10.0 * X.shape[-1] + np.sum(X**2 - 10.0 * np.cos(2.0 * np.pi * X), axis=-1)


def rosenbrock(X):
    return np.sum(100.0 * (X[..., 1:] - X[..., :-1] ** 2) ** 2 + (1.0 - X[..., :-1]) ** 2,
                  axis=-1)


def ellipsoid(X):
    d = X.shape[-1]
    w = 10.0 ** (6.0 * np.arange(d) / (d - 1))
    R = np.linalg.qr(np.random.default_rng(7).standard_normal((d, d)))[0]
    return np.sum(w * ((X - 0.5) @ R.T) ** 2, axis=-1)


ROOT = Path(__file__).resolve().parents[1]
FUNCTIONS = {"sphere": sphere, "rastrigin": rastrigin, "rosenbrock": rosenbrock,
             "ellipsoid": ellipsoid}

# (function, dim, max_evals, seed, extra keywords, nfev, nit, polish_nfev, fun, x,
#  sum of best_history, sum of pr1_history), recorded at commit 3ac56e1
PINNED = [
    ('sphere', 3, 2000, 0, {}, 2000, 29, 91,
     '0x1.5d80000000000p-99',
     ['0x1.3333333333320p-2', '0x1.3333333333340p-2', '0x1.3333333333340p-2'],
     '0x1.8c5250c1b90fbp+2', '0x1.f0441beeb5c5cp+3'),
    ('rastrigin', 5, 3000, 1, {}, 3000, 42, 218,
     '0x1.fd6b4606263c0p-1',
     ['-0x1.fd6b37f3352f0p-1', '0x1.3c00000000000p-43', '-0x1.8000000000000p-49',
      '0x1.2a20000000000p-39', '0x1.9a00000000000p-40'],
     '0x1.c099b49fa04d6p+7', '0x1.6721f43e642c4p+4'),
    ('rosenbrock', 4, 3000, 2, {}, 3000, 68, 594,
     '0x1.0c14475f03052p-53',
     ['0x1.ffffffeb81bd8p-1', '0x1.ffffffd92e1c8p-1', '0x1.ffffffb1ad620p-1',
      '0x1.ffffff633fe08p-1'],
     '0x1.d93aae70fe932p+7', '0x1.19f22ce78b9ddp+5'),
    ('ellipsoid', 6, 4000, 3, {}, 4000, 99, 798,
     '0x1.7c777d747b4bcp-22',
     ['0x1.00003245a6d90p-1', '0x1.00115a533d860p-1', '0x1.00093b126f618p-1',
      '0x1.00323b2be43f0p-1', '0x1.ffb1952558940p-2', '0x1.fff3688d2a2a0p-2'],
     '0x1.5a40814578c9ep+17', '0x1.9c9a0278123ffp+5'),
    ('rastrigin', 5, 3000, 4, {'polish': 0.0}, 3000, 37, 0,
     '0x1.0288fd728eba0p+0',
     ['0x1.72643aba88c52p-9', '0x1.8244d58ffb9fap-9', '0x1.fdca7b4acc82dp-1',
      '-0x1.048e7ebb2b808p-10', '0x1.ef6ee62872833p-8'],
     '0x1.a4674d33388edp+7', '0x1.3c30cfb4c36afp+4'),
    ('sphere', 3, 1500, 5, {'walk': 'width', 'velocity': 'always'}, 1500, 22, 84,
     '0x1.fb00000000000p-100',
     ['0x1.3333333333340p-2', '0x1.3333333333340p-2', '0x1.3333333333340p-2'],
     '0x1.a66564ff1d194p+1', '0x1.771735bdc734ap+3'),
    ('rastrigin', 8, 5000, 6, {'population': 20, 'alpha_schedule': 'acceptance'}, 5000, 125, 104,
     '0x1.fd6b30e4d5130p+2',
     ['0x1.1f38000000000p-37', '-0x1.fd6b37f324830p-1', '0x1.fd6ae35d91388p+0',
      '0x1.44b8000000000p-37', '-0x1.fd6b37f323de8p-1', '-0x1.fd6b37f325c40p-1',
      '0x1.fd6b37f331b60p-1', '0x1.8460000000000p-38'],
     '0x1.9fb01f5ebd813p+10', '0x1.060076722d77ep+6'),
]


#: (function, dim, seed) -> the same record as PINNED's, taken at commit 3ac56e1 on an AMD
#: EPYC (AVX2, no AVX-512) with numpy 2.4.6, scipy 1.17.1
ON_OTHER_MACHINES = {
    ('rosenbrock', 4, 2): [(3000, 68, 594, '0x1.0c15b184a3b12p-53',
                            ['0x1.ffffffeb81b98p-1', '0x1.ffffffd92e2b8p-1',
                             '0x1.ffffffb1ad678p-1', '0x1.ffffff633fe50p-1'],
                            '0x1.d93aae70fe898p+7', '0x1.19f22ce78b9ddp+5')],
    ('ellipsoid', 6, 3): [(4000, 116, 788, '0x1.784f3bb53c2f9p-22',
                           ['0x1.000051c8be2b8p-1', '0x1.0011c30f4fd58p-1',
                            '0x1.0009564f1acb8p-1', '0x1.0033b7bbe36b0p-1',
                            '0x1.ffb040deb5140p-2', '0x1.fff3e16c82f20p-2'],
                           '0x1.5a40837c1b973p+17', '0x1.e3075c07ed4cap+5')],
}


def _run(name, dim, evals, seed, kw, **more):
    return samba(FUNCTIONS[name], [(-5.0, 5.0)] * dim, max_evals=evals, seed=seed,
                 vectorized=True, **kw, **more)


@pytest.mark.parametrize("case", PINNED, ids=[f"{c[0]}-{c[1]}-seed{c[3]}" for c in PINNED])
def test_paper_variant_is_bit_for_bit_the_algorithm_before_issue_19(case):
    name, dim, evals, seed, kw = case[:5]
    r = _run(name, dim, evals, seed, kw, variant="paper")
    seen = (r.nfev, r.nit, r.polish_nfev, float(r.fun).hex(), [float(v).hex() for v in r.x],
            float(np.sum(r.best_history)).hex(), float(np.sum(r.pr1_history)).hex())
    records = [tuple(case[5:])] + ON_OTHER_MACHINES.get((name, dim, seed), [])
    assert seen in records, f"{seen} is none of the records {records}"


def test_unknown_variant_is_refused():
    with pytest.raises(InvalidParameterError, match="variant"):
        samba(sphere, [(-1.0, 1.0)] * 2, max_evals=100, variant="fast")


# --------------------------------------------------------------------------- the default's parts


def test_default_is_not_the_paper_and_both_are_reproducible():
    kw = {"max_evals": 3000, "seed": 11, "vectorized": True}
    box = [(-5.0, 5.0)] * 5
    a, b = samba(rastrigin, box, **kw), samba(rastrigin, box, **kw)
    p = samba(rastrigin, box, variant="paper", **kw)
    assert a.fun == b.fun and np.array_equal(a.x, b.x)
    assert not np.array_equal(a.x, p.x)


def test_covariance_walk_follows_the_swarm_shape():
    """A swarm on the line x1 = x2 walks along that line, not across it (unlike "spread")."""
    from taskspace_fsmc.optimize._bat import BatParameters, _Swarm, prepare

    ev, rng, _ = prepare(sphere, [(-5.0, 5.0)] * 2, max_evals=1000, population=20, max_iter=None,
                         seed=0, callback=None, vectorized=True, executor=None, x0=None, args=())
    sw = _Swarm(ev, rng, 20, BatParameters(pulse_rate=0.0, walk_scale=1.0), None)
    t = np.linspace(-3.0, 3.0, 20)
    sw.X = np.column_stack([t, t])
    L = None
    for walk in ("covariance", "spread"):
        sw.walk = walk
        if walk == "covariance":
            L = sw.walk_matrix()
            np.testing.assert_allclose(L @ L.T, np.cov(sw.X, rowvar=False, bias=True), atol=1e-12)
    # the square root has rank one, along (1, 1): every covariance step stays on the line
    eps = np.random.default_rng(1).uniform(-1.0, 1.0, (50, 2))
    steps = eps @ L.T
    np.testing.assert_allclose(steps[:, 0], steps[:, 1], atol=1e-9)
    spread_steps = eps * np.std(sw.X, axis=0)
    assert np.max(np.abs(spread_steps[:, 0] - spread_steps[:, 1])) > 0.5


@pytest.mark.parametrize("n", [4, 5, 9, 40, 161])
def test_partners_are_the_draws_of_one_choice_per_bat(n):
    """Modification 1's partners come from one vectorised draw that must equal NumPy's
    rng.choice(n - 1, 3, replace=False) per bat (the pinned stream), leave the generator
    in the same state, and give three distinct bats other than i."""
    from taskspace_fsmc.optimize._samba import _partners

    for seed in range(20):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        a.integers(0, 9, seed % 2)  # an odd number of 32-bit draws before, for some seeds
        b.integers(0, 9, seed % 2)
        idx = np.sort(a.choice(n, size=1 + seed % n, replace=False))
        b.choice(n, size=1 + seed % n, replace=False)
        others = np.array([[j for j in range(n) if j != i] for i in range(n)])
        picks = np.stack([a.choice(n - 1, size=3, replace=False) for _ in idx])
        m = _partners(b, idx, n)
        np.testing.assert_array_equal(m, others[idx[:, None], picks])
        assert a.random() == b.random()
        assert np.all((m[:, 0] != m[:, 1]) & (m[:, 0] != m[:, 2]) & (m[:, 1] != m[:, 2]))
        assert not np.any(m == idx[:, None])


def test_lean_covariance_is_numpys():
    from taskspace_fsmc.optimize._bat import BatParameters, _Swarm, prepare

    ev, rng, _ = prepare(sphere, [(-5.0, 5.0), (0.0, 1e-3), (-2.0, 8.0)], max_evals=1000,
                         population=30, max_iter=None, seed=4, callback=None, vectorized=True,
                         executor=None, x0=None, args=())
    sw = _Swarm(ev, rng, 30, BatParameters(), None)
    L = sw.walk_matrix()
    C = np.cov(sw.X / sw.width, rowvar=False, bias=True)
    lam, V = np.linalg.eigh(C)
    np.testing.assert_array_equal(L, sw.width[:, None] * (V * np.sqrt(np.maximum(lam, 0.0))))


def test_restarts_double_the_swarm_and_keep_the_best():
    sizes = []

    def rec(X):
        sizes.append(len(X))
        return rastrigin(X)

    r = samba(rec, [(-5.0, 5.0)] * 3, max_evals=20_000, population=10, seed=3, vectorized=True)
    assert "round(s)" in r.message
    rounds = int(r.message.split("(")[1].split(" swarm round")[0])
    assert rounds >= 3  # Rastrigin stalls a 10-bat swarm quickly
    # every new round starts with one batch of its whole (doubled) population
    for n in (20, 40):
        assert n in sizes
    assert r.fun == min(r.best_history) and r.fun == pytest.approx(float(rastrigin(r.x[None])[0]))
    assert r.nfev == 20_000
    no = samba(rec, [(-5.0, 5.0)] * 3, max_evals=20_000, population=10, seed=3,
               vectorized=True, restarts=False)
    assert "round(s)" not in no.message


def test_a_restarted_swarm_searches_around_its_own_best():
    from taskspace_fsmc.optimize._problem import Evaluator
    from taskspace_fsmc.optimize._samba import _OwnBest

    ev = Evaluator(sphere, np.full(2, -5.0), np.full(2, 5.0), 100, vectorized=True,
                   executor=None)
    ev.evaluate(np.array([[0.3, 0.3]]))  # the run's best, f = 0
    own = _OwnBest(ev)
    own.evaluate(np.array([[2.0, 2.0], [1.0, 1.0]]))
    np.testing.assert_array_equal(own.best_x, [1.0, 1.0])  # the swarm's own
    np.testing.assert_array_equal(ev.best_x, [0.3, 0.3])  # the run's is kept
    assert own.best_cost == ev.best_cost == 0.0 and own.nfev == ev.nfev == 3


def test_new_options_are_validated():
    box = [(-1.0, 1.0)] * 2
    with pytest.raises(InvalidParameterError, match="restarts"):
        samba(sphere, box, max_evals=100, restarts="yes")
    with pytest.raises(InvalidParameterError, match="polish_memory"):
        samba(sphere, box, max_evals=100, polish_memory=0)
    with pytest.raises(InvalidParameterError, match="walk"):
        samba(sphere, box, max_evals=100, walk="diagonal")


def test_paper_variant_with_explicit_paper_options_is_the_paper():
    """variant only fills the options left at None: paper = the old defaults spelled out."""
    case = PINNED[1]
    r = _run(*case[:5], walk="spread", polish=0.2, restarts=False, polish_memory=10)
    assert float(r.fun).hex() == case[8] and [float(v).hex() for v in r.x] == case[9]


def test_default_round_polish_share_after_max_iter_and_callback_stop():
    """With restarts the polish share is of the round's budget; max_iter and the callback
    still end the run (the polish after max_iter runs on its share only)."""
    box = [(-5.0, 5.0)] * 3
    res = samba(sphere, box, max_evals=10_000, population=8, seed=0, max_iter=5,
                vectorized=True)
    assert "iterations reached" in res.message and 0 < res.polish_nfev <= 6000
    seen = []

    def stop(r):
        seen.append(r.nit)
        return r.nfev > 1500

    res = samba(ellipsoid, box, max_evals=4000, population=20, seed=1, vectorized=True,
                callback=stop)
    assert not res.success and res.message.startswith("stopped by the callback")
    assert seen[-1] == res.nit and 1500 < res.nfev < 1600


# --------------------------------------------------------------------------- benchmarks/bbob.py


def test_bbob_budget_records_first_hits_and_stops():
    from benchmarks.bbob import TARGETS, BBOBBudget
    from benchmarks.optimizers import _BudgetExhausted

    f = BBOBBudget(lambda x: 10.0 + float(np.sum(x**2)), budget=5, f_opt=10.0)
    f(np.array([[10.0], [1.0], [0.1]]))  # errors 100, 1, 0.01
    assert f.best == pytest.approx(0.01) and f.nfev == 3
    assert f.hits[0] == 1  # 1e2 reached by the first evaluation
    assert f.hits[np.searchsorted(-TARGETS, -1.0)] == 2  # 1e0 by the second
    assert f.hits[np.searchsorted(-TARGETS, -1e-2)] == 3 and f.hits[-1] == -1
    with pytest.raises(_BudgetExhausted):
        f(np.zeros((4, 1)))  # only two of these fit
    assert f.nfev == 5 and f.best == 0.0 and f.hits[-1] == 4


@pytest.mark.skipif(importlib.util.find_spec("cocoex") is None,
                    reason="benchmarks/bbob.py needs coco-experiment (the bench extra)")
def test_bbob_benchmark_quick_runs_and_reuses(tmp_path):
    import json

    base = [sys.executable, "-m", "benchmarks.bbob", "--quick", "--functions", "1,15"]
    first = subprocess.run(base + ["--optimizers", "samba,random", "--out", str(tmp_path / "a")],
                           cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert first.returncode == 0, first.stderr
    assert "Mean rank" in first.stdout and "vs random" in first.stdout
    assert (tmp_path / "a" / "ecdf.png").stat().st_size > 1000
    assert list((tmp_path / "a" / "exdata" / "samba").rglob("*.info"))  # COCO's own format
    saved = json.loads((tmp_path / "a" / "bbob.json").read_text())
    again = subprocess.run(base + ["--optimizers", "samba,random", "--no-coco",
                                   "--reuse", str(tmp_path / "a" / "bbob.json"), "--only",
                                   "samba", "--out", str(tmp_path / "b")],
                           cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert again.returncode == 0, again.stderr
    rerun = json.loads((tmp_path / "b" / "bbob.json").read_text())
    assert rerun["ran"] == ["samba"]
    key = ("optimizer", "dim", "function", "instance", "seed", "error", "nfev", "hits")
    # samba is deterministic per seed, and the random column is the saved one
    assert sorted(tuple(r[k] for k in key) for r in rerun["runs"]) == \
        sorted(tuple(r[k] for k in key) for r in saved["runs"])
