"""--help answers without the heavy libraries: the name lists it shows are the registries'."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import taskspace_fsmc
from taskspace_fsmc import controllers, optimize

#: what --help must not wait for (each takes 0.1-1 s to import)
HEAVY = ("numpy", "scipy", "matplotlib", "pinocchio", "dask", "distributed", "meshcat", "cma")
REPO = Path(taskspace_fsmc.__file__).resolve().parent.parent


def imported_modules(words: list[str]) -> set[str]:
    """The modules `python -X importtime -m taskspace_fsmc.cli WORDS` imports."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])]))
    done = subprocess.run([sys.executable, "-X", "importtime", "-m", "taskspace_fsmc.cli",
                           *words], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "usage: taskspace-fsmc" in done.stdout
    # lines read "import time: self | cumulative | <indent>name"
    return {line.rsplit("|", 1)[1].strip() for line in done.stderr.splitlines()
            if line.startswith("import time:") and line.count("|") == 2}


@pytest.mark.parametrize("command", [[], ["reproduce"], ["simulate"], ["tune"], ["inspect"]])
def test_help_imports_no_heavy_library(command):
    modules = imported_modules([*command, "--help"])
    assert "taskspace_fsmc.errors" in modules  # the parse above saw the imports
    heavy = sorted(m for m in modules if m.split(".")[0] in HEAVY)
    assert heavy == [], f"{' '.join(command)} --help imported {heavy[:5]}"


def test_the_name_lists_of_help_are_the_registries():
    assert controllers.BUILT_IN_CONTROLLERS == tuple(controllers.CONTROLLERS)
    assert controllers.DEFAULT_CONTROLLER == controllers.FuzzySlidingModeController.name
    assert optimize.OPTIMIZER_NAMES == tuple(optimize.OPTIMIZERS)
    assert optimize.OPTIMIZERS["samba"] is optimize.samba


def test_lazy_packages_refuse_unknown_names():
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = controllers.nope  # type: ignore[attr-defined]
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = optimize.nope  # type: ignore[attr-defined]
    assert set(controllers.__all__) <= set(dir(controllers))
    assert set(optimize.__all__) <= set(dir(optimize))


def test_controller_choices_are_the_registry_at_parse_time():
    """--help lists the built-in names; a value is checked against the registry as it is."""
    from taskspace_fsmc.cli import ControllerChoices
    from taskspace_fsmc.controllers import unregister_controller

    choices = ControllerChoices()
    assert tuple(choices) == controllers.BUILT_IN_CONTROLLERS
    assert "fsmc" in choices and "pid" not in choices
    saved = dict(controllers.CONTROLLERS)
    unregister_controller("fsmc")
    try:
        assert "fsmc" not in choices
    finally:  # the registry as it was, in its order
        controllers.CONTROLLERS.clear()
        controllers.CONTROLLERS.update(saved)
    assert "fsmc" in choices
