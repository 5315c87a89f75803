"""Issue 16: nothing a user types crashes, hangs or eats the machine; no run outlives its command.

Every example of the issue is a row or a test here. CLI rows run ``main()`` in this process
(one line on stderr at the file-descriptor level, exit 2, no traceback, no partial output);
the process tests start the command line in a subprocess, send it signals, and look for its
worker processes and temporary files afterwards.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from cli_checks import assert_refused_in_one_line

import taskspace_fsmc as tf
from taskspace_fsmc.cli import main
from taskspace_fsmc.errors import (
    CheckpointCorruptError,
    FolderLockedError,
    InputTooLargeError,
    NonFiniteError,
    NonFiniteResultError,
    ResourceLimitError,
    WorkerTimeoutError,
)
from taskspace_fsmc.robots import ROBOTS_DIR, load_robot
from taskspace_fsmc.tuning.checkpoint import checkpoint_path, read_checkpoint
from taskspace_fsmc.tuning.executors import ProcessExecutor

TWO_LINK_URDF = (ROBOTS_DIR / "two_link" / "two_link.urdf").read_text()
GAINS = {"lam": [50, 100], "K": [100, 200], "A": [[90, 0], [0, 100]]}
#: the environment of the subprocesses: this checkout first, whatever the caller set
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(
    [str(Path(__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")])}
#: how long a dead parent's workers may take to notice (s): the poll is every 0.5 s
ORPHAN_DEADLINE_S = 20.0


def chain_urdf(joints: int) -> str:
    """A serial chain of ``joints`` revolute joints, 0.1 m and 1 kg per link."""
    links = "".join(
        f'<link name="l{i}"><inertial><mass value="1"/><origin xyz="0.1 0 0"/>'
        f'<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>'
        f'</link>' for i in range(joints + 1))
    chain = "".join(
        f'<joint name="j{i}" type="revolute"><parent link="l{i}"/><child link="l{i + 1}"/>'
        f'<origin xyz="0.1 0 0"/><axis xyz="0 0 1"/><limit effort="10" velocity="1" '
        f'lower="-3" upper="3"/></joint>' for i in range(joints))
    return f'<robot name="chain">{links}{chain}</robot>'


@pytest.fixture()
def files(tmp_path):
    """The hostile inputs the CLI table refers to."""
    (tmp_path / "chain1000.urdf").write_text(chain_urdf(1000))
    (tmp_path / "chain5000.urdf").write_text(chain_urdf(5000))
    (tmp_path / "nested.urdf").write_text('<robot name="r">' + "<a>" * 100_000
                                          + "</a>" * 100_000 + "</robot>")
    zero = TWO_LINK_URDF.replace('<mass value="10.0"/>', '<mass value="0"/>').replace(
        '<mass value="8.0"/>', '<mass value="0"/>')
    assert zero != TWO_LINK_URDF
    (tmp_path / "zero_mass.urdf").write_text(zero)
    (tmp_path / "huge_mass.urdf").write_text(
        TWO_LINK_URDF.replace('<mass value="10.0"/>', '<mass value="1e300"/>'))
    mesh = TWO_LINK_URDF.replace(
        '<link name="link1">',
        '<link name="link1"><visual><geometry><mesh filename="missing_mesh.stl"/></geometry>'
        '</visual>', 1)
    assert mesh != TWO_LINK_URDF
    (tmp_path / "missing_mesh.urdf").write_text(mesh)

    def write(name, data):
        (tmp_path / name).write_text(json.dumps(data))

    write("bool_gains.json", {"controller": "fsmc", "gains": {**GAINS, "lam": [True, 100]}})
    write("string_gains.json", {"controller": "fsmc", "gains": {**GAINS, "K": ["100", 200]}})
    write("null_gains.json", {"controller": "fsmc", "gains": None})
    write("null_gain.json", {"controller": "fsmc", "gains": {**GAINS, "gamma1": None}})
    write("null_uncertainty.json", {"model": {"mass_scale": None}})
    (tmp_path / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    (tmp_path / "latin1.json").write_bytes(b'{"lam": [1, 1], "K": [1, 1], "A": [1, 1], '
                                           b'"x\xe9": 1}')
    digits = "9" * 400
    (tmp_path / "digits_gains.json").write_text(
        '{"lam": [' + digits + ', 1], "K": [1, 1], "A": [1, 1]}')
    (tmp_path / "digits_uncertainty.json").write_text(
        '{"model": {"mass_scale": ' + digits + '}}')
    (tmp_path / "a_file").write_text("not a folder")
    return tmp_path


#: argv, fragments of the one line on stderr. "{d}" is the files folder.
CLI_CASES = {
    # 1. bounded resources, checked before the work
    "1000-joint URDF": (["inspect", "--robot", "{d}/chain1000.urdf", "--q", "0"],
                        ["InputTooLargeError", "1000 moving joints", "limit of 100"]),
    "5000-joint URDF": (["simulate", "--robot", "{d}/chain5000.urdf", "--out", "{d}/o"],
                        ["InputTooLargeError", "5000 moving joints", "limit of 100"]),
    "duration 1e9": (["simulate", "--duration", "1e9", "--out", "{d}/o"],
                     ["ResourceLimitError", "1e+12 control steps", "limit of 2,000,000"]),
    "dt 1e-9": (["simulate", "--dt", "1e-9", "--out", "{d}/o"],
                ["ResourceLimitError", "6e+09 control steps"]),
    "dt 1e-9 short": (["simulate", "--dt", "1e-9", "--duration", "0.01", "--out", "{d}/o"],
                      ["ResourceLimitError", "1e+07 control steps"]),
    "max-memory": (["simulate", "--max-memory", "1M", "--out", "{d}/o"],
                   ["ResourceLimitError", "would need about", "more than --max-memory (1 MB)"]),
    "max-memory text": (["simulate", "--max-memory", "lots", "--out", "{d}/o"],
                        ["--max-memory must be a size like 512M"]),
    "population 100000": (["tune", "--population", "100000", "--budget", "5", "--out",
                           "{d}/o"], ["ResourceLimitError", "population 100000",
                                      "GB of memory, more than"]),
    "samples 100000": (["tune", "--samples", "100000", "--budget", "5", "--out", "{d}/o"],
                       ["ResourceLimitError", "100000 plant sample(s)", "lower --population"]),
    "gains /dev/zero": (["simulate", "--gains", "/dev/zero", "--out", "{d}/o"],
                        ["cannot read gains file /dev/zero", "not a regular file"]),
    "uncertainty /dev/zero": (["simulate", "--uncertainty", "/dev/zero", "--out", "{d}/o"],
                              ["cannot read uncertainty file", "not a regular file"]),
    "nested XML": (["inspect", "--robot", "{d}/nested.urdf", "--q", "0"],
                   ["InputTooLargeError", "nest deeper than 64 levels"]),
    "nested JSON": (["simulate", "--gains", "{d}/deep.json", "--out", "{d}/o"],
                    ["InputTooLargeError", "nests deeper than 32 levels"]),
    # 4. tracebacks on ordinary input
    "frame that does not move": (["simulate", "--frame", "base_link", "--out", "{d}/o"],
                                 ["frame 'base_link' is fixed to the world", "link2"]),
    "frame that does not move (inspect)": (
        ["inspect", "--robot", "two_link", "--frame", "base_link", "--q", "0,1"],
        ["fixed to the world"]),
    "zero masses": (["simulate", "--robot", "{d}/zero_mass.urdf", "--q0", "0.3,1.2",
                     "--out", "{d}/o"], ["UrdfError", "joint-space inertia is singular",
                                         "'joint1'", "mass > 0"]),
    "1e300 mass": (["inspect", "--robot", "{d}/huge_mass.urdf", "--q", "0.3,1"],
                   ["UrdfError", "line 19", "1e300", "limit of 1e+09 kg"]),
    "missing mesh with --html": (["simulate", "--robot", "{d}/missing_mesh.urdf", "--q0",
                                  "0.3,1.2", "--duration", "0.5", "--html", "{d}/o/a.html",
                                  "--out", "{d}/o"],
                                 ["--html cannot draw", "missing_mesh.stl", "leave out --html"]),
    "--out is a file": (["simulate", "--out", "{d}/a_file"],
                        ["OutputFolderError", "is a file, not a folder"]),
    "tune --out is a file": (["tune", "--out", "{d}/a_file", "--budget", "8"],
                             ["OutputFolderError", "is a file, not a folder"]),
    "reproduce --out is a file": (["reproduce", "--out", "{d}/a_file", "--budget", "0"],
                                  ["OutputFolderError", "is a file, not a folder"]),
    "missing TLS file": (["tune", "--dask-scheduler", "tls://127.0.0.1:1", "--tls-ca",
                          "{d}/nope.pem", "--tls-cert", "{d}/nope.pem", "--out", "{d}/o"],
                         ["cannot read --tls-ca file", "nope.pem", "No such file"]),
    "non-UTF-8 gains": (["simulate", "--gains", "{d}/latin1.json", "--out", "{d}/o"],
                        ["is not UTF-8", "latin1.json"]),
    "400-digit gain": (["simulate", "--controller", "fsmc", "--gains", "{d}/digits_gains.json",
                        "--out", "{d}/o"], ["lam must be a number", "(|x| < 1.8e308)"]),
    "400-digit uncertainty": (["simulate", "--uncertainty", "{d}/digits_uncertainty.json",
                               "--out", "{d}/o"], ["mass_scale must be a number", "9999"]),
    # silent acceptance
    "inspect qd 1e200": (["inspect", "--robot", "two_link", "--q", "0.3,1", "--qd",
                          "1e200,1e200"], ["NonFiniteResultError", "h, H_x", "not finite"]),
    "boolean gains": (["simulate", "--gains", "{d}/bool_gains.json", "--out", "{d}/o"],
                      ["lam must be a number or an array of numbers", "no booleans"]),
    "string gains": (["simulate", "--gains", "{d}/string_gains.json", "--out", "{d}/o"],
                     ["K must be a number or an array of numbers", "'100'"]),
    "gains null": (["simulate", "--gains", "{d}/null_gains.json", "--out", "{d}/o"],
                   ["gains is null", "null is not a default"]),
    "one gain null": (["simulate", "--gains", "{d}/null_gain.json", "--out", "{d}/o"],
                      ["gains.gamma1 is null"]),
    "uncertainty null": (["simulate", "--uncertainty", "{d}/null_uncertainty.json", "--out",
                          "{d}/o"], ["model.mass_scale is null"]),
    "local-dask 0": (["tune", "--local-dask", "0", "--out", "{d}/o"],
                     ["--local-dask", "expected a whole number >= 1, got 0"]),
    "workers 0": (["tune", "--workers", "0", "--out", "{d}/o"],
                  ["--workers", "expected a whole number >= 1, got 0"]),
    "reproduce workers 0": (["reproduce", "--workers", "0", "--out", "{d}/o"],
                            ["--workers", ">= 1, got 0"]),
    "population 0": (["tune", "--population", "0", "--out", "{d}/o"],
                     ["--population", ">= 4, got 0"]),
    "samples -1": (["tune", "--samples", "-1", "--out", "{d}/o"], ["--samples", ">= 0"]),
    "tls-key without scheduler": (["tune", "--tls-key", "{d}/k.pem", "--out", "{d}/o"],
                                  ["--tls-key need --dask-scheduler tls://"]),
    "tls-key without cert": (["tune", "--dask-scheduler", "tls://127.0.0.1:1", "--tls-key",
                              "{d}/k.pem", "--out", "{d}/o"], ["--tls-key needs --tls-cert"]),
    "overwrite with resume": (["tune", "--resume", "{d}", "--overwrite"],
                              ["--overwrite starts a new run", "--resume"]),
    "torque-weight 1e308": (["tune", "--torque-weight", "1e308", "--budget", "8", "--out",
                             "{d}/o"], ["--torque-weight must be a number in [0, 1e12]",
                                        "1e+308"]),
    "torque-weight nan": (["tune", "--torque-weight", "nan", "--out", "{d}/o"],
                          ["--torque-weight must be a number in [0, 1e12]", "nan"]),
    "worker-timeout 0": (["tune", "--worker-timeout", "0", "--out", "{d}/o"],
                         ["--worker-timeout", "finite number of seconds > 0"]),
}


@pytest.mark.parametrize("case", list(CLI_CASES))
def test_cli_refuses_in_one_line(case, files, capfd):
    argv, fragments = CLI_CASES[case]
    code = main([a.replace("{d}", str(files)) for a in argv])
    out, err = capfd.readouterr()
    assert_refused_in_one_line(code, out, err, fragments)
    # refused before the work: no output folder was left behind, not even an empty one
    assert not (files / "o").exists(), sorted(p.name for p in (files / "o").iterdir())


def test_unreachable_scheduler_is_one_line(tmp_path, capfd):
    # port 1 on the loopback: nothing listens; refused within the connect timeout (10 s)
    code = main(["tune", "--dask-scheduler", "tcp://127.0.0.1:1", "--budget", "8",
                 "--population", "4", "--duration", "0.5", "--no-progress",
                 "--out", str(tmp_path / "o")])
    err = capfd.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) >= 1
    last = err.strip().splitlines()[-1]
    assert "DaskConnectionError" in last and "tcp://127.0.0.1:1" in last, err
    assert not (tmp_path / "o" / "best_gains.json").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_out_is_refused_before_the_run(tmp_path, capfd):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        assert main(["simulate", "--out", str(folder)]) == 2
    finally:
        folder.chmod(0o755)
    err = capfd.readouterr().err
    assert "OutputFolderError" in err and "cannot be written" in err
    assert list(folder.iterdir()) == []


def test_mesh_is_checked_before_metrics_json(files):
    # the row above checks the message; here, that nothing at all was written
    assert main(["simulate", "--robot", str(files / "missing_mesh.urdf"), "--q0", "0.3,1.2",
                 "--duration", "0.5", "--html", str(files / "out" / "a.html"), "--out",
                 str(files / "out")]) == 2
    assert not (files / "out").exists()


# -- the API and the controllers --------------------------------------------------------------
def _controller():
    plant = load_robot("two_link").task_model()
    ctrl = tf.FuzzySlidingModeController(plant, tf.FSMCGains(**GAINS))
    q, qd = np.array([0.3, 1.2]), np.zeros(2)
    ref = tf.Circle(plant.position(q) - [0.1, 0.0], 0.1, 4.0).sample(0.0)
    return plant, ctrl, q, qd, ref


def test_controller_refuses_non_finite_inputs():
    plant, ctrl, q, qd, ref = _controller()
    ctrl.compute(q, qd, plant.measure(q, qd), ref)  # finite: fine
    with pytest.raises(NonFiniteError, match="qd must be finite"):
        ctrl.compute(q, np.array([0.0, np.inf]), plant.measure(q, qd), ref)
    m = plant.measure(q, qd)
    bad = type(m)(np.array([np.nan, 0.0, 0.0]), m.rotation, m.velocity)
    with pytest.raises(NonFiniteError, match="measurement.position must be finite"):
        ctrl.compute(q, qd, bad, ref)
    assert issubclass(NonFiniteError, ValueError)


def test_model_terms_that_overflow_raise_a_named_error():
    plant = load_robot("two_link").task_model()
    with pytest.raises(NonFiniteResultError, match="not finite"):
        plant.evaluate(np.array([0.3, 1.0]), np.array([1e200, 1e200]))
    assert issubclass(NonFiniteResultError, FloatingPointError)


@pytest.mark.parametrize("value", [[True, 100], ["100", 200], "100", [None, 1], True])
def test_gains_are_numbers_not_booleans_nor_strings(value):
    with pytest.raises(tf.InvalidParameterError, match="must be a number"):
        tf.FSMCGains(**{**GAINS, "K": value})


def test_validation_refuses_bools_and_huge_integers():
    from taskspace_fsmc.validation import floats, number

    with pytest.raises(tf.InvalidParameterError, match="no booleans"):
        floats("x", [[1.0, True]])
    with pytest.raises(tf.InvalidParameterError, match=r"\|x\| < 1.8e308"):
        number("x", 10 ** 400)
    assert floats("x", [[1, 2]]).tolist() == [[1.0, 2.0]]


# -- corrupt state ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished small tune run (its checkpoint and tune_command.json are mutated below)."""
    out = tmp_path_factory.mktemp("run")
    assert main(["tune", "--budget", "8", "--population", "4", "--duration", "0.5",
                 "--no-progress", "--out", str(out)]) == 0
    return out


def _copy_run(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for name in ("checkpoint.npz", "tune_command.json"):
        (dst / name).write_bytes((src / name).read_bytes())
    return dst


def _rewrite_npz(path: Path, edit) -> None:
    """Rewrite the checkpoint with ``edit(members)`` applied to its {name: bytes}."""
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    edit(members)
    with zipfile.ZipFile(path, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)


def _header_member(header: dict) -> bytes:
    import io

    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.frombuffer(json.dumps(header).encode(), dtype=np.uint8))
    return buf.getvalue()


def _header(folder: Path) -> dict:
    with np.load(checkpoint_path(folder)) as data:
        return json.loads(bytes(data["header"]).decode())


def _zero_bytes(d):
    checkpoint_path(d).write_bytes(b"")


def _missing_keys(d):
    header = {k: v for k, v in _header(d).items() if k not in ("failures", "iterations")}
    _rewrite_npz(checkpoint_path(d), lambda m: m.update({"header.npy": _header_member(header)}))


def _wrong_types(d):
    header = {**_header(d), "nfev": "eight", "finished": "yes"}
    _rewrite_npz(checkpoint_path(d), lambda m: m.update({"header.npy": _header_member(header)}))


def _declares_119_gib(d):
    # a .npy header declaring a (2**34, 1)-float64 X (128 GiB, 119 GiB of it beyond 8 GiB)
    def edit(m):
        head = np.lib.format.header_data_from_array_1_0(np.zeros((1, 1)))
        head["shape"] = (16_000_000_000, 1)
        import io

        buf = io.BytesIO()
        np.lib.format.write_array_header_1_0(buf, head)
        m["X.npy"] = buf.getvalue() + b"\0" * 64

    _rewrite_npz(checkpoint_path(d), edit)


def _truncated(d):
    data = checkpoint_path(d).read_bytes()
    checkpoint_path(d).write_bytes(data[: len(data) // 2])


CHECKPOINT_DAMAGE = {"0 bytes": _zero_bytes, "missing keys": _missing_keys,
                     "wrong types": _wrong_types, "119 GiB member": _declares_119_gib,
                     "truncated": _truncated}


@pytest.mark.parametrize("damage", list(CHECKPOINT_DAMAGE))
def test_a_damaged_checkpoint_is_one_line(damage, finished_run, tmp_path, capfd):
    folder = _copy_run(finished_run, tmp_path / "run")
    CHECKPOINT_DAMAGE[damage](folder)
    with pytest.raises(CheckpointCorruptError):
        read_checkpoint(folder)
    assert main(["tune", "--resume", str(folder), "--no-progress"]) == 2
    err = capfd.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "CheckpointCorruptError" in err and "not a readable tuning checkpoint" in err


COMMAND_DAMAGE = {
    "budget a string": lambda c: c["settings"].update(budget="200"),
    "budget a bool": lambda c: c["settings"].update(budget=True),
    "seed null": lambda c: c["settings"].update(seed=None),
    "resume null": lambda c: c.update(resume=None),
    "settings a list": lambda c: c.update(settings=[1, 2]),
    "unknown setting": lambda c: c["settings"].update(resume=None),
    "workers 0": lambda c: c["executor"].update(workers=0),
}


@pytest.mark.parametrize("damage", list(COMMAND_DAMAGE))
def test_a_damaged_tune_command_is_one_line(damage, finished_run, tmp_path, capfd):
    folder = _copy_run(finished_run, tmp_path / "run")
    path = folder / "tune_command.json"
    command = json.loads(path.read_text())
    COMMAND_DAMAGE[damage](command)
    path.write_text(json.dumps(command))
    before = checkpoint_path(folder).read_bytes()
    assert main(["tune", "--resume", str(folder), "--no-progress"]) == 2
    err = capfd.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "CheckpointCorruptError" in err and "not a valid tune command file" in err, err
    # nothing started over the checkpoint
    assert checkpoint_path(folder).read_bytes() == before
    assert not (folder / "best_gains.json").exists()


# -- processes: signals, orphans, debris, timeouts --------------------------------------------
#: the command line with a pause per batch, so that a run is still going when signalled
#: (patched where the tuning loop looks it up: tuning/run.py imports it by name)
SLOW_CLI = ("import sys, time; import taskspace_fsmc.tuning.run as t; live = t.safe_evaluations; "
            "t.safe_evaluations = lambda *a, **k: (time.sleep(0.2), live(*a, **k))[1]; "
            "from taskspace_fsmc.cli import main; sys.exit(main(sys.argv[1:]))")
TUNE = ["tune", "--budget", "400", "--population", "8", "--duration", "1", "--no-progress"]


def descendants(pid: int) -> list[int]:
    """The pids of every process below ``pid`` (ps, not psutil: no new dependency)."""
    rows = subprocess.run(["ps", "-eo", "pid=,ppid="], capture_output=True, text=True).stdout
    pairs = [tuple(map(int, r.split())) for r in rows.strip().splitlines()]
    found, todo = [], [pid]
    while todo:
        parent = todo.pop()
        kids = [c for c, pp in pairs if pp == parent]
        found += kids
        todo += kids
    return found


def alive(pids: list[int]) -> list[int]:
    out = []
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as fh:
                if fh.read().split(") ")[-1].split()[0] != "Z":  # zombies have ended
                    out.append(pid)
        except OSError:
            pass
    return out


def wait_gone(pids: list[int], deadline_s: float = ORPHAN_DEADLINE_S) -> list[int]:
    end = time.monotonic() + deadline_s
    while alive(pids) and time.monotonic() < end:
        time.sleep(0.1)
    return alive(pids)


def start_tune(out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", SLOW_CLI, *TUNE, *extra, "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)


def wait_for_checkpoint(proc: subprocess.Popen, out: Path, timeout_s: float = 120) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and proc.poll() is None:
        if checkpoint_path(out).is_file():
            return
        time.sleep(0.02)
    raise AssertionError(f"no checkpoint before the run ended: {proc.communicate()}")


def temporaries(folder: Path) -> list[str]:
    """The .tmp files in ``folder`` (none if it is gone: a failed command removes the folder
    it created when nothing else was written there)."""
    if not folder.is_dir():
        return []
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_sigterm_and_sighup_are_handled_as_ctrl_c(sig, tmp_path):
    out = tmp_path / "run"
    proc = start_tune(out, "--workers", "2")
    wait_for_checkpoint(proc, out)
    workers = descendants(proc.pid)
    assert len(workers) >= 2, workers
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err
    saved = read_checkpoint(out)
    last = err.strip().splitlines()[-1]
    assert last == (f"taskspace-fsmc: interrupted by {signal.Signals(sig).name}; {saved.nfev} "
                    f"evaluations are saved in {checkpoint_path(out)}; continue with: "
                    f"taskspace-fsmc tune --resume {out}")
    assert wait_gone(workers) == []
    assert temporaries(out) == []


def test_kill_9_leaves_no_worker_and_the_next_run_removes_the_debris(tmp_path, capfd):
    out = tmp_path / "run"
    proc = start_tune(out, "--workers", "2")
    wait_for_checkpoint(proc, out)
    workers = descendants(proc.pid)
    assert len(workers) >= 2, workers
    proc.kill()
    proc.communicate(timeout=60)
    assert wait_gone(workers) == [], "pool workers outlived their killed parent"
    # what a kill -9 in the middle of an atomic write leaves: a temporary beside the target
    (out / ".checkpoint.npz.abcd1234.tmp").write_bytes(b"half")
    (out / ".best_gains.json.x_y_z_12.tmp").write_bytes(b"{")
    (out / "keep.tmp").write_text("not ours")  # another name pattern: left alone
    saved = read_checkpoint(out)
    assert main(["tune", "--resume", str(out), "--no-progress", "--budget", "400"]) == 0
    assert temporaries(out) == ["keep.tmp"]
    assert f"{saved.nfev} replayed" in capfd.readouterr().out


def test_sigterm_during_a_write_of_simulate_leaves_no_temporary(tmp_path):
    # every fsync sleeps, so the signal lands while a temporary file exists
    script = ("import os, sys, time; real = os.fsync; "
              "os.fsync = lambda fd: (time.sleep(0.3), real(fd))[1]; "
              "from taskspace_fsmc.cli import main; sys.exit(main(sys.argv[1:]))")
    out = tmp_path / "sim"
    proc = subprocess.Popen([sys.executable, "-c", script, "simulate", "--duration", "1",
                             "--out", str(out)], stderr=subprocess.PIPE, text=True, env=ENV)
    end = time.monotonic() + 120
    while time.monotonic() < end and proc.poll() is None:
        if out.is_dir() and temporaries(out):
            break
        time.sleep(0.005)
    assert proc.poll() is None, "simulate ended before a temporary file was seen"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == "taskspace-fsmc: interrupted by SIGTERM"
    assert "Traceback" not in err
    assert temporaries(out) == []


def test_a_second_writer_and_a_live_resume_are_refused_naming_the_holder(tmp_path, capfd):
    out = tmp_path / "run"
    proc = start_tune(out)
    try:
        wait_for_checkpoint(proc, out)
        for argv in ([*TUNE, "--out", str(out)], ["tune", "--resume", str(out)],
                     ["simulate", "--out", str(out)], ["reproduce", "--budget", "0",
                                                       "--out", str(out)]):
            assert main(argv) == 2
            err = capfd.readouterr().err
            assert len(err.strip().splitlines()) == 1, err
            assert "FolderLockedError" in err and f"in use by process {proc.pid} (" in err, err
            assert proc.poll() is None
    finally:
        proc.kill()
        proc.communicate(timeout=60)
    # the kernel dropped the lock with the process: the folder may be used again
    from taskspace_fsmc.outdir import OutputFolder

    with OutputFolder(out):
        pass
    with OutputFolder(out), pytest.raises(FolderLockedError) as info:
        with OutputFolder(out):
            pass
    assert info.value.pid == os.getpid()


def _stop_once(item):
    """A job that stops its own worker process (SIGSTOP) the first time it runs anywhere."""
    marker, x = item
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return x * x
    os.kill(os.getpid(), signal.SIGSTOP)
    return x * x


def test_a_stopped_worker_is_timed_out_replaced_and_its_items_rerun(tmp_path):
    marker = str(tmp_path / "stopped")
    executor = ProcessExecutor(2, timeout_s=3.0)
    try:
        got = executor.map(_stop_once, [(marker, x) for x in range(6)])
    finally:
        executor.close()
    assert got == [x * x for x in range(6)]
    assert executor.timeouts == 1 and executor.restarts == 1


def _stop_always(x):
    os.kill(os.getpid(), signal.SIGSTOP)
    return x


def test_workers_that_never_answer_end_in_a_named_error():
    executor = ProcessExecutor(1, max_restarts=1, timeout_s=2.0)
    try:
        with pytest.raises(WorkerTimeoutError, match="no worker process answered for 2 s"):
            executor.map(_stop_always, [1])
    finally:
        executor.terminate()


ORPHAN_SCRIPTS = {
    "process pool": """
import time
from taskspace_fsmc.tuning.executors import ProcessExecutor
ex = ProcessExecutor(2)
ex.map(abs, [-1, -2, -3, -4])
print(" ".join(str(p) for p in ex.pool._processes), flush=True)
time.sleep(600)
""",
    "local dask": """
import os, time
from taskspace_fsmc.tuning.executors import DaskExecutor
ex = DaskExecutor(None, 2)
ex.map(abs, [-1, -2, -3, -4])
print(" ".join(str(p) for p in ex.client.run(os.getpid).values()), flush=True)
time.sleep(600)
"""}


@pytest.mark.parametrize("kind", list(ORPHAN_SCRIPTS))
def test_workers_end_when_their_parent_is_killed(kind):
    if kind == "local dask":
        pytest.importorskip("distributed")
    proc = subprocess.Popen([sys.executable, "-c", ORPHAN_SCRIPTS[kind]],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=ENV)
    workers = [int(p) for p in proc.stdout.readline().split()]
    assert len(workers) == 2 and alive(workers) == workers
    proc.kill()
    proc.wait(timeout=30)
    assert wait_gone(workers) == [], f"{kind} workers outlived their killed parent"


def test_ctrl_c_with_a_local_dask_cluster_prints_one_line(tmp_path):
    pytest.importorskip("distributed")
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", SLOW_CLI, *TUNE, "--local-dask", "2",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=ENV, start_new_session=True)
    wait_for_checkpoint(proc, out, timeout_s=300)
    workers = descendants(proc.pid)
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole group
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    after = err[err.index("tuning fsmc with samba"):].strip().splitlines()[1:]
    saved = read_checkpoint(out)
    assert after == [f"taskspace-fsmc: interrupted; {saved.nfev} evaluations are saved in "
                     f"{checkpoint_path(out)}; continue with: taskspace-fsmc tune --resume "
                     f"{out}"], err
    assert wait_gone(workers) == []


def test_termination_handlers_are_restored_after_main():
    before = signal.getsignal(signal.SIGTERM)
    main(["inspect", "--robot", "two_link", "--q", "0.3,1"])
    assert signal.getsignal(signal.SIGTERM) is before


def test_memory_estimates_refuse_before_allocating():
    from taskspace_fsmc import resources

    resources.set_memory_limit(1 << 20)
    try:
        with pytest.raises(ResourceLimitError, match=r"more than --max-memory \(1 MB\)"):
            resources.check_simulation(10.0, 1e-3, 6, 6, 3)
    finally:
        resources.set_memory_limit(None)
    # 6 joints, 3 axes, 10,000 steps: 3 copies x 10,001 rows x 67 floats = 16.1 MB
    assert resources.simulation_bytes(10_000, 6, 6, 3) == 3 * 8 * 10_001 * 67
    assert issubclass(ResourceLimitError, MemoryError)
    assert issubclass(InputTooLargeError, ResourceLimitError)


def test_a_run_whose_every_rollout_failed_writes_no_best_gains(tmp_path, monkeypatch, capfd):
    # what --torque-weight 1e308 did before its range was checked: every cost overflowed
    from taskspace_fsmc.tuning import run as tuning_run
    from taskspace_fsmc.tuning.problem import penalise_invalid

    def overflowing(objective, X, threads=None):
        return [penalise_invalid(tf.tuning.Evaluation(float("inf"), None, None, None))
                for _ in X]

    monkeypatch.setattr(tuning_run, "safe_evaluations", overflowing)
    out = tmp_path / "o"
    assert main(["tune", "--budget", "8", "--population", "4", "--duration", "0.3",
                 "--no-progress", "--out", str(out)]) == 2
    last = capfd.readouterr().err.strip().splitlines()[-1]
    assert "AllEvaluationsFailedError" in last and "all 8 rollouts failed" in last, last
    assert "cost was inf" in last
    assert not (out / "best_gains.json").exists()


# A command whose interruption escapes an exec() of a string (as SciPy's import does, so
# Ctrl-C while SciPy loads) and is then handled; with and without the fix of lifecycle.py.
EXEC_INTERRUPT = """
import sys
from taskspace_fsmc import cli, lifecycle
if sys.argv[1] == "unfixed":
    lifecycle.forget_handled_interrupt = lambda: None
def interrupted_inside_exec(args):
    exec("raise KeyboardInterrupt")
cli.COMMANDS["inspect"] = interrupted_inside_exec
sys.exit(cli.main(["inspect", "--robot", "two_link", "--q", "0.1,0.2"]))
"""


def test_an_interrupt_handled_after_an_exec_exits_130_not_by_sigint(tmp_path):
    """CPython marks a KeyboardInterrupt that left an exec() of a string as unhandled and
    then ends the process by SIGINT (-2) even though the CLI handled it; the CLI clears that
    mark, so the status is its own 130. The unfixed run shows the test can fail."""
    script = tmp_path / "exec_interrupt.py"
    script.write_text(EXEC_INTERRUPT)
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    codes = {}
    for mode in ("fixed", "unfixed"):
        done = subprocess.run([sys.executable, "-m", "exec_interrupt", mode], env=env,
                              capture_output=True, text=True, timeout=120)
        codes[mode] = done.returncode
        assert done.stderr.strip().splitlines()[-1] == "taskspace-fsmc: interrupted"
    assert codes == {"fixed": 130, "unfixed": -signal.SIGINT}, codes
