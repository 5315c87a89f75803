"""Outputs are written atomically (issue #7 point 4).

A write that fails or is interrupted half-way leaves either no file or the old one under the
final name, and no temporary file; every file that ``simulate``, ``tune`` and ``reproduce``
write reaches its name by ``os.replace`` from a temporary file in the same folder.
"""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import numpy as np
import pytest

from taskspace_fsmc import io
from taskspace_fsmc.cli import main

PNG_END = b"IEND\xaeB`\x82"


class HalfWrite:
    """A file object that writes half of the data, then raises ``exc``."""

    def __init__(self, fh, exc):
        self.fh, self.exc = fh, exc

    def write(self, data):
        self.fh.write(data[: len(data) // 2])
        self.fh.flush()
        raise self.exc

    def __getattr__(self, name):
        return getattr(self.fh, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.fh.close()


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), OSError(errno.ENOSPC, "No space left")])
@pytest.mark.parametrize("old", [None, '{"old": true}\n'])
def test_a_failed_write_leaves_no_partial_file(tmp_path, monkeypatch, exc, old):
    target = tmp_path / "metrics.json"
    if old is not None:
        target.write_text(old)
    partial = []
    real_fdopen = os.fdopen

    def fdopen(fd, *args, **kwargs):
        fh = real_fdopen(fd, *args, **kwargs)
        partial.append(fh.name)
        return HalfWrite(fh, exc)

    monkeypatch.setattr(io.os, "fdopen", fdopen)
    with pytest.raises(type(exc)):
        io.atomic_write_json(target, {"mrse_m": [0.001] * 1000})
    assert partial, "the write did not go through a temporary file"
    if old is None:
        assert not target.exists()
    else:
        assert target.read_text() == old
    assert sorted(p.name for p in tmp_path.iterdir()) == (["metrics.json"] if old else [])


def test_an_interrupt_before_the_rename_leaves_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "report.html"
    target.write_text("<html>old</html>")

    def interrupted(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(io.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        io.atomic_write_text(target, "<html>" + "x" * 100_000)
    assert target.read_text() == "<html>old</html>"
    assert [p.name for p in tmp_path.iterdir()] == ["report.html"]


def test_an_interrupt_just_after_the_temporary_is_made_removes_it(tmp_path, monkeypatch):
    """A signal handler can raise right after the file is created, before the write starts
    (tempfile.mkstemp ran Python code there, outside the write's clean-up): still none left."""
    real_open = os.open

    def made_then_interrupted(path, flags, mode=0o777):
        os.close(real_open(path, flags, mode))
        raise KeyboardInterrupt

    monkeypatch.setattr(io.os, "open", made_then_interrupted)
    with pytest.raises(KeyboardInterrupt):
        io.atomic_write_text(tmp_path / "metrics.json", "{}")
    assert list(tmp_path.iterdir()) == []


def test_a_temporary_name_already_taken_is_left_alone(tmp_path, monkeypatch):
    monkeypatch.setattr(io.secrets, "token_hex", lambda n: "a" * (2 * n))
    theirs = tmp_path / ".metrics.json.aaaaaaaaaaaa.tmp"
    theirs.write_text("another writer's")
    with pytest.raises(FileExistsError):
        io.atomic_write_text(tmp_path / "metrics.json", "{}")
    assert theirs.read_text() == "another writer's"
    assert not (tmp_path / "metrics.json").exists()


@pytest.fixture(autouse=True)
def figures_in_this_process(monkeypatch):
    """Draw every figure in this process, as on a one-core machine, where the recorders
    below see each write; a forked drawing process (two or more cores) writes through the
    same io functions, and tests/test_viz_figures.py holds its PNGs equal to these."""
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0}, raising=False)


@pytest.fixture()
def renames(monkeypatch):
    """Record every os.replace(src, dst) the package makes."""
    calls: list[tuple[Path, Path]] = []
    real = os.replace

    def replace(src, dst, *args, **kwargs):
        calls.append((Path(src), Path(dst)))
        return real(src, dst, *args, **kwargs)

    monkeypatch.setattr(io.os, "replace", replace)
    return calls


def assert_all_renamed(out: Path, calls) -> None:
    """Every file under ``out`` arrived by a rename from a temporary file beside it."""
    written = {p for p in out.rglob("*") if p.is_file()}
    assert written, "nothing was written"
    by_dst = {dst: src for src, dst in calls}
    for path in written:
        assert path in by_dst, f"{path.name} was not written through taskspace_fsmc.io"
        src = by_dst[path]
        assert src.parent == path.parent and src.name.startswith(f".{path.name}.")
    assert not [p for p in written if p.name.endswith(".tmp")]


def test_simulate_writes_every_file_atomically(tmp_path, renames, capsys):
    out = tmp_path / "run"
    code = main(["simulate", "--duration", "0.5", "--out", str(out), "--html",
                 str(out / "run.html")])
    assert code == 0, capsys.readouterr().err
    assert {"metrics.json", "run.html", "trajectory.png"} <= {p.name for p in out.iterdir()}
    assert_all_renamed(out, renames)


def test_tune_writes_every_file_atomically(tmp_path, renames, capsys):
    out = tmp_path / "tune"
    code = main(["tune", "--budget", "8", "--population", "4", "--duration", "0.5",
                 "--workers", "1", "--no-progress", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    assert {"best_gains.json", "iterations.jsonl", "convergence.png", "tuning.json"} <= {
        p.name for p in out.iterdir()}
    assert_all_renamed(out, renames)


def test_reproduce_writes_every_file_atomically(tmp_path, renames, capsys):
    out = tmp_path / "paper"
    code = main(["reproduce", "--out", str(out), "--duration", "1.1", "--budget", "0"])
    assert code == 0, capsys.readouterr().err
    names = {p.name for p in out.iterdir()}
    assert {"metrics.json", "report.md", "report.html"} <= names
    assert any(n.endswith(".png") for n in names) and any(n.endswith(".html") for n in names
                                                          if n != "report.html")
    assert_all_renamed(out, renames)


def test_an_interrupted_simulate_leaves_only_complete_files(tmp_path, monkeypatch, capsys):
    """Ctrl-C during the third file: exit 130, the files written are whole, no temp files."""
    real, count = os.replace, []

    def replace(src, dst, *args, **kwargs):
        count.append(dst)
        if len(count) == 3:
            raise KeyboardInterrupt
        return real(src, dst, *args, **kwargs)

    monkeypatch.setattr(io.os, "replace", replace)
    out = tmp_path / "run"
    assert main(["simulate", "--duration", "0.5", "--out", str(out)]) == 130
    assert "interrupted" in capsys.readouterr().err
    files = sorted(out.iterdir())
    assert len(files) == 2 and Path(count[2]) not in files
    for path in files:
        data = path.read_bytes()
        if path.suffix == ".json":
            assert json.loads(data)["robot"] == "two_link"
        elif path.suffix == ".npz":
            assert np.load(path)["q"].shape == (501, 2)
        else:
            assert path.suffix == ".png" and data.endswith(PNG_END)


def test_writers_go_through_io():
    """No module but io.py opens a file for writing, or saves with a library's own writer."""
    import ast

    import taskspace_fsmc

    root = Path(taskspace_fsmc.__file__).parent
    offenders = []
    for path in sorted(root.rglob("*.py")):
        if path.name == "io.py" and path.parent == root:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Call):
                continue
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            owner = (func.value.id if isinstance(func, ast.Attribute)
                     and isinstance(func.value, ast.Name) else "")
            target = node.args[0] if node.args else None
            into_memory = isinstance(target, ast.Name) and target.id == "buf"
            if name in ("savefig", "savez", "savez_compressed"):  # only into memory buffers
                if not into_memory:
                    offenders.append(f"{path.relative_to(root)}:{node.lineno} {name}")
            elif (name in ("write_text", "write_bytes", "savetxt", "to_csv", "write_html",
                           "tofile")
                    or (owner == "json" and name == "dump") or (owner == "np" and name == "save")
                    or owner in ("shutil", "pickle")):
                offenders.append(f"{path.relative_to(root)}:{node.lineno} {owner}.{name}")
            if name == "open" and isinstance(node.func, ast.Name):
                modes = [a.value for a in node.args[1:2] if isinstance(a, ast.Constant)]
                modes += [k.value.value for k in node.keywords
                          if k.arg == "mode" and isinstance(k.value, ast.Constant)]
                if any(set(str(m)) & set("wax+") for m in modes):
                    offenders.append(f"{path.relative_to(root)}:{node.lineno} open")
    assert not offenders, offenders
    # and the viz writers use it
    for module in ("viz/figures.py", "paper/report.py", "viz/html_report.py",
                   "viz/animation.py", "experiment.py", "paper/reproduce.py", "tuning/run.py",
                   "tuning/checkpoint.py"):
        assert "from taskspace_fsmc.io import atomic_write_" in (root / module).read_text(), module
