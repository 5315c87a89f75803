"""Membership functions and the two-rule first-order TSK system of the FSMC (Section 5).

Read as in taskspace_fsmc/paper/notes.md (Section 5): rule 1 ("s is negative") fires with
the Z-shaped spline zmf on [-gamma1, gamma1] and outputs F_p = F^ + K - A s; rule 2 ("s is
positive") fires with the S-shaped spline smf on [-gamma2, gamma2] and outputs
F_n = F^ - K - A s. With the product
t-norm and the force-bound memberships equal to 1 (they act as a saturation), eq (41) gives

    y = (mu1 F_p + mu2 F_n) / (mu1 + mu2) = F^ - A s - K phi(s),
    phi(s) = (mu2 - mu1) / (mu1 + mu2),

so the FSMC is the SMC with sgn(s) replaced by the smooth, bounded phi(s).
"""

from __future__ import annotations

import numpy as np


def zmf(s: np.ndarray, a: float | np.ndarray, b: float | np.ndarray) -> np.ndarray:
    """Z-shaped spline: 1 below a, 0 above b, two quadratic pieces meeting at (a + b) / 2."""
    s = np.asarray(s, dtype=float)
    w = b - a
    mid = 0.5 * (a + b)
    t = np.clip(s, a, b)  # the pieces are only used on [a, b]: no overflow for huge |s|
    rising = 1.0 - 2.0 * ((t - a) / w) ** 2
    falling = 2.0 * ((t - b) / w) ** 2
    return np.where(s <= a, 1.0, np.where(s <= mid, rising, np.where(s <= b, falling, 0.0)))


def smf(s: np.ndarray, a: float | np.ndarray, b: float | np.ndarray) -> np.ndarray:
    """S-shaped spline, the mirror of :func:`zmf`: 0 below a, 1 above b."""
    return 1.0 - zmf(s, a, b)


def rule_strengths(
    s: np.ndarray, gamma1: float | np.ndarray, gamma2: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Firing strengths (mu1, mu2) of rule 1 (s negative) and rule 2 (s positive), eqs 37-38."""
    return zmf(s, -gamma1, gamma1), smf(s, -gamma2, gamma2)


def switching_function(
    s: np.ndarray, gamma1: float | np.ndarray, gamma2: float | np.ndarray
) -> np.ndarray:
    """phi(s) = (mu2 - mu1) / (mu1 + mu2), in [-1, 1]; -1 for s <= -gamma, +1 for s >= gamma.

    mu1 + mu2 > 0 everywhere: where zmf vanishes (s >= gamma1 > -gamma2) smf is positive.
    """
    if (isinstance(s, np.ndarray) and s.ndim == 1 and len(s) <= 8
            and np.ndim(gamma1) == 0 and np.ndim(gamma2) == 0):
        return np.array(switching_values(s.tolist(), float(gamma1), float(gamma2)))
    mu1, mu2 = rule_strengths(s, gamma1, gamma2)
    return (mu2 - mu1) / (mu1 + mu2)


def switching_values(s: list[float], gamma1: float, gamma2: float) -> list[float]:
    """:func:`switching_function` of a few numbers (a controller's axes), on Python floats:
    numpy's per-call cost would exceed the arithmetic. The same formulas, operation for
    operation."""
    out = []
    for v in s:
        mu1, mu2 = _zmf(v, -gamma1, gamma1), 1.0 - _zmf(v, -gamma2, gamma2)
        out.append((mu2 - mu1) / (mu1 + mu2))
    return out


def _zmf(s: float, a: float, b: float) -> float:
    """:func:`zmf` of one number, operation for operation."""
    if s <= a:
        return 1.0
    w, mid = b - a, 0.5 * (a + b)
    if s <= mid:
        return 1.0 - 2.0 * ((s - a) / w) ** 2
    if s <= b:
        return 2.0 * ((s - b) / w) ** 2
    return 0.0


def tsk_output(
    s: np.ndarray,
    F_p: np.ndarray,
    F_n: np.ndarray,
    gamma1: float | np.ndarray,
    gamma2: float | np.ndarray,
) -> np.ndarray:
    """Eq (41) with the product t-norm: the firing-strength weighted mean of F_p and F_n."""
    mu1, mu2 = rule_strengths(s, gamma1, gamma2)
    return (mu1 * F_p + mu2 * F_n) / (mu1 + mu2)
