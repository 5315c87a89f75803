"""The tuner's checkpoint: a journal of every evaluation, written atomically as a run goes.

The journal is the state. SAMBA draws every random number from its seed in a fixed order and
otherwise depends only on the costs it is given, so a run is a pure function of its settings
and of the answers of its objective. The journal records the answers: every batch the
optimizer asked for (X, bit for bit), the evaluations returned (cost, metrics, failure
reason) and the iteration records. To resume, the optimizer is started again from the same
seed and every batch it asks for is served from the journal, as long as it asks for exactly
the journaled points (:class:`~taskspace_fsmc.errors.ResumeMismatchError` otherwise); after
the last journaled batch the run continues live. The swarm, the loudness, the adapted
probabilities and the random stream are thereby rebuilt exactly, with no knowledge of the
optimizer's internals, and the resumed run ends with the result of an uninterrupted one, bit
for bit (evaluations are deterministic functions of the point).

A checkpoint is one file, ``DIR/checkpoint.npz`` (numpy's zip format, no pickles): the
arrays of the journal and a JSON header with the run's settings (objective, search box,
budget, population, seed, start point, optimizer options, package version). A run resumes
only with the settings it was started with (:class:`~taskspace_fsmc.errors.
CheckpointMismatchError` names those that differ). The file is replaced atomically (see
:mod:`taskspace_fsmc.io`), so a run killed at any moment leaves the previous checkpoint whole.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from taskspace_fsmc.errors import (
    CheckpointCorruptError,
    CheckpointMismatchError,
    CheckpointNotFoundError,
    ResumeMismatchError,
)
from taskspace_fsmc.io import atomic_write_bytes

CHECKPOINT_NAME = "checkpoint.npz"
#: the most bytes the checkpoint's members may declare uncompressed (a real one holds
#: budget x dimension floats: a few MB at most); a crafted header cannot make us allocate more
MAX_CHECKPOINT_BYTES = 256 << 20
_COLUMNS = ("cost", "mrse_m", "rms_torque_Nm", "chattering_Nm")
_ITERATION_KEYS = ("iteration", "nfev", "best_cost", "pr1", "pr2", "elapsed_s")
FORMAT = "taskspace-fsmc tuning checkpoint"
FORMAT_VERSION = 1


def describe(obj: Any) -> Any:
    """A JSON description of a setting that is equal for equal settings in any process.

    Dataclasses and plain objects become their type and fields (reprs may hold memory
    addresses); arrays their dtype and values; floats stay exact (JSON floats round-trip).
    """
    if obj is None or isinstance(obj, bool | int | str):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else repr(obj)
    if isinstance(obj, np.generic):
        return describe(obj.item())
    if isinstance(obj, np.ndarray):
        return {"dtype": str(obj.dtype), "shape": list(obj.shape),
                "values": describe(obj.ravel().tolist())}
    if isinstance(obj, list | tuple):
        return [describe(v) for v in obj]
    if isinstance(obj, dict):
        return {str(k): describe(v) for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))}
    if isinstance(obj, Path):
        return str(obj)
    kind = f"{type(obj).__module__}.{type(obj).__qualname__}"
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {"type": kind, **{f.name: describe(getattr(obj, f.name))
                                 for f in dataclasses.fields(obj)}}
    if callable(obj) and hasattr(obj, "__qualname__"):  # a function or class
        return {"callable": f"{getattr(obj, '__module__', '?')}.{obj.__qualname__}"}
    if hasattr(obj, "__dict__"):
        return {"type": kind, **{k: describe(v) for k, v in sorted(vars(obj).items())
                                 if not k.startswith("_")}}
    return {"type": kind, "repr": repr(obj)}


def normalised(settings: dict) -> dict:
    """``settings`` as they read back from JSON (tuples become lists, and so on)."""
    return json.loads(json.dumps(settings, allow_nan=False))


@dataclass(frozen=True)
class Evaluation:
    """One cost evaluation: the cost, the metrics it came from, and why it failed if it did.

    Defined here, where the journal stores it, and used by :mod:`taskspace_fsmc.tuning`.
    Costs are in the objective's units (m for the paper's MRSE).
    """

    cost: float
    mrse_m: float | None
    rms_torque_Nm: float | None
    chattering_Nm: float | None
    failure: str | None = None


@dataclass
class Checkpoint:
    """A run's settings and journal.

    Attributes:
        settings: the run's settings (see :func:`describe`), as JSON reads them back.
        batches: the points of every batch, in the order the optimizer asked for them.
        entries: the evaluations of all batches, concatenated.
        iterations: the iteration records (dicts of tuning.IterationRecord's fields).
        elapsed_s: wall time of the run when the checkpoint was written.
        finished: the optimizer had returned; ``message`` says why it stopped.
    """

    settings: dict
    batches: list[np.ndarray] = field(default_factory=list)
    entries: list[Evaluation] = field(default_factory=list)
    iterations: list[dict] = field(default_factory=list)
    elapsed_s: float = 0.0
    finished: bool = False
    message: str | None = None

    @property
    def nfev(self) -> int:
        return len(self.entries)

    def batch_entries(self, k: int) -> list[Evaluation]:
        start = sum(len(b) for b in self.batches[:k])
        return self.entries[start:start + len(self.batches[k])]

    def to_bytes(self) -> bytes:
        dim = self.batches[0].shape[1] if self.batches else 0
        X = np.concatenate(self.batches) if self.batches else np.empty((0, dim))

        def column(name: str) -> np.ndarray:
            return np.array([math.nan if getattr(e, name) is None else getattr(e, name)
                             for e in self.entries], dtype=float)

        header = {
            "format": FORMAT, "format_version": FORMAT_VERSION, "settings": self.settings,
            "nfev": self.nfev, "iterations": self.iterations, "elapsed_s": self.elapsed_s,
            "finished": self.finished, "message": self.message,
            "failures": [[i, e.failure] for i, e in enumerate(self.entries)
                         if e.failure is not None],
        }
        buf = io.BytesIO()
        np.savez(buf, header=np.frombuffer(json.dumps(header).encode("utf-8"), dtype=np.uint8),
                 X=np.asarray(X, dtype=float),
                 batch_sizes=np.array([len(b) for b in self.batches], dtype=np.int64),
                 cost=column("cost"), mrse_m=column("mrse_m"),
                 rms_torque_Nm=column("rms_torque_Nm"), chattering_Nm=column("chattering_Nm"))
        return buf.getvalue()

    def write(self, folder: str | Path) -> Path:
        return atomic_write_bytes(Path(folder) / CHECKPOINT_NAME, self.to_bytes())


def checkpoint_path(folder: str | Path) -> Path:
    return Path(folder) / CHECKPOINT_NAME


def read_checkpoint(folder: str | Path) -> Checkpoint:
    """The checkpoint in ``folder``.

    Raises:
        CheckpointNotFoundError: the folder or its checkpoint.npz does not exist.
        CheckpointMismatchError: the file is not a tuning checkpoint this version reads.
    """
    path = checkpoint_path(folder)
    if not path.is_file():
        raise CheckpointNotFoundError(
            f"no tuning checkpoint in {folder} ({CHECKPOINT_NAME} is missing); resume needs "
            f"the --out folder of a tuning run started by this version of taskspace-fsmc")
    header, X, sizes, cols = _read_members(path)
    failures = {i: reason for i, reason in header["failures"]}

    def value(name: str, i: int) -> float | None:
        v = float(cols[name][i])
        return None if math.isnan(v) else v

    entries = [Evaluation(float(cols["cost"][i]), value("mrse_m", i),
                            value("rms_torque_Nm", i), value("chattering_Nm", i),
                            failures.get(i)) for i in range(len(cols["cost"]))]
    bounds = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    batches = [X[a:b].copy() for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    return Checkpoint(header["settings"], batches, entries, header["iterations"],
                      float(header["elapsed_s"]), header["finished"], header["message"])


def _read_members(path: Path) -> tuple[dict, np.ndarray, np.ndarray, dict]:
    """(header, X, batch sizes, columns), each checked; CheckpointCorruptError if damaged."""

    def corrupt(why: str) -> CheckpointCorruptError:
        return CheckpointCorruptError(
            f"{path} is not a readable tuning checkpoint ({why}); it is damaged or was not "
            f"written by taskspace-fsmc: start a new run with --overwrite, or in another "
            f"folder")

    try:
        with zipfile.ZipFile(path) as archive:
            declared = sum(info.file_size for info in archive.infolist())
            if declared <= MAX_CHECKPOINT_BYTES:  # what each array header promises, too
                declared = max(declared, sum(_npy_bytes(archive, info)
                                             for info in archive.infolist()))
    except (OSError, zipfile.BadZipFile, ValueError, EOFError) as exc:
        raise corrupt(f"{type(exc).__name__}: {exc}") from None
    if declared > MAX_CHECKPOINT_BYTES:
        raise corrupt(f"its members declare {declared:,} bytes, more than the "
                      f"{MAX_CHECKPOINT_BYTES:,} a checkpoint may hold")
    try:
        with np.load(path, allow_pickle=False) as data:
            header = json.loads(bytes(data["header"]).decode("utf-8"))
            X, sizes = data["X"], data["batch_sizes"]
            cols = {k: data[k] for k in _COLUMNS}
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile,
            RecursionError, MemoryError) as exc:
        raise corrupt(f"{type(exc).__name__}: {exc}") from None
    if not isinstance(header, dict):
        raise corrupt("its header is not a JSON object")
    if header.get("format") != FORMAT or header.get("format_version") != FORMAT_VERSION:
        raise CheckpointMismatchError(
            f"{path} is not a tuning checkpoint of format version {FORMAT_VERSION} (found "
            f"{header.get('format')!r} version {header.get('format_version')!r})")
    _check_header(header, corrupt)
    if X.ndim != 2 or X.dtype.kind != "f" or sizes.ndim != 1 or sizes.dtype.kind not in "iu":
        raise corrupt(f"X must be a 2-D float array and batch_sizes a 1-D integer array, got "
                      f"{X.dtype}{list(X.shape)} and {sizes.dtype}{list(sizes.shape)}")
    if np.any(sizes < 0) or int(sizes.sum()) != len(X) or len(X) != header["nfev"]:
        raise corrupt(f"batch_sizes sum to {int(sizes.sum())}, X has {len(X)} rows and the "
                      f"header says nfev {header['nfev']}; they must agree")
    for name, col in cols.items():
        if col.shape != (len(X),) or col.dtype.kind != "f":
            raise corrupt(f"{name} must be a float array of {len(X)} values, got "
                          f"{col.dtype}{list(col.shape)}")
    if any(not 0 <= i < len(X) for i, _ in header["failures"]):
        raise corrupt("a failure names an evaluation the journal does not hold")
    return header, X, sizes, cols


def _npy_bytes(archive: zipfile.ZipFile, info: zipfile.ZipInfo) -> int:
    """The bytes the .npy header of one member declares (shape x item size)."""
    from numpy.lib import format as npy

    with archive.open(info) as fh:
        version = npy.read_magic(fh)
        read = npy.read_array_header_1_0 if version == (1, 0) else npy.read_array_header_2_0
        shape, _, dtype = read(fh)
    return int(np.prod(shape, dtype=object)) * dtype.itemsize


def _check_header(header: dict, corrupt) -> None:
    """Every header field of the type :meth:`Checkpoint.to_bytes` writes."""

    def is_int(v: Any) -> bool:
        return isinstance(v, int) and not isinstance(v, bool)

    def is_number(v: Any) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool)

    checks = {
        "settings": lambda v: isinstance(v, dict),
        "nfev": lambda v: is_int(v) and v >= 0,
        "elapsed_s": lambda v: is_number(v) and math.isfinite(v) and v >= 0,
        "finished": lambda v: isinstance(v, bool),
        "message": lambda v: v is None or isinstance(v, str),
        "failures": lambda v: isinstance(v, list) and all(
            isinstance(f, list) and len(f) == 2 and is_int(f[0]) and isinstance(f[1], str)
            for f in v),
        "iterations": lambda v: isinstance(v, list) and all(
            isinstance(r, dict) and set(r) == set(_ITERATION_KEYS)
            and all(is_number(r[k]) for k in _ITERATION_KEYS) for r in v),
    }
    for key, ok in checks.items():
        if key not in header:
            raise corrupt(f"its header has no {key!r}")
        if not ok(header[key]):
            raise corrupt(f"its header's {key!r} has the wrong type or value: "
                          f"{json.dumps(header[key])[:80]}")


def settings_differences(stored: dict, given: dict) -> list[str]:
    """The names of the settings that differ, each with both values (shortened)."""

    def short(v: Any) -> str:
        text = json.dumps(v)
        return text if len(text) <= 80 else text[:77] + "..."

    out = []
    for key in sorted(set(stored) | set(given)):
        if stored.get(key) != given.get(key):
            a, b = stored.get(key), given.get(key)
            if isinstance(a, dict) and isinstance(b, dict):
                inner = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
                out.append(f"{key} ({', '.join(inner)})")
            else:
                out.append(f"{key} (checkpoint {short(a)}, given {short(b)})")
    return out


def check_settings(checkpoint: Checkpoint, given: dict, folder: str | Path,
                   ignore: Sequence[str] = ()) -> None:
    """Raise CheckpointMismatchError unless ``given`` equals the checkpoint's settings."""
    stored = {k: v for k, v in checkpoint.settings.items() if k not in ignore}
    given = {k: v for k, v in normalised(given).items() if k not in ignore}
    diff = settings_differences(stored, given)
    if diff:
        raise CheckpointMismatchError(
            f"the checkpoint in {folder} is of another run: {'; '.join(diff)} differ. A run "
            f"resumes only with the settings it was started with; start a new run in another "
            f"folder to change them")


class JournalReplay:
    """Serves a resumed run from an earlier run's journal, checking it asks for the same.

    The tuner hands every batch the optimizer asks for to :meth:`batch` and every iteration
    record to :meth:`iteration`; while the journal lasts they return the journaled answers
    (and raise :class:`~taskspace_fsmc.errors.ResumeMismatchError` if the request differs),
    after it they return None and the run goes on live.
    """

    def __init__(self, journal: Checkpoint, folder: str | Path):
        self.journal = journal
        self.folder = folder
        self.batches_served = 0
        self.iterations_served = 0

    @property
    def nfev(self) -> int:
        return self.journal.nfev

    def batch(self, X: np.ndarray) -> list[Evaluation] | None:
        """The journaled evaluations of batch X, or None once the journal is used up."""
        k = self.batches_served
        if k >= len(self.journal.batches):
            return None
        journaled = self.journal.batches[k]
        if X.shape != journaled.shape or X.tobytes() != journaled.tobytes():
            raise ResumeMismatchError(
                f"replaying the checkpoint in {self.folder}, batch {k + 1} asks for other "
                f"points than the journal holds (shape {X.shape} against {journaled.shape}, "
                f"max difference {_max_difference(X, journaled)}); the optimizer or the "
                f"objective is not the one that wrote it. Resume needs the same code and "
                f"settings")
        self.batches_served += 1
        return self.journal.batch_entries(k)

    def iteration(self, key: tuple, label: int) -> dict | None:
        """The journaled record of this iteration (its fields as a dict), or None.

        ``key`` is what the replay must reproduce (iteration, nfev, best cost, pr1, pr2,
        NaN written as "nan"); ``label`` is the iteration's number, for the message.
        """
        k = self.iterations_served
        if k >= len(self.journal.iterations):
            return None
        stored = self.journal.iterations[k]
        stored_key = iteration_key(stored)
        if stored_key != key:
            raise ResumeMismatchError(
                f"replaying the checkpoint in {self.folder}, iteration {label} ended at {key} "
                f"(iteration, nfev, best cost, pr1, pr2) but the journal says {stored_key}; "
                f"resume needs the same code and settings")
        self.iterations_served += 1
        return stored


def iteration_key(record: dict) -> tuple:
    """What a replayed iteration must reproduce (NaN compared as equal to NaN)."""

    def exact(v: float) -> float | str:
        return "nan" if math.isnan(v) else v

    return (record["iteration"], record["nfev"], exact(record["best_cost"]),
            exact(record["pr1"]), exact(record["pr2"]))


def _max_difference(X: np.ndarray, Y: np.ndarray) -> str:
    if X.shape != Y.shape:
        return "n/a"
    return f"{float(np.max(np.abs(X - Y))):.3g}" if X.size else "0"
