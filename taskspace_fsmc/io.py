"""Atomic file output: a file either has its complete new content or its old one.

Every file the package writes (JSON, JSON lines, Markdown, HTML, PNG, URDF, NPZ) goes through
:func:`atomic_write_bytes`: the data goes to a temporary ``.<name>.<random>.tmp`` beside the
target, is flushed to disk, and is renamed over the target with ``os.replace``, so a run that
is interrupted or fails never leaves a half-written file under the final name.
"""

from __future__ import annotations

import functools
import json
import os
import secrets
from pathlib import Path


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to a temporary file beside ``path``, fsync it, then rename over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # the name is chosen before the file exists and the file made inside the try: a signal
    # landing just after it is made (tempfile.mkstemp runs Python code there, where a
    # handler can raise) then still removes it
    tmp = path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # made 0600 (private until complete); the usual mode
        os.replace(tmp, path)
    except FileExistsError:  # os.open met another file of this name (48 random bits): not ours
        raise
    except BaseException:  # KeyboardInterrupt included: never leave the temporary file
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path


def _fsync_dir(folder: Path) -> None:
    """Make the rename itself durable (best effort: not every platform can open a folder)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=2, allow_nan=False) + "\n")


def atomic_write_npz(path: str | Path, **arrays) -> Path:
    """An .npz of ``arrays`` (what ``numpy.load`` reads; no pickles) into ``path``,
    atomically: one ``NAME.npy`` member per array, stored as ``numpy.savez`` stores them.

    Not deflated: a run's float time series packs to only 60-70 % of its size (zlib level 1:
    9.96 of 16.8 MB for two_link's 60 s run, 25 of 34 MB for Panda's), at 1.2 s for
    Panda's, the largest part of ``simulate``'s own work after the run itself.
    """
    import io
    import zipfile

    import numpy as np

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as archive:
        for name, value in arrays.items():
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asarray(value), allow_pickle=False)
    return atomic_write_bytes(path, buf.getvalue())


@functools.cache
def _umask() -> int:
    """The process umask, read once: from /proc where Linux gives it without changing it,
    else by setting and restoring it (once, not at every write)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
