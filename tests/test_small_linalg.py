"""The Python engine's LAPACK calls (taskspace_fsmc.small_linalg) against numpy.linalg.

Tolerance: 1e-12 relative to the matrix's scale. Cholesky and numpy's LU solve the same
well-conditioned systems (condition numbers below 1e3 here) in a different order of
operations, which differs by a few ulps times the condition number.
"""

import numpy as np
import pytest

from taskspace_fsmc import small_linalg
from taskspace_fsmc.robots import load_robot


def _spd(rng, n):
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n)


@pytest.mark.parametrize("n", [1, 2, 6, 7, 12])
def test_solve_and_inverse_match_numpy(n):
    rng = np.random.default_rng(n)
    A, B = _spd(rng, n), rng.normal(size=(n, 3))
    X = small_linalg.solve_spd(A, B)
    assert np.allclose(X, np.linalg.solve(A, B), rtol=1e-12, atol=1e-12)
    inverse = small_linalg.inverse_spd(A)
    assert np.array_equal(inverse, inverse.T)  # exactly symmetric, unlike numpy's
    assert np.allclose(inverse, np.linalg.inv(A), rtol=1e-12, atol=1e-12)


def test_only_the_upper_triangle_of_the_mass_matrix_is_read():
    rng = np.random.default_rng(1)
    A, B = _spd(rng, 5), rng.normal(size=(5, 2))
    upper = np.triu(A)  # what crba and computeAllTerms fill
    assert np.allclose(small_linalg.solve_spd(upper, B), np.linalg.solve(A, B), rtol=1e-12)


@pytest.mark.parametrize("shape", [(1, 2), (3, 7), (6, 6), (2, 9)])
def test_smallest_singular_value_matches_numpy(shape):
    J = np.random.default_rng(len(shape)).normal(size=shape)
    expected = np.linalg.svd(J, compute_uv=False)[-1]
    assert small_linalg.smallest_singular_value(J) == pytest.approx(expected, rel=1e-12)


def test_failures_fall_back_to_numpy_and_its_errors():
    singular = np.array([[1.0, 1.0], [1.0, 1.0]])
    with pytest.raises(np.linalg.LinAlgError):
        small_linalg.solve_spd(singular, np.ones(2))
    with pytest.raises(np.linalg.LinAlgError):
        small_linalg.inverse_spd(np.zeros((2, 2)))
    indefinite = np.array([[1.0, 2.0], [2.0, 1.0]])  # invertible, not positive definite
    assert np.allclose(small_linalg.inverse_spd(indefinite), np.linalg.inv(indefinite))
    assert np.allclose(small_linalg.solve_spd(indefinite, np.ones(2)),
                       np.linalg.solve(indefinite, np.ones(2)))
    assert np.isnan(small_linalg.inverse_spd(np.full((2, 2), np.nan))).all()


def test_the_terms_measurement_is_the_models_own():
    """compute(q, qd, None, ref) measures with the controller's model, from the same pass."""
    model = load_robot("panda").task_model()
    rng = np.random.default_rng(3)
    q, qd = model.model.lowerPositionLimit * 0.3, rng.normal(size=model.nv)
    terms, measured = model.evaluate(q, qd), model.measure(q, qd)
    for field in ("position", "rotation", "velocity"):
        assert np.array_equal(getattr(terms.measurement, field), getattr(measured, field))
