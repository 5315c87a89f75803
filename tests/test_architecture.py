"""The house rules of the layout, checked on the source: one-way imports, no cycles, one
registry of controllers, and a library that leaves the user's process settings alone."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import taskspace_fsmc as tf
from taskspace_fsmc.cli import build_parser, main
from taskspace_fsmc.controllers import (
    CONTROLLERS,
    PDGains,
    TaskSpaceController,
    register_controller,
    unregister_controller,
)
from taskspace_fsmc.errors import InvalidParameterError

PACKAGE = Path(tf.__file__).resolve().parent
#: the apps on top of the core: the core never imports them
APPS = ("taskspace_fsmc.viz", "taskspace_fsmc.paper", "taskspace_fsmc.cli")


def modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = modules()


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imports(name: str, module_level_only: bool) -> set[str]:
    """The package modules that module ``name`` imports (a submodule named in ``from X
    import Y`` counts as X.Y). Imports under ``if TYPE_CHECKING`` are never run: left out."""
    tree = ast.parse(MODULES[name].read_text())
    is_package = MODULES[name].name == "__init__.py"
    found: set[str] = set()

    def visit(body, top: bool) -> None:
        for node in body:
            if isinstance(node, ast.If) and _is_type_checking(node):
                continue
            if isinstance(node, ast.Import):
                found.update(a.name for a in node.names if a.name in MODULES)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative import
                    anchor = name.split(".") if is_package else name.split(".")[:-1]
                    anchor = anchor[:len(anchor) - node.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                for alias in node.names:
                    target = f"{base}.{alias.name}"
                    found.add(target if target in MODULES else base)
            if module_level_only and isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for field in ("body", "orelse", "finalbody", "handlers"):
                child = getattr(node, field, None)
                if isinstance(child, list) and child and not isinstance(node, ast.Module):
                    visit(child, False)
            if isinstance(node, ast.ClassDef):
                continue

    visit(tree.body, True)
    # a module's parent packages are imported before it anyway: no edge to them
    return {m for m in found if m in MODULES and m != name and not name.startswith(m + ".")}


def is_app(name: str) -> bool:
    return any(name == a or name.startswith(a + ".") for a in APPS)


def test_the_core_never_imports_the_apps():
    """Data flows one way: URDF -> model -> simulation -> metrics -> tuning -> views.

    Every import counts here, lazy ones inside functions too. The package's own __init__
    exposes write_animation lazily (a facade for users) and is the one exception.
    """
    offenders = []
    for name in MODULES:
        if is_app(name) or name == "taskspace_fsmc":
            continue
        offenders += [f"{name} imports {m}" for m in imports(name, False) if is_app(m)]
    assert not offenders, offenders


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def walk(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                walk(nxt)
        stack.pop()
        state[node] = 2

    for name in graph:
        if name not in state:
            walk(name)
    return cycles


def test_no_import_cycle():
    """Module-level imports form no cycle (a cycle makes import order matter)."""
    graph = {name: imports(name, True) for name in MODULES}
    assert not find_cycles(graph), find_cycles(graph)


def test_the_walker_sees_a_cycle():
    """The cycle test can fail: a run-time import of SimulationResult in metrics.py (it is
    imported for type checking only) would close metrics -> simulation -> ... -> metrics."""
    graph = {name: imports(name, True) for name in MODULES}
    assert "taskspace_fsmc.simulation" not in graph["taskspace_fsmc.metrics"]
    graph["taskspace_fsmc.metrics"].add("taskspace_fsmc.simulation")
    cycles = find_cycles(graph)
    assert any("taskspace_fsmc.metrics" in c and "taskspace_fsmc.simulation" in c
               for c in cycles), cycles


def _without_help_names(tree: ast.Module) -> ast.Module:
    """The module less the registry's list of names for --help (tests/test_cli_startup.py
    holds that list equal to CONTROLLERS)."""
    tree.body = [n for n in tree.body if not (
        isinstance(n, ast.AnnAssign | ast.Assign)
        and any(isinstance(t, ast.Name) and t.id in ("BUILT_IN_CONTROLLERS", "DEFAULT_CONTROLLER")
                for t in (n.targets if isinstance(n, ast.Assign) else [n.target])))]
    return tree


def test_controller_names_are_written_only_in_their_own_classes():
    """The registry is the only list: no other module spells a controller's name.

    paper/ is left out: its Steps are keyed smc, fsmc and ofsmc after the paper's text.
    """
    offenders = []
    for name, path in MODULES.items():
        if name.startswith("taskspace_fsmc.paper"):
            continue
        tree = ast.parse(path.read_text())
        literals = {n.value for n in ast.walk(_without_help_names(tree))
                    if isinstance(n, ast.Constant) and isinstance(n.value, str)}
        for cname, cls in CONTROLLERS.items():
            home = sys.modules[cls.__module__].__file__
            if cname in literals and Path(home).resolve() != path:
                offenders.append(f"{name} spells {cname!r}")
    assert not offenders, offenders
    assert {"smc", "fsmc", "bl-smc", "ct-pd"} <= set(CONTROLLERS)


class _SaturatedPD(TaskSpaceController):
    """A controller added at run time: computed-torque PD with a saturated error."""

    name = "test-saturated-pd"
    gains_class = PDGains

    @classmethod
    def default_gains(cls, model, q0, dt=1e-3, path=None, effort_limits=None):
        return PDGains(kp=np.full(model.n_axes, 400.0), kd=np.full(model.n_axes, 40.0))

    def task_force(self, terms, e, edot, ref):
        g = self.gains
        xddot = ref.xddot - g.kd * edot - g.kp * np.clip(e, -0.01, 0.01)
        F = terms.D_x @ xddot + terms.H_x
        return F, np.zeros_like(e), F


@pytest.fixture
def saturated_pd():
    register_controller(_SaturatedPD)
    try:
        yield _SaturatedPD
    finally:
        unregister_controller(_SaturatedPD.name)


def test_a_controller_added_at_run_time_runs_everywhere(saturated_pd, tmp_path, capsys):
    """Its own file and gains are all a new controller needs: simulate runs it on the Python
    engine (it has no compiled law) and the command line offers it."""
    robot = tf.load_robot("two_link")
    plant = robot.task_model()
    q0 = np.array(robot.home_q)
    gains = saturated_pd.default_gains(plant, q0)
    x0 = plant.measure(q0, np.zeros(2)).position[[0, 2]]
    ref = tf.Circle(x0 - [0.05, 0], 0.05, 4.0)
    result = tf.simulate(plant, saturated_pd(plant, gains), ref, q0=q0,
                         settings=tf.SimulationSettings(duration_s=1.0))
    assert result.engine == "python" and result.controller == saturated_pd.name
    assert np.abs(result.e[-100:]).max() < 1e-3  # m: the true model, so it tracks
    assert saturated_pd.name in build_parser().parse_args(
        ["simulate", "--controller", saturated_pd.name, "--out", "x"]).controller
    code = main(["simulate", "--controller", saturated_pd.name, "--duration", "1",
                 "--out", str(tmp_path / "run")])
    assert code == 0 and (tmp_path / "run" / "metrics.json").is_file()
    assert saturated_pd.name in capsys.readouterr().out


def test_registration_checks_the_class():
    class Nameless(_SaturatedPD):
        pass

    with pytest.raises(InvalidParameterError, match="name"):
        register_controller(Nameless)  # the name is its parent's, not its own

    class NoDefaults(TaskSpaceController):
        name = "test-no-defaults"
        gains_class = PDGains

        def task_force(self, terms, e, edot, ref):
            return e, e, e

    with pytest.raises(InvalidParameterError, match="default_gains"):
        register_controller(NoDefaults)
    with pytest.raises(InvalidParameterError, match="taken"):
        register_controller(type("Impostor", (_SaturatedPD,), {"name": "fsmc"}))


def _python(code: str, **env) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, **env}, timeout=120)


def test_importing_leaves_the_matplotlib_backend_alone():
    run = _python("import taskspace_fsmc, taskspace_fsmc.viz.figures, "
                  "taskspace_fsmc.viz.tuning_figures, taskspace_fsmc.paper.figures, matplotlib;"
                  "assert matplotlib.get_backend() == 'svg', matplotlib.get_backend()",
                  MPLBACKEND="svg")
    assert run.returncode == 0, run.stderr


def test_the_package_leaves_umask_and_root_logger_alone(tmp_path):
    """Every module imported, a file written: the umask and the root logger are untouched.

    The umask is read from /proc before and after, which does not change it."""
    code = f"""
import importlib, logging, os, pkgutil
import taskspace_fsmc
def umask():
    with open('/proc/self/status') as fh:
        return [l for l in fh if l.startswith('Umask:')][0].split()[1]
os.umask(0o027)
before = umask()
for m in pkgutil.walk_packages(taskspace_fsmc.__path__, 'taskspace_fsmc.'):
    importlib.import_module(m.name)
from taskspace_fsmc.io import atomic_write_text
atomic_write_text({str(tmp_path / 'x.txt')!r}, 'x')
root = logging.getLogger()
assert umask() == before == '0027', (umask(), before)
assert root.handlers == [] and root.level == logging.WARNING, (root.handlers, root.level)
print(oct(os.stat({str(tmp_path / 'x.txt')!r}).st_mode & 0o777))
"""
    if not Path("/proc/self/status").is_file():
        pytest.skip("needs Linux's /proc to read the umask without changing it")
    run = _python(code)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "0o640"  # 0666 less the umask 027


def test_tuning_caches_are_freed_with_their_objective():
    import gc

    from taskspace_fsmc.paper.scenario import PaperScenario, paper_rollout_spec
    from taskspace_fsmc.tuning import FSMCParameterization, TuningObjective, problem

    objective = TuningObjective(paper_rollout_spec(PaperScenario(), "challenging", 0.3),
                                FSMCParameterization(2))
    objective.models()
    key = objective.key
    assert key in problem._MODEL_CACHE
    del objective
    gc.collect()
    assert key not in problem._MODEL_CACHE


def test_metrics_keep_metres_and_radians_apart():
    """Position axes report in *_m keys, orientation axes in *_rad keys; a task without
    position axes has no MRSE in metres (null in JSON), not 0."""
    import dataclasses
    import json

    robot = tf.load_robot("two_link")
    plant = robot.task_model()
    q0 = np.array(robot.home_q)
    x0 = plant.measure(q0, np.zeros(2)).position[[0, 2]]
    controller = tf.FuzzySlidingModeController(
        plant, tf.FuzzySlidingModeController.default_gains(plant, q0))
    result = tf.simulate(plant, controller, tf.Circle(x0 - [0.05, 0], 0.05, 4.0), q0=q0,
                         settings=tf.SimulationSettings(duration_s=0.5))
    m = tf.compute_metrics(result, settling_window=0.2)
    assert m.position_axes == ["x", "z"] and m.max_abs_error_rad == []
    assert len(m.max_abs_error_m) == 2 and m.mrse_m is not None
    relabelled = dataclasses.replace(result, axes=("ry", "rz"))  # the same numbers as angles
    r = tf.compute_metrics(relabelled, settling_window=0.2)
    assert r.mrse_m is None and r.max_abs_error_m == [] and r.orientation_axes == ["ry", "rz"]
    assert r.max_abs_error_rad == m.max_abs_error_m
    assert r.mrse_orientation_rad == pytest.approx(m.mrse_m, rel=1e-15)
    document = json.loads(json.dumps(r.to_dict()))
    assert document["mrse_m"] is None and "chattering_index" in document["units"]
