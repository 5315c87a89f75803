"""The fuzz suite of issue 16: generated hostile input, each case in a limited subprocess.

Four families, each a hypothesis test with a modest, derandomized number of examples (the
whole suite stays within a few minutes on two cores):

- **CLI arguments**: a command with one to three options drawn from hostile values (NaN,
  infinities, 1e308, zero and negative counts, text for numbers, /dev/zero, missing files,
  folders for files and files for folders, options without the option they need);
- **URDF mutations**: the two-link URDF with spans deleted, numbers replaced, elements nested
  or duplicated, bytes that are not UTF-8, truncation; read by ``inspect``;
- **checkpoint mutations**: a finished tuning run whose checkpoint.npz has bytes flipped or
  cut, or whose checkpoint header or tune_command.json has a value replaced; ``tune --resume``;
- **signals at random moments**: SIGINT, SIGTERM or SIGHUP after a random delay into
  ``tune`` (serial or two worker processes) or ``simulate``, counted from when the command
  has installed its handlers (before that, the interpreter is still starting and its default
  dispositions apply).

Every case runs ``python -m taskspace_fsmc.cli`` in a new session under an address-space
limit (``resource.setrlimit(RLIMIT_AS)``, LIMIT_AS_BYTES) and a wall-clock limit
(CASE_TIMEOUT_S), and must end with: exit status 0 or 2 (128 + the signal for the signal
family); on 2, exactly one line on stderr and no traceback; no process of its session left;
no ``.tmp`` file left; no output file partially written (every JSON output parses).
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from taskspace_fsmc.robots import ROBOTS_DIR

#: runs in CI (make test runs everything); -m 'not slow' leaves it out locally
pytestmark = pytest.mark.slow
#: per case: the address space (pinocchio, numpy and the kernel's threads map about 1.5 GB)
LIMIT_AS_BYTES = 6 << 30
#: per case: the wall-clock limit (s); generous for a loaded 2-core machine, never asserted
CASE_TIMEOUT_S = 300
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(
    [str(Path(__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")])}
TWO_LINK_URDF = (ROBOTS_DIR / "two_link" / "two_link.urdf").read_text()
FUZZ = settings(derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow, HealthCheck.data_too_large])
#: examples per family (the closing note of issue 16 reports these)
EXAMPLES = {"cli": 16, "urdf": 14, "checkpoint": 12, "signals": 10}
#: what each family saw: exit statuses (a finding would fail the test and be shrunk)
SEEN: dict[str, list] = {family: [] for family in EXAMPLES}


def _limits() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (LIMIT_AS_BYTES, LIMIT_AS_BYTES))


def session_processes(sid: int) -> list[int]:
    rows = subprocess.run(["ps", "-eo", "pid=,sid=,stat="], capture_output=True,
                          text=True).stdout
    return [int(p) for p, s, stat in (r.split() for r in rows.strip().splitlines())
            if int(s) == sid and not stat.startswith("Z")]


def wait_session_empty(sid: int, deadline_s: float = 20.0) -> list[int]:
    """Processes of the case's session still alive after ``deadline_s`` (workers poll their
    parent every 0.5 s)."""
    end = time.monotonic() + deadline_s
    while session_processes(sid) and time.monotonic() < end:
        time.sleep(0.1)
    left = session_processes(sid)
    for pid in left:  # do not leave them to the next case
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    return left


def start(argv: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "taskspace_fsmc.cli", *argv], cwd=cwd,
                            env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, errors="replace", preexec_fn=_limits,
                            start_new_session=True)


def finish(proc: subprocess.Popen) -> tuple[int, str]:
    try:
        _, err = proc.communicate(timeout=CASE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        _, err = proc.communicate()
        raise AssertionError(f"the case hung for {CASE_TIMEOUT_S} s: {proc.args}") from None
    return proc.returncode, err


def check_folder(root: Path) -> None:
    """No temporary left, every JSON output complete."""
    tmps = [p for p in root.rglob("*.tmp")]
    assert tmps == [], tmps
    for path in root.rglob("*.json"):
        if path.parent.name != "inputs":
            json.loads(path.read_text())  # raises on a half-written file


def check_case(family: str, proc: subprocess.Popen, root: Path, allowed: set[int],
               out: Path | None = None) -> tuple[int, str]:
    code, err = finish(proc)
    SEEN[family].append(code)
    lines = err.strip().splitlines()
    assert code in allowed, (proc.args, code, err[-3000:])
    assert "Traceback" not in err, (proc.args, err[-3000:])
    if code == 2:
        assert len(lines) == 1 or all(
            ln.startswith(("evaluating the stability", "tuning with", "resuming with",
                           "taskspace-fsmc: note:"))
            for ln in lines[:-1]), (proc.args, err)  # progress lines and notes, then the error
    assert wait_session_empty(proc.pid) == [], f"processes left by {proc.args}"
    check_folder(root)
    if code != 0 and out is not None and out.is_dir():
        assert not (out / "metrics.json").exists() or code > 128, sorted(out.iterdir())
    return code, err


# -- family 1: CLI arguments ------------------------------------------------------------------
NUMBERS = ["nan", "inf", "-inf", "-1", "0", "1e308", "1e-320", "abc", "", "1e9", "0x10",
           "1_000", "--", "1e-9", "3"]
COUNTS = ["0", "-3", "1.5", "abc", "1e9", "", "2"]
#: counts whose large values only the memory estimate stops (no long valid runs)
BIG = ["0", "-3", "abc", "100000", "10000000"]
PATHS = ["/dev/zero", "/nonexistent/x.json", "{d}", "{d}/file.txt", "{d}/inputs/bad.json",
         "/proc/self/status"]
OPTIONS = {
    "simulate": {"--duration": NUMBERS, "--dt": NUMBERS, "--radius": NUMBERS,
                 "--q0": ["nan,1", "1e400,0", "0.3", "a,b", ",", "0.3,1.2,1"],
                 "--gains": PATHS, "--uncertainty": PATHS, "--frame": ["base_link", "nope", ""],
                 "--task": ["q", "x,x", "pose", ""], "--trajectory": ["/dev/zero", "{d}",
                                                                     "spiral"],
                 "--out": ["{d}/file.txt", "/proc/x", "{d}/inputs/bad.json"],
                 "--max-memory": ["0", "1", "1K", "x", "-5G"], "--robot": ["{d}/file.txt",
                                                                          "nope", "/dev/zero"]},
    "tune": {"--budget": COUNTS, "--population": BIG, "--samples": BIG,
             "--workers": COUNTS[:4], "--local-dask": COUNTS[:4], "--seed": ["-1", "abc", "1e3"],
             "--torque-weight": NUMBERS, "--margin": NUMBERS, "--duration": NUMBERS,
             "--tls-key": PATHS, "--tls-ca": PATHS, "--resume": ["{d}", "/nonexistent",
                                                                "{d}/file.txt"],
             "--dask-scheduler": ["127.0.0.1:1", "udp://x", ""],
             "--worker-timeout": NUMBERS, "--max-memory": ["1K", "x"]},
    "inspect": {"--q": ["nan,1", "1e308,1e308", "", "0.3", "1,2,3", "a"],
                "--qd": ["1e200,1e200", "inf,0", "1e308,1e308", "0"],
                "--robot": ["{d}/file.txt", "/dev/zero", "nope", "{d}/inputs/bad.json"],
                "--frame": ["base_link", "nope"], "--axes": ["xyz", "q", ""]},
    "reproduce": {"--duration": ["nan", "1e9", "0", "-1", "0.5"], "--budget": ["-1", "abc"],
                  "--population": ["0", "3"], "--workers": ["0", "-1"],
                  "--out": ["{d}/file.txt", "/proc/x"]},
}
#: what each command gets unless drawn: short runs, folders in the case's tmp
DEFAULTS = {"simulate": ["--duration", "0.3", "--out", "{d}/out"],
            "tune": ["--budget", "4", "--population", "4", "--duration", "0.3",
                     "--no-progress", "--out", "{d}/out"],
            "inspect": ["--robot", "two_link", "--q", "0.3,1"],
            "reproduce": ["--duration", "1e9", "--out", "{d}/out"]}


@st.composite
def command_lines(draw):
    command = draw(st.sampled_from(sorted(OPTIONS)))
    names = draw(st.lists(st.sampled_from(sorted(OPTIONS[command])), min_size=1, max_size=3,
                          unique=True))
    argv = [command]
    for name in names:
        argv += [name, draw(st.sampled_from(OPTIONS[command][name]))]
    defaults = DEFAULTS[command]
    for i in range(0, len(defaults), 2):
        if defaults[i] not in names:
            argv += [d for d in defaults[i:i + 2] if d != ""]
    return argv


def _case_folder(tmp_path_factory, family: str) -> Path:
    root = tmp_path_factory.mktemp(family)
    (root / "inputs").mkdir()
    (root / "inputs" / "bad.json").write_text('{"lam": [1, true], "K": null}')
    (root / "file.txt").write_text("a file, not a folder")
    return root


@settings(FUZZ, max_examples=EXAMPLES["cli"])
@given(argv=command_lines())
def test_fuzz_cli_arguments(argv, tmp_path_factory):
    root = _case_folder(tmp_path_factory, "cli")
    argv = [a.replace("{d}", str(root)) for a in argv]
    proc = start(argv, root)
    check_case("cli", proc, root, {0, 2}, root / "out")


# -- family 2: URDF mutations -----------------------------------------------------------------
@st.composite
def urdf_mutations(draw):
    text = TWO_LINK_URDF
    kind = draw(st.sampled_from(["delete", "number", "nest", "duplicate", "bytes", "truncate"]))
    n = len(text)
    if kind == "delete":
        a = draw(st.integers(0, n - 1))
        b = draw(st.integers(a, min(n, a + 200)))
        data = (text[:a] + text[b:]).encode()
    elif kind == "number":
        values = ["nan", "inf", "-1e308", "1e300", "0", "-0", "1e-320", "abc", "", "1 2 3 4",
                  "9" * 400]
        import re

        spots = [m.span(1) for m in re.finditer(r'="([-0-9.e ]+)"', text)]
        a, b = draw(st.sampled_from(spots))
        data = (text[:a] + draw(st.sampled_from(values)) + text[b:]).encode()
    elif kind == "nest":
        depth = draw(st.sampled_from([10, 70, 1000, 50_000]))
        at = text.index("</robot>")
        data = (text[:at] + "<x>" * depth + "</x>" * depth + text[at:]).encode()
    elif kind == "duplicate":
        start_ = text.index("<joint")
        end = text.index("</joint>") + len("</joint>")
        copies = draw(st.sampled_from([1, 2, 150]))
        data = (text[:end] + text[start_:end] * copies + text[end:]).encode()
    elif kind == "bytes":
        at = draw(st.integers(0, n - 1))
        data = text[:at].encode() + draw(st.binary(min_size=1, max_size=8)) + text[at:].encode()
    else:
        data = text[:draw(st.integers(0, n - 1))].encode()
    return kind, data


@settings(FUZZ, max_examples=EXAMPLES["urdf"])
@given(mutation=urdf_mutations())
def test_fuzz_urdf_mutations(mutation, tmp_path_factory):
    _, data = mutation
    root = _case_folder(tmp_path_factory, "urdf")
    (root / "arm.urdf").write_bytes(data)
    proc = start(["inspect", "--robot", str(root / "arm.urdf"), "--q", "0.3,1"], root)
    check_case("urdf", proc, root, {0, 2})


# -- family 3: checkpoint mutations -----------------------------------------------------------
@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    from taskspace_fsmc.cli import main

    out = tmp_path_factory.mktemp("finished")
    assert main(["tune", "--budget", "8", "--population", "4", "--duration", "0.3",
                 "--no-progress", "--out", str(out)]) == 0
    return {name: (out / name).read_bytes() for name in ("checkpoint.npz", "tune_command.json")}


JSON_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30),
                        st.floats(allow_nan=False), st.text(max_size=5),
                        st.lists(st.integers(), max_size=3), st.just({}))


@st.composite
def checkpoint_mutations(draw):
    kind = draw(st.sampled_from(["flip", "cut", "header", "command"]))
    if kind == "flip":
        return kind, draw(st.lists(st.tuples(st.floats(0, 1, exclude_max=True),
                                             st.integers(1, 255)), min_size=1, max_size=6))
    if kind == "cut":
        return kind, draw(st.floats(0, 1, exclude_max=True))
    return kind, (draw(st.integers(0, 100)), draw(JSON_VALUES))


def _replace_key(doc: dict, pick: int, value) -> None:
    """Replace the value of the pick-th key of the document (nested objects included)."""
    keys = []

    def walk(obj):
        for k, v in obj.items():
            keys.append((obj, k))
            if isinstance(v, dict):
                walk(v)

    walk(doc)
    obj, key = keys[pick % len(keys)]
    obj[key] = value


@settings(FUZZ, max_examples=EXAMPLES["checkpoint"])
@given(mutation=checkpoint_mutations())
def test_fuzz_checkpoint_mutations(mutation, finished_run, tmp_path_factory):
    import io
    import zipfile

    import numpy as np

    kind, spec = mutation
    root = _case_folder(tmp_path_factory, "checkpoint")
    run = root / "run"
    run.mkdir()
    checkpoint = bytearray(finished_run["checkpoint.npz"])
    command = json.loads(finished_run["tune_command.json"])
    if kind == "flip":
        for where, xor in spec:
            checkpoint[int(where * len(checkpoint))] ^= xor
    elif kind == "cut":
        checkpoint = checkpoint[:int(spec * len(checkpoint))]
    elif kind == "header":
        with zipfile.ZipFile(io.BytesIO(bytes(checkpoint))) as z:
            members = {n: z.read(n) for n in z.namelist()}
        header = json.loads(bytes(np.load(io.BytesIO(members["header.npy"]))).decode())
        _replace_key(header, *spec)
        buf = io.BytesIO()
        np.lib.format.write_array(buf, np.frombuffer(json.dumps(header).encode(), np.uint8))
        members["header.npy"] = buf.getvalue()
        out = io.BytesIO()
        with zipfile.ZipFile(out, "w") as z:
            for name, data in members.items():
                z.writestr(name, data)
        checkpoint = bytearray(out.getvalue())
    else:
        _replace_key(command, *spec)
    (run / "checkpoint.npz").write_bytes(bytes(checkpoint))
    (run / "tune_command.json").write_text(json.dumps(command))
    proc = start(["tune", "--resume", str(run), "--no-progress"], root)
    code, _ = check_case("checkpoint", proc, root, {0, 2})
    if code == 2:
        assert not (run / "best_gains.json").exists()


# -- family 4: signals at random moments ------------------------------------------------------
SIGNALLED = {
    "tune serial": ["tune", "--budget", "200", "--population", "8", "--duration", "0.5",
                    "--no-progress", "--out", "{d}/out"],
    "tune 2 workers": ["tune", "--workers", "2", "--budget", "200", "--population", "8",
                       "--duration", "0.5", "--no-progress", "--out", "{d}/out"],
    "simulate": ["simulate", "--duration", "2", "--out", "{d}/out"],
}


def handlers_installed(pid: int, sig: int) -> bool:
    """True once the process catches ``sig`` (its SigCgt mask in /proc/PID/status)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (sig - 1) & 1)
    except OSError:
        pass
    return False


@settings(FUZZ, max_examples=EXAMPLES["signals"])
@given(which=st.sampled_from(sorted(SIGNALLED)),
       sig=st.sampled_from([signal.SIGINT, signal.SIGTERM, signal.SIGHUP]),
       delay=st.floats(0.0, 4.0))
def test_fuzz_signals_at_random_moments(which, sig, delay, tmp_path_factory):
    root = _case_folder(tmp_path_factory, "signals")
    proc = start([a.replace("{d}", str(root)) for a in SIGNALLED[which]], root)
    end = time.monotonic() + CASE_TIMEOUT_S
    while not handlers_installed(proc.pid, signal.SIGTERM) and proc.poll() is None \
            and time.monotonic() < end:
        time.sleep(0.01)
    time.sleep(delay)
    if proc.poll() is None:
        proc.send_signal(sig)
    code, err = check_case("signals", proc, root, {0, 128 + sig}, root / "out")
    if code == 128 + sig:
        assert err.strip().splitlines()[-1].startswith("taskspace-fsmc: interrupted"), err


def test_fuzz_families_ran_their_examples():
    """Runs last in this file: every family generated its cases (hypothesis may stop early
    only when its strategies are exhausted, which these are not)."""
    for family, seen in SEEN.items():
        if seen:  # the family ran in this session (not deselected)
            assert len(seen) >= EXAMPLES[family], (family, seen)
            counts = {code: seen.count(code) for code in sorted(set(seen))}
            print(f"fuzz family {family}: {len(seen)} cases, exit statuses {counts}")
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # KB on Linux
    print(f"fuzz: largest resident set of any child process so far {peak / 1024:.0f} MB "
          f"(limit {LIMIT_AS_BYTES >> 20} MB of address space)")
