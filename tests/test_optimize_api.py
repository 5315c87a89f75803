"""The optimizers take objectives as SciPy users write them."""

from __future__ import annotations

import numpy as np
import pytest

from taskspace_fsmc.errors import ShapeError
from taskspace_fsmc.optimize import bat, samba


@pytest.mark.parametrize("optimizer", [samba, bat])
@pytest.mark.parametrize("wrap", [lambda v: np.array([v]), lambda v: np.array([[v]]),
                                  lambda v: np.array(v)])
def test_an_objective_may_return_a_size_one_array(optimizer, wrap):
    def sphere(x):
        return float(np.sum(x**2))

    plain = optimizer(sphere, [(-1, 1)] * 3, max_evals=150, seed=0)
    wrapped = optimizer(lambda x: wrap(sphere(x)), [(-1, 1)] * 3, max_evals=150, seed=0)
    assert isinstance(wrapped.fun, float)
    assert wrapped.fun == plain.fun  # the same costs: the same run, bit for bit
    np.testing.assert_array_equal(wrapped.x, plain.x)


def test_an_objective_returning_several_values_is_refused():
    with pytest.raises(ShapeError, match="scalar"):
        samba(lambda x: np.array([1.0, 2.0]), [(-1, 1)] * 2, max_evals=40, seed=0)
