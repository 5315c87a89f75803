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


def run_python(script: str, env: dict[str, str] | None = None) -> None:
    """Run ``script`` in a new interpreter on this checkout (in ``env``, default this
    process's environment); it must succeed."""
    env = dict(os.environ if env is None else env, PYTHONPATH=os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])]))
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env=env, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]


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


@pytest.mark.parametrize("command", [[], ["reproduce"], ["simulate"], ["tune"], ["plot"],
                                     ["inspect"]])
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


def test_modules_imported_in_the_background_are_those_an_importer_gets(tmp_path,
                                                                         monkeypatch):
    """import_in_background loads its modules on a thread, in order; an importer meanwhile
    gets the module whole, and a module that fails there fails again, with its own error,
    where it is imported."""
    import importlib

    from taskspace_fsmc.lazy import import_in_background

    (tmp_path / "slow_background_module.py").write_text(
        "import time\ntime.sleep(0.3)\nVALUE = 42\n")
    (tmp_path / "broken_background_module.py").write_text("raise ImportError('broken here')\n")
    (tmp_path / "after_the_broken_one.py").write_text("VALUE = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    thread = import_in_background("slow_background_module", "broken_background_module",
                                  "after_the_broken_one")
    module = importlib.import_module("slow_background_module")  # waits for the thread's
    assert module.VALUE == 42
    thread.join(10)
    assert not thread.is_alive()
    assert "after_the_broken_one" not in sys.modules  # the thread stops at the failure
    with pytest.raises(ImportError, match="broken here"):
        importlib.import_module("broken_background_module")
    for name in ("slow_background_module", "after_the_broken_one"):
        sys.modules.pop(name, None)


def test_simulate_imports_matplotlib_on_a_thread_while_the_kernel_runs(tmp_path):
    """simulate asks for SciPy's LAPACK wrappers and the figure module in the background
    before its run, and still writes every figure."""
    script = (
        "from taskspace_fsmc import cli\n"
        "seen = []\n"
        "import taskspace_fsmc.lazy as lazy\n"
        "real = lazy.import_in_background\n"
        "def spy(*modules):\n"
        "    seen.append(modules)\n"
        "    return real(*modules)\n"
        "lazy.import_in_background = spy\n"
        f"cli.main(['simulate', '--robot', 'two_link', '--duration', '0.3', '--out', "
        f"{str(tmp_path / 'out')!r}])\n"
        "assert seen == [('scipy.linalg.lapack', 'taskspace_fsmc.viz.figures')], seen\n")
    run_python(script)
    assert (tmp_path / "out" / "stability.png").exists()


def test_simulate_without_figures_writes_the_data_and_loads_no_matplotlib(tmp_path):
    """--no-figures: metrics.json and timeseries.npz, no PNG, and matplotlib never imported
    (the background import leaves it out too)."""
    out = tmp_path / "out"
    script = (
        "import sys\n"
        "from taskspace_fsmc import cli\n"
        f"code = cli.main(['simulate', '--robot', 'two_link', '--duration', '0.3', "
        f"'--no-figures', '--out', {str(out)!r}])\n"
        "import threading\n"
        "for thread in threading.enumerate():\n"
        "    if thread is not threading.main_thread():\n"
        "        thread.join()\n"
        "assert code == 0, code\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] == 'matplotlib')\n"
        "assert heavy == [], heavy[:5]\n")
    run_python(script)
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "timeseries.npz"]


#: a BLAS call big enough for OpenBLAS to use its threads, then the process' OS threads
_COUNT_THREADS_AFTER_BLAS = (
    "import numpy, os\n"
    "a = numpy.ones((400, 400))\n"
    "a @ a\n"
    "threads = len(os.listdir('/proc/self/task'))\n")


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux's /proc")
def test_the_command_line_keeps_blas_on_one_thread_unless_the_user_chose():
    from taskspace_fsmc.cli import BLAS_THREAD_VARIABLES

    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    run_python("from taskspace_fsmc import cli\ncli.one_blas_thread()\n"
               + _COUNT_THREADS_AFTER_BLAS + "assert threads == 1, threads\n", env)
    if len(os.sched_getaffinity(0)) > 1:  # the check above can fail: OpenBLAS alone starts
        # workers (one per core this process may run on)
        run_python(_COUNT_THREADS_AFTER_BLAS + "assert threads > 1, threads\n", env)
    run_python("import os\nfrom taskspace_fsmc import cli\ncli.one_blas_thread()\n"
               "assert 'OPENBLAS_NUM_THREADS' not in os.environ\n",
               dict(env, OMP_NUM_THREADS="2"))
