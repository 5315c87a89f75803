"""Reading user files with limits: size, nesting depth, encoding.

A path a user gives may be ``/dev/zero``, a 10 GB log or a JSON document nested 100,000
levels deep; each of those must end in one named error, not in MemoryError or RecursionError.
:func:`read_bounded` reads at most ``limit + 1`` bytes (so a device or a growing file is
refused as soon as it is known to be too large) and :func:`load_json` adds a depth check
that runs before :mod:`json` recurses.
"""

from __future__ import annotations

import json
import stat
from pathlib import Path
from typing import Any

from taskspace_fsmc.errors import InputTooLargeError, InvalidParameterError

#: the largest JSON input (gains, uncertainty, tune_command.json): real ones are a few KB
MAX_JSON_BYTES = 1 << 20
#: JSON nesting deeper than this is refused (the deepest real document nests 4 levels)
MAX_JSON_DEPTH = 32
#: the largest URDF (the biggest arm descriptions are a few hundred KB; meshes are apart)
MAX_URDF_BYTES = 16 << 20


def read_bounded(path: str | Path, limit: int, what: str) -> bytes:
    """The bytes of the regular file ``path``, refused if larger than ``limit`` bytes.

    Raises:
        InvalidParameterError: the path does not exist, is not a regular file, or cannot
            be read.
        InputTooLargeError: the file holds more than ``limit`` bytes.
    """
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except OSError as exc:
        raise InvalidParameterError(
            f"cannot read {what} {path}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(mode):  # a device or a FIFO could be endless
        raise InvalidParameterError(
            f"cannot read {what} {path}: not a regular file; pass the path of a file")
    try:
        with open(path, "rb") as fh:
            data = fh.read(limit + 1)
    except OSError as exc:
        raise InvalidParameterError(
            f"cannot read {what} {path}: {exc.strerror or exc}") from None
    if len(data) > limit:
        raise InputTooLargeError(
            f"{what} {path} is larger than the limit of {limit:,} bytes for a {what}; "
            f"pass a smaller file")
    return data


def json_depth_exceeds(text: str, limit: int) -> bool:
    """True when brackets nest deeper than ``limit`` (strings are skipped, escapes too)."""
    depth, in_string, escaped = 0, False, False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            if depth > limit:
                return True
        elif ch in "]}":
            depth -= 1
    return False


def load_json(path: str | Path, what: str, limit: int = MAX_JSON_BYTES,
              max_depth: int = MAX_JSON_DEPTH) -> Any:
    """The JSON document in ``path``, read with a size and a depth limit.

    NaN and Infinity (which Python's json accepts, unlike the JSON standard) are refused.

    Raises:
        InvalidParameterError: unreadable, not UTF-8, not JSON, or a non-standard constant.
        InputTooLargeError: larger than ``limit`` bytes or nested deeper than ``max_depth``.
    """
    data = read_bounded(path, limit, what)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InvalidParameterError(
            f"cannot read {what} {path}: byte {exc.start} is not UTF-8; a {what} must be "
            f"UTF-8 JSON") from None
    if json_depth_exceeds(text, max_depth):
        raise InputTooLargeError(
            f"{what} {path} nests deeper than {max_depth} levels; a {what} is a flat JSON "
            f"object")

    def constant(name: str):
        raise ValueError(f"{name} is not a JSON number; use finite numbers")

    try:
        return json.loads(text, parse_constant=constant)
    except ValueError as exc:  # JSONDecodeError, the constant, an int of > 4300 digits
        raise InvalidParameterError(f"cannot read {what} {path}: {exc}") from None
    except RecursionError:  # the depth check makes this unreachable; kept as a guard
        raise InputTooLargeError(f"{what} {path} nests too deeply") from None
