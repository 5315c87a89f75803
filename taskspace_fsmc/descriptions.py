"""References and disturbances rebuilt from their ``describe()`` documents.

A tuning run records the scenario it tuned on (best_gains.json), so that the gains are
rerun on the very same motion and pushes: each reference and disturbance describes itself
as a JSON-able dict, and :func:`reference_from` / :func:`disturbance_from` build the object
back. A user's callable cannot be written down; its description says so and rebuilding it
raises :class:`~taskspace_fsmc.errors.InvalidParameterError` naming what to pass instead.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from taskspace_fsmc.disturbances import (
    ChallengingDisturbance,
    ConstantDisturbance,
    Disturbance,
    NoDisturbance,
)
from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.references import Circle, PointToPoint, PoseReference, Reference


def reference_from(doc: Any, n_axes: int) -> Reference:
    """The reference ``doc`` describes (``Reference.describe()``), for a task of n_axes."""
    kind = _kind(doc, "reference")
    try:
        reference = _reference(kind, doc)
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidParameterError(
            f"the {kind!r} reference description {doc!r} is incomplete or malformed "
            f"({type(exc).__name__}: {exc})") from None
    if reference.dim != n_axes:
        raise InvalidParameterError(
            f"the described reference has {reference.dim} axes, the task {n_axes}")
    return reference


def _reference(kind: str, doc: dict) -> Reference:
    if kind == "circle":
        return Circle(doc["center_m"], doc["radius_m"], doc["period_s"],
                      plane=tuple(doc["plane_axes"]), phase=doc["phase_rad"],
                      ramp=doc.get("ramp_s", 0.0))
    if kind == "point-to-point":
        return PointToPoint(doc["start_m"], doc["goal_m"], doc["duration_s"], doc["t0_s"])
    if kind == "pose":
        position = _reference(_kind(doc["position"], "reference"), doc["position"])
        return PoseReference(position, np.array(doc["rotation"]), tuple(doc["axes"]))
    if kind == "tabulated" and "x_m" in doc:
        from taskspace_fsmc.references import TabulatedReference

        return TabulatedReference(np.array(doc["t_s"]), np.array(doc["x_m"]))
    raise InvalidParameterError(
        f"a {kind!r} reference cannot be rebuilt from its description {doc!r}; give the "
        f"trajectory again (simulate --trajectory circle|point-to-point|FILE.csv)")


def disturbance_from(doc: Any, n_axes: int) -> Disturbance:
    """The disturbance ``doc`` describes (``Disturbance.describe()``)."""
    kind = _kind(doc, "disturbance")
    try:
        return _disturbance(kind, doc, n_axes)
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidParameterError(
            f"the {kind!r} disturbance description {doc!r} is incomplete or malformed "
            f"({type(exc).__name__}: {exc})") from None


def _disturbance(kind: str, doc: dict, n_axes: int) -> Disturbance:
    if kind == "none":
        return NoDisturbance(n_axes)
    if kind == "constant":
        return ConstantDisturbance(doc["value_N"])
    if kind == "challenging":
        fields = {k: v for k, v in doc.items() if k != "type"}
        return ChallengingDisturbance(**fields)
    raise InvalidParameterError(
        f"a {kind!r} disturbance cannot be rebuilt from its description {doc!r}; give the "
        f"disturbance again (simulate --disturbance constant|challenging|none)")


def described_dim(doc: Any) -> int:
    """How many task axes the reference ``doc`` describes."""
    kind = _kind(doc, "reference")
    try:
        if kind == "pose":
            return len(doc["axes"])
        if kind == "tabulated":
            return len(doc["x_m"][0])
        return len(doc["center_m"] if kind == "circle" else doc["start_m"])
    except (KeyError, TypeError, IndexError):
        raise InvalidParameterError(f"cannot tell the axes of the reference {doc!r}") from None


def _kind(doc: Any, what: str) -> str:
    if not isinstance(doc, dict) or not isinstance(doc.get("type"), str):
        raise InvalidParameterError(
            f"a {what} description must be a JSON object with a 'type', got {doc!r}")
    return doc["type"]
