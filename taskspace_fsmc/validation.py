"""Checks of numbers, shapes and keys at the package's boundaries, written once.

Every constructor that takes user input (gains, references, settings, uncertainty, tuning
bounds, experiment specs) checks it through these functions, so a bad value raises the same
kind of error with the same kind of message everywhere: the name of the value, what was wrong
and what is allowed. Booleans are never numbers, and neither are strings.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import fields
from typing import Any

import numpy as np

from taskspace_fsmc.errors import InvalidParameterError, ShapeError


def number(name: str, value: Any) -> float:
    """``value`` as a float: an int or a float (numpy's too), not a bool nor a string."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise InvalidParameterError(f"{name} must be a number, got {_short(value)}")
    try:
        return float(value)
    except OverflowError:  # an int of hundreds of digits
        raise InvalidParameterError(
            f"{name} must be a number a float can hold (|x| < 1.8e308), got "
            f"{_short(value)}") from None


def _short(value: Any) -> str:
    """repr(value), cut to 80 characters (a 400-digit number would flood the line)."""
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _has_non_number(value: Any, depth: int = 0) -> bool:
    """True if nested lists or tuples hold a bool, a string, None or a dict anywhere."""
    if isinstance(value, (bool, np.bool_, str, bytes, dict)) or value is None:
        return True
    if isinstance(value, (list, tuple)) and depth < 8:
        return any(_has_non_number(v, depth + 1) for v in value)
    return False


def finite(name: str, value: Any) -> float:
    """A finite number."""
    v = number(name, value)
    if not np.isfinite(v):
        raise InvalidParameterError(f"{name} must be finite, got {value!r}")
    return v


def bounded(name: str, value: Any, low: float = 0.0, strict: bool = False) -> float:
    """A finite number >= ``low`` (> ``low`` when ``strict``)."""
    v = number(name, value)
    if not (np.isfinite(v) and (v > low if strict else v >= low)):
        raise InvalidParameterError(
            f"{name} must be finite and {'>' if strict else '>='} {low}, got {value!r}")
    return v


def positive(name: str, value: Any) -> float:
    """A finite number > 0."""
    v = number(name, value)
    if not (np.isfinite(v) and v > 0):
        raise InvalidParameterError(f"{name} must be finite and > 0, got {value!r}")
    return v


def integer(name: str, value: Any, low: int) -> int:
    """A whole number >= ``low`` (1.0 is accepted as 1, 1.5 is not)."""
    v = number(name, value)
    if not np.isfinite(v) or int(v) != v or v < low:
        raise InvalidParameterError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(v)


def floats(name: str, value: Any) -> np.ndarray:
    """``value`` as a float array (a number or nested sequences of numbers, no bools)."""
    if isinstance(value, (bool, np.bool_, str, bytes)) or _has_non_number(value):
        raise InvalidParameterError(
            f"{name} must be a number or an array of numbers (no booleans, strings or nulls), "
            f"got {_short(value)}")
    try:
        arr = np.array(value, dtype=float)
        raw = np.asarray(value)
    except OverflowError:  # an int of hundreds of digits
        raise InvalidParameterError(
            f"{name} must be a number or an array of numbers a float can hold (|x| < "
            f"1.8e308), got {_short(value)}") from None
    except (TypeError, ValueError):
        raise InvalidParameterError(
            f"{name} must be a number or an array of numbers, got {_short(value)}") from None
    if raw.dtype.kind in "bUSO" and raw.size:
        raise InvalidParameterError(
            f"{name} must be a number or an array of numbers, got {value!r}")
    return arr


def single(name: str, value: Any) -> float:
    """One number, given as a number or a 0-d array."""
    arr = floats(name, value)
    if arr.ndim != 0:
        raise ShapeError(f"{name} must be a single number, got shape {arr.shape}: {value!r}")
    return float(arr)


def positive_single(name: str, value: Any) -> float:
    """One number (a number or a 0-d array), finite and > 0."""
    v = single(name, value)
    if not (np.isfinite(v) and v > 0):
        raise InvalidParameterError(f"{name} must be finite and > 0, got {value!r}")
    return v


def vector(name: str, value: Any, dim: int | None = None) -> np.ndarray:
    """A finite vector (a number counts as a 1-vector), of length ``dim`` when given."""
    arr = np.atleast_1d(floats(name, value))
    if arr.ndim != 1 or (dim is not None and arr.shape != (dim,)):
        raise ShapeError(f"{name} must have shape ({dim if dim else 'n'},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{name} must be finite, got {arr}")
    return arr


def positive_vector(name: str, value: Any, dim: int | None = None) -> np.ndarray:
    """A read-only vector, finite and > 0 everywhere."""
    arr = np.atleast_1d(floats(name, value))
    if arr.ndim != 1 or (dim is not None and arr.shape != (dim,)):
        raise ShapeError(f"{name} must have shape ({dim if dim else 'n'},), got {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise InvalidParameterError(f"{name} must be finite and > 0 on every axis, got {arr}")
    arr.setflags(write=False)
    return arr


def limit_vector(name: str, value: Any, n: int) -> np.ndarray | None:
    """A bound per joint (or per axis): None for none; one number for all n, or n numbers.

    Each must be > 0; infinity means no bound on that one (as a URDF joint without an effort
    limit gets), NaN is refused.
    """
    if value is None:
        return None
    arr = floats(name, value)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ShapeError(f"{name} must be a number or have shape ({n},), got shape "
                         f"{arr.shape}")
    if not np.all(arr > 0):  # NaN fails too
        raise InvalidParameterError(
            f"{name} must be > 0 on every joint (inf: no bound), got {arr.tolist()}")
    return arr


def positive_definite(name: str, value: Any, dim: int) -> np.ndarray:
    """A read-only (dim, dim) matrix whose symmetric part is positive definite.

    A vector of length ``dim`` means a diagonal.
    """
    arr = floats(name, value)
    if arr.ndim == 1 and arr.shape == (dim,):
        arr = np.diag(arr)
    if arr.shape != (dim, dim):
        raise ShapeError(f"{name} must have shape ({dim}, {dim}) (or ({dim},) for a diagonal), "
                         f"got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{name} must be finite, got {arr.tolist()}")
    min_eig = float(np.linalg.eigvalsh(0.5 * (arr + arr.T)).min())
    if min_eig <= 0:
        raise InvalidParameterError(
            f"{name} must be positive definite (s^T {name} s > 0 for all s != 0); its symmetric "
            f"part has smallest eigenvalue {min_eig:.6g} <= 0: {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def flag(name: str, value: Any) -> bool:
    """True or False, nothing else (1 and "yes" are refused)."""
    if not isinstance(value, (bool, np.bool_)):
        raise InvalidParameterError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def choice(name: str, value: Any, allowed: tuple[str, ...] | list[str]) -> str:
    """One of ``allowed``."""
    if value not in allowed:
        raise InvalidParameterError(
            f"{name} {value!r} is not known; choose one of {', '.join(map(str, allowed))}")
    return value


def known_keys(cls: type, data: Any, subject: str, keys: str = "keys") -> dict[str, Any]:
    """A copy of ``data`` after checking it is a dict whose keys are fields of dataclass ``cls``.

    Args:
        subject: what ``data`` describes, for messages ("the uncertainty settings").
        keys: what its keys are called in messages ("uncertainty keys", "gain names").

    Raises:
        InvalidParameterError: ``data`` is not a dict, or has a key that is not a field.
    """
    allowed = sorted(f.name for f in fields(cls))
    if not isinstance(data, dict):
        raise InvalidParameterError(
            f"{subject} must be a JSON object (a mapping) with keys among {allowed}, got "
            f"{type(data).__name__}: {data!r}")
    unknown = set(data) - set(allowed)
    if unknown:
        raise InvalidParameterError(f"unknown {keys} {sorted(unknown)}; allowed: {allowed}")
    return dict(data)


def check_int(name: str, value: Any, minimum: int) -> int:
    """``value`` as an int >= minimum, else InvalidParameterError naming it."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise InvalidParameterError(f"{name} must be an int >= {minimum}, got {value!r}")
    return int(value)


def check_real(
    name: str,
    value: Any,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """``value`` as a finite float in the stated interval, else InvalidParameterError."""
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    v = float(value) if ok else math.nan
    ok = ok and math.isfinite(v)
    ok = ok and (v > low if low_open else v >= low) and (v < high if high_open else v <= high)
    if not ok:
        lb = "(" if low_open else "["
        hb = ")" if high_open else "]"
        raise InvalidParameterError(
            f"{name} must be a real number in {lb}{low}, {high}{hb}, got {value!r}"
        )
    return v


def all_finite(*values: Any) -> bool:
    """True when every element of every array in ``values`` is finite (None is skipped).

    The hot loops call this every tick (a controller on its command, the control loop on
    its inputs), so it sums the elements instead of testing them one by one: a sum of finite
    numbers is finite unless it overflows, and a NaN or infinity makes it NaN or infinite;
    only then are the elements themselves tested. Python's ``math.fsum`` on each array, not
    numpy's sum: no RuntimeWarning on an overflow or on inf - inf.
    """
    total = 0.0
    try:
        for value in values:
            if value is not None:
                flat = value.ravel() if isinstance(value, np.ndarray) else np.ravel(value)
                total += math.fsum(flat.tolist())
        if math.isfinite(total):
            return True
    except (OverflowError, ValueError):  # fsum's words for an overflow and for inf - inf
        pass
    return all(value is None or bool(np.isfinite(value).all()) for value in values)
