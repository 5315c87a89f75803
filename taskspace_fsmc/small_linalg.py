"""The few dense factorisations of a control tick, at LAPACK's speed.

A tick solves with the joint-space inertia M (nv x nv, nv <= 100) and inverts the task-space
matrix J M^-1 J^T (at most 6 x 6). For matrices this small ``numpy.linalg`` spends most of
its time around the factorisation (type dispatch, its error-state context): 10 to 20 us a
call on this project's machines, against 2 to 7 us for the same LAPACK routine called
through SciPy's wrappers. So the Python engine calls those (Cholesky for the symmetric
positive-definite M and J M^-1 J^T, divide-and-conquer SVD for sigma_min) and falls back to
numpy, and so to numpy's errors, whenever LAPACK reports a failure.

SciPy is imported on first use: ``import taskspace_fsmc`` and the command line's ``--help``
do not pay for it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

_lapack: Any = None
_LOWER: dict[int, np.ndarray] = {}
_IDENTITY_AND_COLUMN: dict[int, np.ndarray] = {}


def _routines() -> Any:
    global _lapack
    if _lapack is None:
        from scipy.linalg import lapack

        _lapack = lapack
    return _lapack


def solve_spd(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A^-1 B for a symmetric positive-definite A (only A's upper triangle is read).

    Raises numpy.linalg.LinAlgError as ``numpy.linalg.solve`` does when A is singular.
    """
    _, X, info = _routines().dposv(A, B)
    if info != 0:  # not positive definite (or a bad argument): numpy decides and explains
        return np.linalg.solve(mirror_upper(np.array(A, dtype=float)), B)
    return X


def inverse_spd(A: np.ndarray) -> np.ndarray:
    """A^-1 for a symmetric positive-definite A, exactly symmetric.

    Raises numpy.linalg.LinAlgError as ``numpy.linalg.inv`` does when A is singular.
    """
    lapack = _routines()
    factor, info = lapack.dpotrf(A)
    if info == 0:
        inverse, info = lapack.dpotri(factor)
        if info == 0:  # dpotri fills the upper triangle
            return mirror_upper(inverse)
    return np.linalg.inv(A)


def mirror_upper(A: np.ndarray) -> np.ndarray:
    """A with its strictly lower triangle overwritten by the upper one's mirror, in place: the
    full matrix of what LAPACK's dpotri and Pinocchio's crba and computeAllTerms fill (the
    upper triangle only). Returns A."""
    n = len(A)
    below = _LOWER.get(n)
    if below is None:  # cached: np.tril costs more than the mirroring
        below = _LOWER[n] = np.tril(np.ones((n, n), dtype=bool), -1)
    np.copyto(A, A.T, where=below)  # one masked copy: a third of fancy indexing's cost
    return A


def inverse_and_solve_spd(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A^-1, A^-1 b) for a symmetric positive-definite A, from one Cholesky solve of
    A X = [I | b] (only A's upper triangle is read). A^-1 is symmetric to rounding.

    Raises numpy.linalg.LinAlgError as ``numpy.linalg.inv`` does when A is singular.
    """
    n = len(A)
    identity = _IDENTITY_AND_COLUMN.get(n)
    if identity is None:  # cached: [I | 0], copied per call
        identity = _IDENTITY_AND_COLUMN[n] = np.eye(n, n + 1)
    rhs = identity.copy()
    rhs[:, n] = b
    _, X, info = _routines().dposv(A, rhs)
    if info != 0:  # not positive definite (or a bad argument): numpy decides and explains
        inverse = np.linalg.inv(A)
        return inverse, inverse @ b
    return X[:, :n], X[:, n]


def singular_values(A: np.ndarray) -> np.ndarray:
    """The singular values of A, largest first (as ``numpy.linalg.svd(A, compute_uv=False)``)."""
    _, s, _, info = _routines().dgesdd(A, compute_uv=0)
    if info != 0:
        s = np.linalg.svd(A, compute_uv=False)
    return s


def smallest_singular_value(A: np.ndarray) -> float:
    """sigma_min(A) of a wide or square matrix (the last of its min(m, n) singular values).

    A wide A goes to LAPACK transposed, as the tall matrix it is in Fortran's order (no
    reordering copy), and to dgesvd, which is quicker than dgesdd at these sizes.
    """
    if A.ndim == 2 and A.shape[0] < A.shape[1] and A.flags.c_contiguous:
        _, s, _, info = _routines().dgesvd(A.T, compute_uv=0)
        if info == 0:
            return float(s[-1])
    return float(singular_values(A)[-1])
