"""The README's Python example runs as written."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def test_every_readme_python_block_runs(capsys):
    """Each ```python block of the README runs as pasted, in a fresh namespace."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) >= 2
    for k, block in enumerate(blocks):
        exec(compile(block, f"README.md python block {k + 1}", "exec"), {})  # noqa: S102
    assert "shoulder_pan_joint" in capsys.readouterr().out  # the ControlLoop block printed


def test_readme_python_example_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "README has no python example"
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)  # noqa: S102
    out = capsys.readouterr().out
    assert "MRSE" in out
    metrics = namespace["metrics"]
    assert metrics.mrse_m < 5e-3 and max(metrics.max_abs_error_after_settling_m) < 1e-3
