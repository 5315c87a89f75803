"""The installed package stands alone: a wheel carries the robots and the paper's notes, and
`taskspace-fsmc reproduce` runs from an empty folder in a fresh virtual environment.

The wheel here is built without the compiled kernel (the package falls back to its Python
engine), so the test costs a minute of installing, not the kernel's compile; the kernel's own
build is exercised by every test run of the editable install.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.skipif(os.environ.get("TASKSPACE_FSMC_SKIP_WHEEL") == "1",
                                reason="TASKSPACE_FSMC_SKIP_WHEEL=1")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-q", "-w", str(out),
         "-Ccmake.define.TASKSPACE_FSMC_KERNEL=OFF", f"-Cbuild-dir={out / 'build'}"],
        check=True, timeout=900)
    (found,) = out.glob("taskspace_fsmc-*.whl")
    return found


def test_the_wheel_holds_the_package_the_robots_and_the_notes(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    sources = {str(p.relative_to(ROOT)) for p in (ROOT / "taskspace_fsmc").rglob("*.py")}
    assert sources <= names, sorted(sources - names)
    robots = {str(Path("taskspace_fsmc/robots_data") / p.relative_to(ROOT / "robots"))
              for p in (ROOT / "robots").rglob("*") if p.is_file()}
    assert robots and robots <= names, sorted(robots - names)
    assert {"taskspace_fsmc/py.typed", "taskspace_fsmc/paper/notes.md"} <= names
    assert not any(n.startswith(("tests/", "benchmarks/", "notebooks/")) for n in names)


def test_reproduce_runs_from_an_empty_folder_in_a_new_environment(wheel, tmp_path):
    env_dir = tmp_path / "env"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    python = env_dir / "bin" / "python"
    subprocess.run([str(python), "-m", "pip", "install", "-q", str(wheel)], check=True,
                   timeout=900)
    empty = tmp_path / "empty"
    empty.mkdir()
    clean = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    run = subprocess.run(
        [str(env_dir / "bin" / "taskspace-fsmc"), "reproduce", "--out", "out", "--budget", "0",
         "--duration", "1.5"], cwd=empty, capture_output=True, text=True, env=clean,
        timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    out = empty / "out"
    summary = json.loads((out / "metrics.json").read_text())
    assert {"smc", "fsmc", "ofsmc"} <= set(summary["steps"])
    assert (out / "report.md").is_file() and (out / "paper-notes.md").is_file()
    assert "paper-notes.md" in (out / "report.md").read_text()
