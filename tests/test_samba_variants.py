"""samba(variant="paper") keeps the algorithm as it was before issue 19, bit for bit.

PINNED was recorded from the code of commit 3ac56e1 (before any change of issue 19) with
``samba(f, [(-5, 5)] * dim, max_evals=..., seed=..., vectorized=True, **kw)``: its final
point and value as float.hex strings, its evaluation, iteration and polish counts, and the
sums of its best-cost and Pr_1 histories (so the whole trajectory is pinned, not just the
end). The same calls with ``variant="paper"`` must reproduce them exactly.
"""

from __future__ import annotations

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


def _run(name, dim, evals, seed, kw, **more):
    return samba(FUNCTIONS[name], [(-5.0, 5.0)] * dim, max_evals=evals, seed=seed,
                 vectorized=True, **kw, **more)


@pytest.mark.parametrize("case", PINNED, ids=[f"{c[0]}-{c[1]}-seed{c[3]}" for c in PINNED])
def test_paper_variant_is_bit_for_bit_the_algorithm_before_issue_19(case):
    name, dim, evals, seed, kw, nfev, nit, polish_nfev, fun, x, best_sum, pr1_sum = case
    r = _run(name, dim, evals, seed, kw, variant="paper")
    assert (r.nfev, r.nit, r.polish_nfev) == (nfev, nit, polish_nfev)
    assert float(r.fun).hex() == fun
    assert [float(v).hex() for v in r.x] == x
    assert float(np.sum(r.best_history)).hex() == best_sum
    assert float(np.sum(r.pr1_history)).hex() == pr1_sum


def test_unknown_variant_is_refused():
    with pytest.raises(InvalidParameterError, match="variant"):
        samba(sphere, [(-1.0, 1.0)] * 2, max_evals=100, variant="fast")
