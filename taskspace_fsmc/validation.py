"""Checks shared by the settings read from dicts and JSON files (gains, uncertainty, plant)."""

from __future__ import annotations

from dataclasses import fields
from typing import Any

from taskspace_fsmc.errors import InvalidParameterError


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
