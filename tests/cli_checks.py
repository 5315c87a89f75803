"""What every refused command must show: exit 2, one stderr line, no traceback."""

from __future__ import annotations


def assert_refused_in_one_line(code: int, out: str, err: str, fragments) -> None:
    """``code``, ``out`` and ``err`` of one command; ``fragments``: what its line must say."""
    assert code == 2, (out, err)
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    for fragment in fragments:
        assert fragment in err, f"{fragment!r} not in {err!r}"
