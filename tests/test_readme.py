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


# --- the README's shell commands ------------------------------------------------------

import os  # noqa: E402
import shlex  # noqa: E402

import pytest  # noqa: E402

from taskspace_fsmc import cli  # noqa: E402

REPO = README.parent
#: README lines that are not run here, and why
SKIPPED = {
    "--dask-scheduler": "needs an external Dask scheduler at HOST",
    "make reproduce": "the same as the `taskspace-fsmc reproduce` line, which runs (short)",
    "make test": "runs this test suite",
}
#: keep each run short: the options appended (argparse keeps the last value given), per
#: command. They shorten the simulated time and the tuning budget only; every other option
#: is the README's.
SHORT = {
    "reproduce": ["--duration", "1.3", "--budget", "8", "--population", "4"],
    "simulate": ["--duration", "1.0"],
    "tune": ["--duration", "1.0", "--budget", "8", "--population", "4"],
    "inspect": [],
    "plot": [],
}


def readme_shell_commands() -> list[str]:
    """Every command of the README's ```bash blocks: continuation lines joined, comments
    dropped."""
    commands = []
    for block in re.findall(r"```bash\n(.*?)```", README.read_text(), flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split(" #")[0].strip()
            if line and not line.startswith("#"):
                commands.append(line)
    return commands


def test_readme_shell_commands_are_found():
    commands = readme_shell_commands()
    assert sum(c.startswith(".venv/bin/taskspace-fsmc ") for c in commands) >= 9
    assert any(c.startswith("make ") for c in commands)
    # examples the README points at are shipped
    for c in commands:
        for word in shlex.split(c):
            if word.startswith("examples/"):
                assert (REPO / word).is_file(), word


def test_every_readme_shell_command_runs(tmp_path, monkeypatch, capsys):
    """Each `taskspace-fsmc` line runs as pasted, in order, in an empty folder that has the
    repository's examples/; only SHORT's options are appended (shorter runs and budgets)
    and SKIPPED's lines are left out."""
    (tmp_path / "examples").symlink_to(REPO / "examples")
    # the README's placeholder for the user's own URDF: a hand-written arm we do not register
    (tmp_path / "path" / "to").mkdir(parents=True)
    (tmp_path / "path" / "to" / "my_arm.urdf").symlink_to(
        REPO / "tests" / "fixtures" / "three_joint_arm.urdf")
    monkeypatch.chdir(tmp_path)
    ran = []
    for command in readme_shell_commands():
        reason = next((why for key, why in SKIPPED.items() if key in command), None)
        if reason is not None:
            continue
        words = shlex.split(command)
        assert words[0] == ".venv/bin/taskspace-fsmc", command
        argv = words[1:]
        if "--resume" not in argv:  # a resumed run keeps its stored settings
            argv += SHORT[argv[0]]
        code = cli.main(argv)
        out, err = capsys.readouterr()
        assert code == 0, f"{command}\n{err[-2000:]}"
        ran.append(argv[0])
        if argv[0] == "inspect":
            assert json_of(out)["q"] == [-0.3, 1.2]
    assert ran.count("simulate") == 6 and ran.count("tune") == 2 and "reproduce" in ran
    assert "plot" in ran and os.path.isfile("out/panda_bare/torques.png")
    assert os.path.isfile("out/ur5/animation.html")
    assert os.path.isfile("out/reproduce/report.html")
    assert os.path.isfile("out/tuned/metrics.json")


def json_of(text: str) -> dict:
    import json

    return json.loads(text)


@pytest.mark.parametrize("command", ["reproduce", "simulate", "tune", "inspect"])
def test_every_help_shows_defaults_and_no_doubled_percent(command, capsys):
    with pytest.raises(SystemExit):
        cli.main([command, "--help"])
    text = capsys.readouterr().out
    assert "%%" not in text
    options = re.findall(r"^  (--[a-zA-Z-]+)", text, flags=re.M)
    assert len(options) >= 3
    # an option with a value says its default or that it is required
    blocks = re.split(r"\n(?=  -)", text.split("options:", 1)[1])
    for block in blocks:
        head = block.strip().split("\n")[0]
        if not head.startswith("--") or head.split()[0] in ("--help",):
            continue
        takes_value = len(head.split()) > 1 and head.split()[1].isupper() or "{" in head
        if takes_value:
            assert "default" in block or "required" in block, block
